"""sim (being written)."""
