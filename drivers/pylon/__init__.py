"""pylon."""
