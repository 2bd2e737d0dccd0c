"""Hungarian matching and the set-prediction loss of Co-Win (§3.4)."""
