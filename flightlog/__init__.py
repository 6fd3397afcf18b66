"""flightlog (being written)."""
