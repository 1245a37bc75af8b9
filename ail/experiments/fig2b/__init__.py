"""The fig2b experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
