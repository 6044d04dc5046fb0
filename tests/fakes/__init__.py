"""Stand-in services that tests swap into a stack in place of the real ones."""
