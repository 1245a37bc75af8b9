"""ail/experiments."""
