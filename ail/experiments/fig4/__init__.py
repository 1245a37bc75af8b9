"""The fig4 experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
