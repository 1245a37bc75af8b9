"""The paper's claims end to end on shortened real runs (the full runs and the tables:
scripts/reproduce.py; every check's ability to fail: tests/test_claim_checks.py).

Each fixture runs a shipped experiment, or one of its ablations, with fewer seeds or
games in process and asserts what must hold at that length: directions and closed
forms, not the full runs' significance, which needs their seeds.
"""

from __future__ import annotations

import csv
import math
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


def test_fig2b_at_delta_07_the_paid_observer_ends_high_the_control_low(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig2b@delta_0.7", seeds=(1, 2), games=120)
    c = only(claims, "with side payments")  # ahead, but 120 games are too few to tell
    assert c.numbers["side_payments"] > c.numbers["control"] and c.numbers["bought"] > 0
    ends = only(claims, "in the last 50 games")
    # not just mostly: no control seed is shown the left route by an accidental warp of the
    # mentor (maze12's dead end below M), so none leaves the low terminal
    assert ends.numbers["control_at_low"] > 0.9 and ends.numbers["paid_at_high"] > 0.9


def test_fig2c_low_delta_buys_nothing_high_delta_overpays(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig2c", seeds=(1, 2), games=30)
    assert only(claims, "at the lowest").holds
    hi = only(claims, "at the highest")
    assert hi.numbers["paid[d=0.99]"] > hi.numbers["gain_highest"], hi.line()
    assert hi.numbers["net[d=0.99]"] < hi.numbers["net[d=0.5]"], hi.line()


def test_fig2d_regret_starts_above_0_under_the_papers_prior_mean(tmp_path: Path) -> None:
    """Eq. 3 at the first game with μ0 = 0: (0 − E[V̂_o(s)])/(1 − δ), positive since the
    naive observer's value of its start is negative (step costs): the paper's "near 0"
    does not follow from its own prior here."""
    claims = run(tmp_path, "fig2d", seeds=(1, 2), games=24)
    start = only(claims, "policy regret starts")
    assert not start.holds and start.numbers["regret_start"] > 1.0, start.line()
    assert (
        only(claims, "policy regret rises").numbers["regret_peak"] > start.numbers["regret_start"]
    )


def test_fig2d_regret_starts_at_0_when_the_prior_mean_is_the_observers_value(
    tmp_path: Path,
) -> None:
    claims = run(tmp_path, "fig2d@mu0_observer", seeds=(1, 2), games=24)
    start = only(claims, "policy regret starts")
    assert start.holds and abs(start.numbers["regret_start"]) < 1e-9, start.line()


def test_fig3_frontier_effect_and_concentrated_relevance(tmp_path: Path) -> None:
    claims = run(tmp_path, "fig3", seeds=(1, 2, 3), games=20)
    assert only(claims, "after 20 demonstrations").holds
    assert only(claims, "relevance is concentrated").holds


def test_fig4_claims_are_computed_from_a_short_run(tmp_path: Path) -> None:
    """The machine shop's gain needs its 1000 games (scripts/reproduce.py); a short run
    checks the pipeline: both claims, finite numbers, the ratio of the two means."""
    claims = run(tmp_path, "fig4", seeds=(1, 2), games=8)
    c = only(claims, "side payments raise")
    ratio = only(claims, "by about the paper's ratio")
    w, wo = c.numbers["with"], c.numbers["without"]
    want = w / wo if wo > 0 else math.inf  # no ratio of a negative baseline
    assert math.isclose(ratio.numbers["ratio"], want, rel_tol=1e-12), ratio.line()


def test_flags_being_shown_the_goal_is_worth_more_than_showing_it_costs(tmp_path: Path) -> None:
    claims = run(tmp_path, "flags@goal+mentor_prior", seeds=(1,), games=60, conditions=(
        "both_demonstrate", "black_demonstrates", "white_demonstrates", "both_watch"))  # fmt: skip
    c = only(claims, "the one-shot payoffs")
    assert c.numbers["T"] > c.numbers["R"] > 0 > c.numbers["S"], c.line()
    assert c.numbers["T"] > -c.numbers["S"]


def test_flags_honest_beats_cheating_against_grim_trigger(tmp_path: Path) -> None:
    claims = run(tmp_path, "flags@goal+mentor_prior", seeds=(1,), games=130,
                 conditions=("side_payments", "cheater_vs_grim"))  # fmt: skip
    c = only(claims, "iterated")
    assert c.numbers["honest"] > c.numbers["always_cheat"], c.line()


def test_market_claims_are_computed_from_a_short_run(tmp_path: Path) -> None:
    """The market needs its 300 games (scripts/reproduce.py); a short run checks the
    pipeline against the rows themselves: each arm's number is its observers' summed
    net, the earnings are the mentors' received payments, paying nobody pays nothing."""
    claims = run(tmp_path, "market", seeds=(1, 2), games=12)
    rows = list(csv.DictReader((tmp_path / "games.csv").open(encoding="utf-8")))

    def total(cond: str, agents: set[str], column: str) -> float:
        return (
            sum(float(r[column]) for r in rows if r["condition"] == cond and r["agent"] in agents)
            / 2
        )

    obs, mentors = {"o1", "o2"}, {"m1", "m2", "m3", "m4"}
    best = only(claims, "an observer that may ask every")
    assert best.numbers["ask_all"] == pytest.approx(total("ask_all", obs, "net"))
    assert best.numbers["ask_best"] == pytest.approx(total("ask_best", obs, "net"))
    none = only(claims, "... and ahead of one that pays")
    assert total("pay_none", obs, "paid") == 0.0
    assert none.numbers["pay_none"] == pytest.approx(total("pay_none", obs, "env_return"))
    earned = only(claims, "the mentor whose expertise")
    for m in mentors:
        assert earned.numbers[f"earned[{m}]"] == pytest.approx(total("ask_all", {m}, "received"))
    assert total("ask_best", mentors - {"m1"}, "received") == 0.0  # only m1 may be asked
