"""The market experiment: its ``experiment.toml`` and its claims (``claims.py``)."""
