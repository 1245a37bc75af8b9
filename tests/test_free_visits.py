"""A visit the mentor makes anyway (issue 10.2): on the corridor below the mentor's own
route to G passes the observer's start O in every game, so after one game of watching,
the probability h that its estimated chain reaches O is 1 (every transition seen leads
on east, and the step limit is long). The paper's observer (``free_visits = "pay"``)
keeps buying that visit; ``discount`` prices it at ceiling × (1 − h) = 0, so it makes no
offer once it has seen the route; ``skip`` makes none once h ≥ 1/2. Either way it still
watches every game for free.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from ail.config import parse_experiment
from ail.session import run_experiment

CORRIDOR = """\
name: free_corridor
description:
    The mentor's way to G passes O: the observer is shown its start for free.
failure: 0.15
max_steps: 40
step_reward: -0.04
roles:
    observer  expert=none
    mentor    expert=all
legend:
    .  floor
    G  terminal  reward=1.0
    O  start     roles=observer
    M  start     roles=mentor
grid:
    M.O....G
"""

EXPERIMENT = """\
name = "free_visits"
domain = "{domain}"
games = 8
seeds = [1, 2]
[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
free_visits = "{rule}"
[[agents]]
name = "mentor"
kind = "mentor"
"""


def play(tmp: Path, rule: str) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    (tmp / "corridor.map").write_text(CORRIDOR)
    text = EXPERIMENT.format(domain=tmp / "corridor.map", rule=rule)
    out = tmp / rule
    run_experiment(parse_experiment(text), out, show_progress=False)
    with (out / "games.csv").open() as f:
        games = [r for r in csv.DictReader(f) if r["agent"] == "observer"]
    with (out / "metrics.csv").open() as f:
        metrics = list(csv.DictReader(f))
    return games, metrics


def test_the_papers_observer_pays_for_a_visit_it_gets_anyway(tmp_path: Path) -> None:
    games, metrics = play(tmp_path, "pay")
    assert sum(int(r["accepted"]) for r in games) >= 12  # nearly every one of 16 games
    assert sum(float(r["paid"]) for r in games) > 0
    assert not any(m["metric"] == "free_visit" for m in metrics)  # the paper computes no h


@pytest.mark.parametrize("rule", ["discount", "skip"])
def test_an_observer_does_not_pay_for_a_visit_it_gets_anyway(tmp_path: Path, rule: str) -> None:
    games, metrics = play(tmp_path, rule)
    h = {(m["seed"], int(m["game"])): float(m["value"]) for m in metrics
         if m["metric"] == "free_visit"}  # fmt: skip
    for seed in ("1", "2"):
        assert h[(seed, 0)] == 0.0  # never seen: no evidence of a free visit
        assert all(h[(seed, g)] > 0.999 for g in range(1, 8)), h
    late = [r for r in games if int(r["game"]) >= 1]
    assert sum(int(r["offers"]) for r in late) == 0
    assert sum(float(r["paid"]) for r in late) == 0.0
