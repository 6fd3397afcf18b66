"""sysid (being written)."""
