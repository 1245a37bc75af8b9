"""The agent process kind: its composite brain, settings, protocol endpoint, Zenoh shell and main."""
