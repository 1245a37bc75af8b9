"""The summary's per-mentor results (issue 10.3): for each (mentor, observer) pair, the
offers the mentor received, its answers by reason, what it accepted and earned, how its
contracts were settled and whether it ends distrusting that observer; counted here
independently from events.jsonl as plain JSON, and the same whether a run is played in
one process or in worker processes (absorbed from their folders)."""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest

from ail.config import load_experiment
from ail.session import run_experiment

ROOT = Path(__file__).resolve().parent


def by_hand(events: Path) -> dict[str, dict[tuple[str, str], dict[str, Any]]]:
    pair_of: dict[tuple[str, int, str], tuple[str, str]] = {}
    out: dict[str, dict[tuple[str, str], dict[str, Any]]] = defaultdict(dict)
    last: dict[tuple[str, int, str, str], str] = {}
    for line in events.read_text().splitlines():
        d = json.loads(line)
        cond, seed, e = d["condition"], d["seed"], d["event"]
        if e["type"] == "Offer":
            pair = (e["mentor"], e["observer"])
            pair_of[(cond, seed, e["contract_id"])] = pair
            p = out[cond].setdefault(pair, {"offers": 0, "accepted": 0, "answers": Counter(),
                                           "earned": defaultdict(float), "honored": 0})  # fmt: skip
            p["offers"] += 1
        elif e["type"] == "Answer":
            pair = pair_of[(cond, seed, e["contract_id"])]
            p = out[cond][pair]
            p["accepted"] += e["accepted"]
            p["answers"][e["reason"]] += 1
            last[(cond, seed, *pair)] = e["reason"]
        elif e["type"] == "Settled":
            pair = (e["contract"]["mentor"], e["contract"]["observer"])
            out[cond][pair]["earned"][seed] += e["paid"]
            out[cond][pair]["honored"] += e["outcome"] == "honored"
    for (cond, _seed, *pair), reason in last.items():
        p = out[cond][tuple(pair)]  # type: ignore[index]
        p["distrusting"] = p.get("distrusting", 0) + (reason == "distrust")
    return out


@pytest.fixture(scope="module")
def market(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = load_experiment(ROOT / "experiments" / "obs3_men2.toml").with_overrides(
        seeds=(1, 2), games=6
    )
    out = tmp_path_factory.mktemp("market")
    run_experiment(cfg, out, show_progress=False)
    return out


def test_per_pair_results_match_the_events(market: Path) -> None:
    summary = json.loads((market / "summary.json").read_text())
    hand = by_hand(market / "events.jsonl")
    assert set(summary["market"]) == set(hand)
    for cond, rows in summary["market"].items():
        assert {(r["mentor"], r["observer"]) for r in rows} == set(hand[cond])
        for r in rows:
            h = hand[cond][(r["mentor"], r["observer"])]
            assert (r["offers"], r["accepted"], r["honored"]) == (
                h["offers"], h["accepted"], h["honored"])  # fmt: skip
            assert r["answers"] == dict(sorted(h["answers"].items()))
            assert r["earned_mean"] == pytest.approx(sum(h["earned"].values()) / r["seeds"])
            assert r["distrusting_seeds"] == h.get("distrusting", 0)
    total = sum(r["accepted"] for rows in summary["market"].values() for r in rows)
    assert total > 0  # the fixture does trade


def test_per_pair_results_are_the_same_from_worker_processes(market: Path, tmp_path: Path) -> None:
    cfg = load_experiment(ROOT / "experiments" / "obs3_men2.toml").with_overrides(
        seeds=(1, 2), games=6
    )
    run_experiment(cfg, tmp_path / "jobs", show_progress=False, jobs=2)
    want = json.loads((market / "summary.json").read_text())["market"]
    assert json.loads((tmp_path / "jobs" / "summary.json").read_text())["market"] == want


def test_each_conditions_kind_and_only_the_recorded_agents_maps(tmp_path: Path) -> None:
    """A condition may change an agent's kind: the summary gives each condition's own
    (as games.csv does); ``record_agent`` keeps that agent's maps alone in states.csv."""
    import csv

    from ail.config import parse_experiment

    text = """
name = "kinds"
domain = "flags"
games = 2
record_games = [1]
record_agent = "black"
[[agents]]
name = "black"
kind = "both"
[[agents]]
name = "white"
kind = "both"
[[conditions]]
name = "white_watches"
[conditions.agents.white]
kind = "observer"
[[conditions]]
name = "both"
"""
    out = tmp_path / "out"
    run_experiment(parse_experiment(text), out, show_progress=False)
    conds = json.loads((out / "summary.json").read_text())["conditions"]
    kinds = {c: {a: s["kind"] for a, s in block.items() if a != "_combined"}
             for c, block in conds.items()}  # fmt: skip
    assert kinds == {"white_watches": {"black": "both", "white": "observer"},
                     "both": {"black": "both", "white": "both"}}  # fmt: skip
    with (out / "states.csv").open(newline="") as f:
        agents = {row["agent"] for row in csv.DictReader(f)}
    assert agents == {"black"}
