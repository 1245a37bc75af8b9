"""The flags experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
