"""The twin service: the MuJoCo digital twin (observed state, fault injection)."""
