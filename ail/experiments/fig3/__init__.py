"""The fig3 experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
