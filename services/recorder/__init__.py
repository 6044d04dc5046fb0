"""The recorder service: writes everything a robot publishes to MCAP."""
