"""The agent process kind: its brain, settings, protocol endpoint, Zenoh shell and main."""
