"""The fig2c experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
