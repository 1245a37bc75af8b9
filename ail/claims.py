"""The paper's claims, checked against a results folder: numbers, not pictures.

Each figure's claim (DESIGN.md §2, "Results the paper reports") becomes one or more
``Claim`` records computed from ``games.csv`` / ``metrics.csv`` / ``states.csv``: what
was measured (mean ± s.d. over seeds where it applies), whether the claim holds, and
how. Each experiment's claims live beside its ``experiment.toml``, in its folder's
``claims.py`` (``ail/experiments/<name>/claims.py``: ``claims(res) -> list[Claim]``). The
tests run them on shortened experiments; ``scripts/reproduce.py`` on the full ones,
printing every number for ``docs/RESULTS.md``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ail.plot import Results, load_results

Number = float


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper, as measured here."""

    figure: str
    text: str
    holds: bool
    numbers: dict[str, Number] = field(default_factory=dict)
    detail: str = ""

    def line(self) -> str:
        mark = "holds" if self.holds else "DOES NOT HOLD"
        nums = ", ".join(f"{k}={v:.4g}" for k, v in self.numbers.items())
        tail = f" — {self.detail}" if self.detail else ""
        return f"[{self.figure}] {mark}: {self.text} ({nums}){tail}"


def check(results_dir: Path) -> list[Claim]:
    """Every claim this results folder can speak to: its experiment's own ``claims.py``
    (``ail/experiments/<name>/``), found by the experiment's name; none for another."""
    res = load_results(results_dir)
    try:
        module = importlib.import_module(f"ail.experiments.{res.name}.claims")
    except ModuleNotFoundError:
        return []
    claims: Callable[[Results], list[Claim]] = module.claims
    return claims(res)


def report(claims: Sequence[Claim]) -> str:
    return "\n".join(c.line() for c in claims)
