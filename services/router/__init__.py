"""The router service: the zenoh router every other process connects to."""
