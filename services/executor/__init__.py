"""The executor service: runs plans step by step and publishes the expected state."""
