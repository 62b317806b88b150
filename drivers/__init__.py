"""Camera and trigger hardware layer. Imports nothing from stc_service."""
