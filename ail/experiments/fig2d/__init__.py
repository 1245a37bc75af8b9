"""The fig2d experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
