"""The HTTP service: ``stc_service.api.app.create_app(settings)`` and ``serve(settings)``."""
