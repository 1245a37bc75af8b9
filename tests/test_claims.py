"""The paper's claims on shortened runs (the full runs: scripts/reproduce.py).

Each fixture runs a shipped experiment with fewer seeds or games in process; the tests
assert the claims that hold at that length and print the numbers. Which claim needs how
many games is part of the result (docs/RESULTS.md).
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from ail.claims import Claim, check
from ail.config import load_experiment
from ail.session import run_experiment


def run(tmp: Path, name: str, *, seeds: tuple[int, ...], games: int,
        conditions: tuple[str, ...] = ()) -> dict[str, Claim]:  # fmt: skip
    cfg = load_experiment(name).with_overrides(seeds=seeds, games=games)
    if conditions:
        cfg = msgspec.structs.replace(
            cfg, conditions=tuple(c for c in cfg.conditions if c.name in conditions)
        )
    run_experiment(cfg, tmp, show_progress=False)
    claims = check(tmp)
    for c in claims:
        print(c.line())
    return {c.text.split(":")[0][:40]: c for c in claims}


def only(claims: dict[str, Claim], start: str) -> Claim:
    (c,) = [c for k, c in claims.items() if k.startswith(start)]
    return c


@pytest.fixture(scope="module")
def fig2b(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Claim]:
    return run(tmp_path_factory.mktemp("fig2b"), "fig2b", seeds=(1, 2, 3), games=120)


def test_fig2b_paid_observer_beats_the_control_by_two_sd(fig2b: dict[str, Claim]) -> None:
    c = only(fig2b, "the paid observer's final")
    assert c.holds, c.line()
    assert c.numbers["side_payments"] > c.numbers["control"]


def test_fig2b_paid_ends_high_control_ends_low(fig2b: dict[str, Claim]) -> None:
    c = only(fig2b, "in the last 50 games")
    assert c.holds, c.line()
    # not just mostly: no control seed is shown the left route by an accidental warp of the
    # mentor (maze12's dead end below M), so none leaves the low terminal
    assert c.numbers["control_at_low"] > 0.9 and c.numbers["paid_at_high"] > 0.9, c.line()


def test_fig2c_delta_sensitivity(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig2c", seeds=(1, 2), games=60)
    assert only(claims, "at the lowest").holds
    assert only(claims, "at the highest").holds


def test_fig2d_vod_drops_regret_rises_then_decays(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig2d", seeds=(1, 2), games=24)
    assert only(claims, "Bayesian VOD after 20").holds
    assert only(claims, "policy regret rises").holds
    start = only(claims, "policy regret starts")
    assert start.holds, start.line()  # the prior mean is the observer's own value (ng_mu0)


def test_fig3_frontier_effect_and_concentrated_relevance(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig3", seeds=(1,), games=20)
    assert only(claims, "after 20 demonstrations").holds
    assert only(claims, "relevance is concentrated").holds


def test_fig4_side_payments_raise_the_combined_reward(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig4", seeds=(1,), games=200)
    c = only(claims, "combined reward")
    assert c.holds, c.line()


def test_flags_one_shot_payoffs_form_a_prisoners_dilemma(tmp_path: Path) -> None:
    claims = run(tmp_path, "flags", seeds=(1, 2), games=100, conditions=(
        "both_demonstrate", "black_demonstrates", "white_demonstrates", "both_watch"))  # fmt: skip
    c = only(claims, "the one-shot payoffs")
    assert c.holds, c.line()
    # being shown the ledge is worth more than showing it costs: T > -S > 0
    assert c.numbers["T"] > -c.numbers["S"] > 0


def test_flags_honest_beats_cheating_against_grim_trigger(tmp_path: Path) -> None:
    claims = run(
        tmp_path, "flags", seeds=(1,), games=130, conditions=("side_payments", "cheater_vs_grim")
    )
    assert only(claims, "iterated").holds
