"""The reactivity service: Reaction Templates: monitors, reaction selection, escalation."""
