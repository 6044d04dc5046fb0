"""The planner service: the hybrid task-and-motion planner and the reaction policies."""
