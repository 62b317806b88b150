"""STC Capture: the service and the method."""
