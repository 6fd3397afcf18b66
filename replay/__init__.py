"""replay (being written)."""
