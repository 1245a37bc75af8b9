"""The shipped experiments: every folder here holding an ``experiment.toml``, by its name.

An experiment is one folder: its ``experiment.toml`` (the schema is ``ail.config``), and
whatever else belongs to it (its claims). The registry (``mdp.registry``) imports this
module the first time an experiment is asked for; adding a folder is all it takes to
ship a new one.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from mdp.registry import REGISTRY

EXPERIMENT_FILE = "experiment.toml"


def _discover() -> None:
    for item in sorted(resources.files(__name__).iterdir(), key=lambda p: p.name):
        toml = item / EXPERIMENT_FILE
        if item.is_dir() and toml.is_file():
            text = toml.read_text(encoding="utf-8")
            description = str(tomllib.loads(text).get("description", ""))
            REGISTRY.add("experiment", item.name, text, description, folder=Path(str(item)))


_discover()
