"""The paper's negotiation in the game loop, in process, with the real brains.

Each test runs a short experiment (a TOML written here) through ``ail sim`` and reads
the event log: what the trust and honesty strategies must produce follows from their
definitions (docs/DESIGN.md §2), not from this code's output.
"""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path
from typing import Any

import pytest
from conftest import read_events

from ail.cli import main

BASE = """
name = "flow"
domain = "maze12"
games = {games}
seeds = [1]

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
delta = 0.7
probes = {probes}
honesty = "{honesty}"
{honesty_params}

[[agents]]
name = "mentor"
kind = "mentor"
[agents.mentor]
trust = "{trust}"
"""


Run = tuple[list[dict[str, Any]], list[dict[str, str]]]
ANSWER = "Answer"


def run(tmp: Path, *, games: int = 12, honesty: str = "honest", trust: str = "always_trust",
        probes: int = 1, honesty_params: str = "") -> Run:  # fmt: skip
    path = tmp / "flow.toml"
    path.write_text(BASE.format(games=games, honesty=honesty, trust=trust, probes=probes,
                                honesty_params=honesty_params))  # fmt: skip
    out = tmp / "out"
    assert main(["sim", str(path), "--out", str(out), "--quiet"]) == 0
    events = read_events(out)
    with (out / "games.csv").open() as f:
        rows = list(csv.DictReader(f))
    return events, rows


def test_grim_trigger_refuses_every_offer_after_the_first_cheat(tmp_path: Path) -> None:
    events, rows = run(tmp_path, honesty="always_cheat", trust="grim_trigger")
    settles = [e for e in events if e["type"] == "Settled"]
    first_cheat = next(e["game"] for e in settles if e["outcome"] == "cheated")
    later = [e for e in events if e["type"] == ANSWER and e["game"] > first_cheat]
    assert later, "the observer keeps offering"
    assert {e["accepted"] for e in later} == {False}
    assert {e["reason"] for e in later} == {"distrust"}
    assert not any(e["type"] == "Transfer" for e in events)
    assert sum(float(r["paid"]) for r in rows) == 0.0


def test_honest_observer_keeps_the_grim_mentor_dealing(tmp_path: Path) -> None:
    events, rows = run(tmp_path, honesty="honest", trust="grim_trigger")
    assert not any(e.get("reason") == "distrust" for e in events)
    settles = [e for e in events if e["type"] == "Settled"]
    assert settles and {e["outcome"] for e in settles} <= {"honored", "expired"}
    # every honored contract was paid its price, through the ledger
    prices = {e["contract_id"]: e["price"] for e in events if e["type"] == "Contract"}
    for e in settles:
        if e["outcome"] == "honored":
            assert e["paid"] == pytest.approx(prices[e["contract_id"]])
    paid = sum(float(r["paid"]) for r in rows if r["agent"] == "observer")
    received = sum(float(r["received"]) for r in rows if r["agent"] == "mentor")
    assert paid == pytest.approx(received) and paid > 0


def test_tit_for_tat_refuses_exactly_one_offer_after_each_cheat(tmp_path: Path) -> None:
    events, _ = run(tmp_path, games=20, honesty="always_cheat", trust="tit_for_tat")
    answers = [e for e in events if e["type"] in (ANSWER, "Settled")]
    cheats = [e for e in answers if e["type"] == "Settled" and e["outcome"] == "cheated"]
    refusals = [e for e in answers if e.get("reason") == "distrust"]
    assert cheats and refusals and len(refusals) <= len(cheats)
    # after a cheated settlement, the next answer is a distrust refusal, and the one
    # after that (if any) is not
    for i, e in enumerate(answers):
        if e["type"] == "Settled" and e["outcome"] == "cheated":
            nxt = [a for a in answers[i + 1 :] if a["type"] != "Settled"]
            if nxt:
                assert not nxt[0]["accepted"] and nxt[0]["reason"] == "distrust"
            if len(nxt) > 1:
                assert nxt[1].get("reason") != "distrust"


def test_probes_bisect_upward_within_a_game_and_never_exceed_the_ceiling(tmp_path: Path) -> None:
    events, _ = run(tmp_path, games=25, probes=4)
    metrics: dict[int, float] = {}
    with (tmp_path / "out" / "metrics.csv").open() as f:
        for r in csv.DictReader(f):
            if r["metric"] == "ceiling":
                metrics[int(r["game"])] = float(r["value"])
    offers = [e for e in events if e["type"] == "Offer"]
    replies = {e["contract_id"]: e for e in events if e["type"] == ANSWER}
    assert offers
    for o in offers:
        assert 0 < o["price"] <= metrics[o["game"]] + 1e-9
    by_game: dict[int, list[dict[str, Any]]] = {}
    for o in offers:
        by_game.setdefault(o["game"], []).append(o)
    probed = [g for g, os in by_game.items() if len(os) > 1]
    assert probed, "a price_too_low answer should have led to a second probe"
    for g in probed:
        seq = by_game[g]
        assert [o["probe"] for o in seq] == list(range(len(seq)))
        for a, b in itertools.pairwise(seq):
            assert replies[a["contract_id"]]["reason"] == "price_too_low"
            assert b["price"] > a["price"]  # a rejection moves the offer up


def test_cheating_once_the_vod_is_low(tmp_path: Path) -> None:
    events, _ = run(tmp_path, games=15, honesty="cheat_when_vod_low",
                    honesty_params="honesty_params = { threshold = 1e9 }")  # fmt: skip
    # the threshold is above any VOD: every due payment is cheated
    settles = [e for e in events if e["type"] == "Settled" and e["outcome"] != "expired"]
    assert settles and {e["outcome"] for e in settles} == {"cheated"}


def test_fig2b_one_seed_paid_observer_ends_above_the_control(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue acceptance: `ail sim fig2b --seeds 1` (300 games, both conditions)."""
    out = tmp_path / "fig2b"
    assert main(["sim", "fig2b", "--seeds", "1", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())["conditions"]
    paid = summary["side_payments"]["observer"]["cum_net_mean"]
    control = summary["control"]["observer"]["cum_net_mean"]
    with capsys.disabled():
        print(f"\nfig2b seed 1, 300 games: side payments {paid:.2f} vs control {control:.2f}")
    assert paid > control
