"""A capture session: rig -> recorded capture directory, with progress events."""
