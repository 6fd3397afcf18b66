"""controller (being written)."""
