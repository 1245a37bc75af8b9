"""The shipped experiments: every ``*.toml`` file in this folder, registered by name.

The registry (``mdp.registry``) imports this module the first time an experiment is
asked for; adding a file here is all it takes to ship a new one.
"""

from __future__ import annotations

from importlib import resources

from mdp.registry import REGISTRY


def _discover() -> None:
    for item in sorted(resources.files(__name__).iterdir(), key=lambda p: p.name):
        if item.name.endswith(".toml"):
            text = item.read_text(encoding="utf-8")
            first = next((ln for ln in text.splitlines() if ln.startswith("description")), "")
            REGISTRY.add("experiment", item.name[: -len(".toml")], text, first)


_discover()
