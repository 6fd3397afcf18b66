"""estimation (being written)."""
