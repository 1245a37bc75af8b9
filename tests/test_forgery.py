"""No message of an agent creates, changes or settles a contract for a party that did not
sign it: each attempt made by a real misbehaving process (tests/rogue_agent.py) against a
real ``ail world`` and a real honest agent (docs/PROTOCOL.md §6).

The experiment is fig2b's two agents on maze12; in process, the honest observer buys a
demonstration in game 0 already, so every attempt has something to forge.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import ProcessGroup, read_csv, read_events, write_experiment

pytestmark = pytest.mark.usefixtures("no_stray_children")

ROGUE = (sys.executable, str(Path(__file__).resolve().parent / "rogue_agent.py"))
GAMES = 6
EXPERIMENT = f"""\
games = {GAMES}
seeds = [1]

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"
"""


def play(
    procs: ProcessGroup, tmp: Path, rogue: str, mode: str, *, victim: str = "", extra: str = ""
) -> tuple[list[dict[str, Any]], dict[str, Any], list[dict[str, str]]]:
    """A world, the rogue as agent ``rogue`` and the honest other agent, to the end."""
    exp = write_experiment(tmp, f"forgery_{mode}", EXPERIMENT + extra, domain="maze12")
    out = tmp / "out"
    world = procs.world(exp, out)
    honest = "mentor" if rogue == "observer" else "observer"
    other = procs.agent(honest, world.run, honest, world.endpoint)
    kind = "observer" if rogue == "observer" else "mentor"
    cmd = [*ROGUE, "--mode", mode, "--kind", kind, "--run", world.run, "--name", rogue,
           "--connect", world.endpoint, "--victim", victim]  # fmt: skip
    bad = procs.start(f"rogue-{mode}", cmd)
    codes = (world.wait(), other.wait(), bad.wait())
    summary = json.loads((out / "summary.json").read_text())
    # a rogue whose answers the world refused outright has left its requests unanswered:
    # the run says so (degraded, exit 3: the rogue silent), and blames nobody else
    said = {(d["agent"], d["what"]) for d in summary["departures"]}
    assert said <= {(rogue, "silent")}, summary["departures"]
    want = (3 if said else 0, 0, 0)
    assert codes == want, f"exit codes {codes}; world stderr:\n{world.stderr()}"
    return read_events(out), summary, read_csv(out / "games.csv")


def types(events: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [e for e in events if e["type"] == name]


@pytest.mark.timeout(120)
def test_an_acceptance_at_a_changed_price_makes_no_contract(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    events, summary, rows = play(procs, tmp_path, "mentor", "price")
    # every answer it gave was refused for what it said: it answered nothing (clean-room
    # review, session 13: such a mentor left the run complete, exit 0)
    assert [(d["agent"], d["what"]) for d in summary["departures"]] == [("mentor", "silent")]
    accepted_offers = types(events, "Offer")
    assert accepted_offers, "the observer made no offer: nothing was forged"
    assert types(events, "Contract") == []
    bad = types(events, "BadMessage")
    assert bad and all(e["what"] == "replies" and "other terms" in e["reason"] for e in bad)
    assert {e["reason"] for e in types(events, "Answer")} <= {"timeout", "price_too_low"}
    assert sum(float(r["paid"]) for r in rows) == 0.0


@pytest.mark.timeout(120)
def test_an_acceptance_replayed_from_an_earlier_game_makes_no_contract(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    events, summary, _ = play(procs, tmp_path, "mentor", "replay")
    contracts = types(events, "Contract")
    assert [c["game"] for c in contracts] == [0], "game 0's genuine acceptance, and no other"
    later = [e for e in types(events, "Answer") if e["game"] > 0]
    assert later and {e["reason"] for e in later} == {"timeout"}
    assert summary["wire"]["by_kind"]["bad_Replies"] == len(later)


@pytest.mark.timeout(120)
def test_an_acceptance_in_another_agents_name_makes_no_contract(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    events, summary, _ = play(procs, tmp_path, "mentor", "name", victim="observer")
    assert types(events, "Contract") == []
    offers = types(events, "Offer")
    assert offers and summary["wire"]["by_kind"]["bad_Replies"] == len(offers)


@pytest.mark.timeout(120)
def test_an_acceptance_forged_by_another_process_on_the_mentors_key_makes_no_contract(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """The observer serves the (control) mentor's key and accepts in its name: the world
    finds the signature is not the mentor's and keeps the mentor's own answer."""
    control = '\n[[conditions]]\nname = "control"\n[conditions.agents.mentor]\n'
    control += "mentor.responds = false\n"
    events, summary, _ = play(procs, tmp_path, "observer", "impersonate", victim="mentor",
                              extra=control)  # fmt: skip
    answers = types(events, "Answer")
    assert answers and {e["reason"] for e in answers} == {"ignores_offers"}  # the mentor's own
    assert types(events, "Contract") == []
    # a forgery that arrived before the mentor's answer was examined and dropped (after it,
    # it is not even read): how many depends on timing
    assert summary["wire"]["by_kind"].get("bad_Replies", 0) <= len(answers)


@pytest.mark.timeout(120)
def test_a_payment_replayed_from_an_earlier_game_settles_nothing(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    events, summary, _ = play(procs, tmp_path, "observer", "replay_end")
    settled = types(events, "Settled")
    paid_in = {e["game"] for e in types(events, "Transfer")}
    first = min(paid_in)
    assert paid_in == {first}, "only the genuine payment of its first contract is booked"
    later_due = [e for e in settled if e["game"] > first and e["outcome"] != "expired"]
    assert later_due, "no later contract came due: nothing was replayed"
    assert {e["outcome"] for e in later_due} == {"cheated"}  # the replay paid none of them
    assert summary["wire"]["by_kind"]["bad_GameEndReply"] >= len(later_due)
