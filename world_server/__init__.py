"""world_server."""
