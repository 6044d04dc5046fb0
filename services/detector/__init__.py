"""The detector service: the learned failure detector."""
