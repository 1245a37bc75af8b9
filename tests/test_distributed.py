"""The distributed service end to end: real ``ail`` processes over loopback Zenoh.

- ``ail run`` writes exactly what ``ail sim`` writes (fig2b, flags), byte for byte;
- a world, an observer and a mentor started by hand play a whole run and all exit 0;
- over the wire, a mentor refuses an offer on price, and a grim-trigger mentor refuses
  every offer of an observer once it cheated — the same events as in process;
- a SIGKILLed mentor: the world finishes degraded (its offers unanswered, its actions
  no-ops), or stops (``--on-agent-lost stop``) and ``--resume`` finishes it; a new
  process for the seat plays from the next game; ``ail run`` restarts a dead agent;
  a signal to ``ail run`` stops every child.

Every process is started through the ``procs`` fixture (or by ``ail run``, whose
children are found in /proc), and none may outlive its test.
"""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import (
    CLI,
    EXIT_TIMEOUT_S,
    Child,
    ProcessGroup,
    alive,
    assert_same_results,
    children_of,
    cmdline,
    games_done,
    process_group,
    processes_matching,
    read_csv,
    read_events,
    run_sim,
    wait_until,
    write_experiment,
)

from ail.cli import main
from ail.config import load_experiment

pytestmark = pytest.mark.usefixtures("no_stray_children")

MAX_STEPS = 150
MAZE = """\
seeds = [1]
max_steps = 150
"""
AGENTS = """

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
pricing = "bayes"
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"
"""
MARKETS = Path(__file__).resolve().parent / "experiments"


def events(out: Path) -> list[dict[str, Any]]:
    return read_events(out)


def summary(out: Path) -> dict[str, Any]:
    result: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return result


def negotiations(evs: list[dict[str, Any]]) -> list[tuple[int, str, str]]:
    """(game, contract id, reply reason) of every offer, in event order."""
    offers = {e["contract_id"]: e["game"] for e in evs if e["type"] == "Offer"}
    return [
        (offers[e["contract_id"]], e["contract_id"], e["reason"])
        for e in evs
        if e["type"] == "Answer"
    ]


# ------------------------------------------------------------------ 1. equivalence


@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    ("experiment", "games", "secure"),
    [
        ("fig2b", 15, False),
        ("flags", 3, False),  # two agents of kind both
        ("fig2b", 6, True),
        ("fig2d@mu0_observer", 3, False),  # an ablation, named through every process
        (str(MARKETS / "obs2_men1.toml"), 10, False),  # two observers, one mentor
        (str(MARKETS / "obs1_men3.toml"), 10, False),  # one observer, three mentors
        (str(MARKETS / "obs3_men2.toml"), 3, False),  # three observers, two mentors
        ("market", 3, False),  # the shipped market: two observers, four mentors
    ],
    ids=[
        "fig2b",
        "flags",
        "fig2b-secure",
        "ablation",
        "obs2_men1",
        "obs1_men3",
        "obs3_men2",
        "market",
    ],
)
def test_run_writes_what_sim_writes(
    tmp_path: Path, experiment: str, games: int, secure: bool
) -> None:
    """Same experiment, same seeds: the Zenoh run's files equal the in-process run's, for
    any number of observers and mentors (the world brokers every offer in one order), also
    with ``--secure`` (the world as router, passwords and access control)."""
    zen, sim = tmp_path / "run", tmp_path / "sim"
    flags = ["--games", str(games), "--quiet", *(["--secure"] if secure else [])]
    if not experiment.endswith(".toml"):  # one seed, not 1: "--seeds 2" would mean 1..2
        flags += ["--seeds", "2-2"]
    assert main(["run", experiment, "--out", str(zen), *flags]) == 0
    name = load_experiment(experiment).name
    # the launcher's run id is "<experiment>-<our pid>-..."; its world got --out zen
    for marker in (f"{name}-{os.getpid()}-", str(zen)):
        assert processes_matching(marker) == [], f"ail run left processes behind ({marker})"
    run_sim(experiment, sim, *[f for f in flags if f not in ("--quiet", "--secure")])
    assert_same_results(zen, sim)
    rows = read_csv(zen / "games.csv")
    cfg = load_experiment(experiment)
    info = summary(zen)
    assert len(rows) == len(cfg.conditions) * len(info["seeds"]) * games * len(cfg.agents)
    assert info["transport"] == "zenoh"
    wire = info["wire"]
    assert (wire["missing_actions"], wire["bad_replies"], wire["missing_replies"]) == (0, 0, 0)
    assert wire["bad_joins"] == 0
    assert (info["status"], info["departures"]) == ("complete", [])
    assert all(r["noops"] == "0" for r in rows)


# --------------------------------------- 2-4. a run started by hand: refusals over Zenoh

NEGOTIATION = (
    MAZE
    + "games = 50\n"
    + AGENTS
    + """

[[conditions]]
name = "refused"
description = "A tiny VOD ceiling (ng_beta): every offer is below the mentor's price."
[conditions.agents.observer]
observer.ng_beta = 0.0001

[[conditions]]
name = "cheater"
description = "The observer never pays; the mentor plays grim trigger."
[conditions.agents.observer]
observer.honesty = "always_cheat"
[conditions.agents.mentor]
mentor.trust = "grim_trigger"
"""
)
NEG_GAMES = 6  # --games on the command line overrides the file's 50


class HandRun:
    """A world, an observer and a mentor started by hand, run to the end."""

    def __init__(self, group: ProcessGroup, experiment: Path, out: Path, *flags: str) -> None:
        self.world = group.world(experiment, out, *flags)
        w = self.world
        self.observer = group.agent("observer", w.run, "observer", w.endpoint)
        self.mentor = group.agent("mentor", w.run, "mentor", w.endpoint)
        self.out = out

    def finish(self) -> tuple[int, int, int]:
        """Exit codes of world, observer, mentor (the agents exit after the Shutdown)."""
        code = self.world.wait(EXIT_TIMEOUT_S)
        return code, self.observer.wait(), self.mentor.wait()


@pytest.fixture(scope="module")
def negotiation_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    """The negotiation experiment by hand over Zenoh and in process (shared by 2-4)."""
    base = tmp_path_factory.mktemp("negotiation")
    exp = write_experiment(base, "negotiation", NEGOTIATION, domain="maze12")
    flags = ("--games", str(NEG_GAMES), "--seeds", "1")
    (base / "logs").mkdir()
    with process_group(base / "logs") as group:
        run = HandRun(group, exp, base / "zenoh", *flags)
        codes = run.finish()
        assert codes == (0, 0, 0), (
            f"exit codes world/observer/mentor {codes}; world stderr:\n{run.world.stderr()}"
        )
        assert not alive(run.world.pid)
    run_sim(exp, base / "sim", *flags)
    yield base / "zenoh", base / "sim"


def test_hand_started_processes_complete_the_run(negotiation_run: tuple[Path, Path]) -> None:
    """All three exit 0; the results folder is complete: 2 conditions x 6 games x 2 agents."""
    zen, sim = negotiation_run
    for name in ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv", "summary.json",
                 "config.toml"):  # fmt: skip
        assert (zen / name).is_file(), name
    rows = read_csv(zen / "games.csv")
    keys = [(r["condition"], int(r["game"]), r["agent"]) for r in rows]
    expected = [
        (c, g, a) for c in ("refused", "cheater") for g in range(NEG_GAMES)
        for a in ("observer", "mentor")
    ]  # fmt: skip
    assert keys == expected
    info = summary(zen)
    assert info["games"] == NEG_GAMES and info["seeds"] == [1]
    assert info["wire"]["missing_actions"] == 0 and info["wire"]["bad_joins"] == 0
    assert_same_results(zen, sim)


def test_refused_offer_on_price_over_zenoh(negotiation_run: tuple[Path, Path]) -> None:
    """With a tiny VOD ceiling every offer is rejected as price_too_low; no contract."""
    zen, _ = negotiation_run
    evs = [e for e in events(zen) if e["condition"] == "refused"]
    offers = [e for e in evs if e["type"] == "Offer"]
    assert offers, "the observer made no offer: nothing was tested"
    assert {r for _, _, r in negotiations(evs)} == {"price_too_low"}
    assert len(negotiations(evs)) == len(offers)
    assert not [e for e in evs if e["type"] in ("Contract", "Attestation", "Transfer")]
    rows = [r for r in read_csv(zen / "games.csv") if r["condition"] == "refused"]
    assert sum(int(r["offers"]) for r in rows if r["agent"] == "mentor") == len(offers)
    assert all(r["accepted"] == "0" and float(r["paid"]) == 0.0 for r in rows)


def test_grim_trigger_refuses_a_cheater_over_zenoh(negotiation_run: tuple[Path, Path]) -> None:
    """After the first contract settled as cheated, every later offer gets 'distrust'."""
    zen, sim = negotiation_run
    evs = [e for e in events(zen) if e["condition"] == "cheater"]
    cheats = [e for e in evs if e["type"] == "Settled" and e["outcome"] == "cheated"]
    assert cheats, "no contract was cheated: nothing was tested"
    first_cheat = cheats[0]["game"]
    assert not [e for e in evs if e["type"] == "Transfer"]  # always_cheat never pays
    before = [(g, r) for g, _, r in negotiations(evs) if g <= first_cheat]
    after = [(g, r) for g, _, r in negotiations(evs) if g > first_cheat]
    assert "distrust" not in {r for _, r in before}
    assert after, "no offer after the cheat: nothing was tested"
    assert {r for _, r in after} == {"distrust"}
    assert not [e for e in evs if e["type"] == "Contract" and e["game"] > first_cheat]
    sim_evs = [e for e in events(sim) if e["condition"] == "cheater"]
    assert evs == sim_evs


# ------------------------------------------------------------ 5. a mentor SIGKILLed

KILL = (
    MAZE
    + "games = 40\n"
    + AGENTS
    + """
[[conditions]]
name = "ignored"
description = "The mentor ignores offers, so the observer offers every game."
[conditions.agents.mentor]
mentor.responds = false
"""
)
KILL_GAMES = 40
KILL_AFTER = 3
RESTART_GAMES = 400  # the restart test's run (--games): see there


def kill_mentor_after(run: HandRun, games: int) -> tuple[int, int]:
    """SIGKILL the mentor once ``games`` games are written: (games finished before the
    kill, games finished right after it): the game in progress lies between the two."""
    out = run.out
    wait_until(lambda: games_done(out) >= games or run.world.proc.poll() is not None,
               EXIT_TIMEOUT_S, f"{games} finished games")  # fmt: skip
    done_before = games_done(out)
    os.kill(run.mentor.pid, signal.SIGKILL)
    done_after = games_done(out)
    assert done_after < KILL_GAMES - 5, "the run ended before the kill: nothing tested"
    return done_before, done_after


def lost_at(info: dict[str, Any]) -> list[tuple[str, str, int]]:
    return [(d["agent"], d["what"], d["game"]) for d in info["departures"]]


@pytest.mark.timeout(180)
def test_a_sigkilled_mentor_leaves_a_degraded_run(procs: ProcessGroup, tmp_path: Path) -> None:
    """The world plays on (the dead mentor's offers unanswered, its actions no-ops) and
    ends degraded: exit 3, stderr, summary status and departures name the agent and game."""
    exp = write_experiment(tmp_path, "kill", KILL, domain="maze12")
    out = tmp_path / "zenoh"
    run = HandRun(procs, exp, out)
    done_before, done_after = kill_mentor_after(run, KILL_AFTER)
    world_code, observer_code, mentor_code = run.finish()
    assert (world_code, observer_code, mentor_code) == (3, 0, -signal.SIGKILL), run.world.stderr()
    rows = read_csv(out / "games.csv")
    assert len(rows) == KILL_GAMES * 2
    mentor = {int(r["game"]): r for r in rows if r["agent"] == "mentor"}
    for g in range(done_before):
        assert mentor[g]["noops"] == "0", g
    for g in range(done_after + 1, KILL_GAMES):
        # dead from the first step on: every step a no-op, so it never reaches a terminal
        assert (mentor[g]["noops"], mentor[g]["steps"]) == (str(MAX_STEPS), str(MAX_STEPS)), g
        assert mentor[g]["start_state"] == mentor[g]["end_state"]
    info = summary(out)
    total_noops = sum(int(r["noops"]) for r in rows)
    assert info["wire"]["missing_actions"] == total_noops
    assert total_noops >= (KILL_GAMES - done_after - 1) * MAX_STEPS
    assert info["status"] == "degraded"
    [(agent, what, game)] = lost_at(info)
    # the game in progress at the kill; or the next, when the kill lands after a game was
    # played and before its rows were written (seen once in CI: lost at game 4, 3 written)
    assert (agent, what) == ("mentor", "lost") and done_before <= game <= done_after + 1, game
    assert f"run degraded: mentor lost in ignored seed 1 at game {game}" in run.world.stderr()
    replies = negotiations(events(out))
    assert {r for g, _, r in replies if g < done_before} == {"ignores_offers"}
    late = {r for g, _, r in replies if g > done_after}
    assert late == {"timeout"}, late


@pytest.mark.timeout(180)
def test_a_restarted_mentor_is_seated_at_the_next_game(procs: ProcessGroup, tmp_path: Path) -> None:
    """A new process for the lost seat joins, is welcomed to the run and plays from the
    next game on (no no-ops from then); the run still ends degraded, saying both."""
    exp = write_experiment(tmp_path, "kill", KILL, domain="maze12")
    out = tmp_path / "zenoh"
    # long enough that the run cannot end before a new process has started and joined
    # (40 games take about a second once the mentor is gone; a process start, 1-3 s)
    run = HandRun(procs, exp, out, "--games", str(RESTART_GAMES))
    kill_mentor_after(run, KILL_AFTER)
    wait_until(lambda: "agent mentor left the run" in run.world.stderr(), EXIT_TIMEOUT_S,
               "the world seeing the mentor go")  # fmt: skip
    run.mentor = procs.agent("mentor", run.world.run, "mentor", run.world.endpoint)
    assert run.finish() == (3, 0, 0), run.world.stderr()
    info = summary(out)
    [(_, lost, g_lost), (agent, back, g_back)] = lost_at(info)
    assert (agent, lost, back) == ("mentor", "lost", "rejoined") and g_back > g_lost
    assert g_back < RESTART_GAMES, "never seated again: nothing tested"
    mentor = {int(r["game"]): r for r in read_csv(out / "games.csv") if r["agent"] == "mentor"}
    assert sorted(mentor) == list(range(RESTART_GAMES))
    assert all(mentor[g]["noops"] == "0" for g in range(g_back, RESTART_GAMES))
    assert all(mentor[g]["noops"] == str(MAX_STEPS) for g in range(g_lost + 1, g_back))
    replies = negotiations(events(out))
    assert {r for g, _, r in replies if g >= g_back} == {"ignores_offers"}


@pytest.mark.timeout(180)
def test_stop_policy_ends_the_run_and_resume_finishes_it(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """``--on-agent-lost stop``: the world stops before the next game (exit 4, status
    stopped); ``--resume`` with fresh agents replays the unfinished run from its start,
    and the folder ends byte-identical to an undisturbed in-process run."""
    exp = write_experiment(tmp_path, "kill", KILL, domain="maze12")
    out = tmp_path / "zenoh"
    run = HandRun(procs, exp, out, "--on-agent-lost", "stop")
    kill_mentor_after(run, KILL_AFTER)
    assert run.finish()[:2] == (4, 0), run.world.stderr()
    info = summary(out)
    assert info["status"] == "stopped" and lost_at(info)[0][:2] == ("mentor", "lost")
    assert "run stopped" in run.world.stderr()
    assert games_done(out) < KILL_GAMES
    again = HandRun(procs, exp, out, "--resume")
    assert again.finish() == (0, 0, 0), again.world.stderr()
    assert summary(out)["status"] == "complete"
    sim = tmp_path / "sim"
    run_sim(exp, sim)
    assert_same_results(out, sim)


@pytest.mark.timeout(180)
def test_ail_run_restarts_a_dead_agent(procs: ProcessGroup, tmp_path: Path) -> None:
    """SIGKILL one agent of ``ail run``: the launcher starts it again, the world seats it
    at the next game, the run completes degraded (exit 3), and no process is left."""
    out = tmp_path / "run"
    launcher = procs.start("ail-run", [*CLI, "run", "fig2b", "--seeds", "1", "--games", "30",
                                       "--out", str(out), "--quiet"])  # fmt: skip
    kids = run_children(launcher)
    wait_until(lambda: games_done(out) >= 1 or launcher.proc.poll() is not None,
               EXIT_TIMEOUT_S, "a finished game")  # fmt: skip
    assert launcher.proc.poll() is None, "ail run ended before the kill"
    os.kill(kids["mentor"], signal.SIGKILL)
    assert launcher.wait(EXIT_TIMEOUT_S) == 3, launcher.stderr()
    err = launcher.stderr()
    assert "agent 'mentor' exited with code -9; started again (1/3)" in err
    assert "run degraded: mentor lost in" in err and "mentor rejoined in" in err
    info = summary(out)
    assert info["status"] == "degraded"
    departures = lost_at(info)
    # lost, then back; a restart slower than the rest of its run (a loaded machine) is
    # also missing from the next run's start, one "lost before its first game" more
    (first, *between, last) = departures
    assert first[:2] == ("mentor", "lost") and last[:2] == ("mentor", "rejoined"), departures
    assert all(d == ("mentor", "lost", -1) for d in between) and len(between) <= 1, departures
    assert games_done(out) == 2 * 30  # every game of both conditions was played
    for name, pid in kids.items():
        assert not alive(pid), f"ail run left its {name} (pid {pid}) running"
    assert processes_matching(f"fig2b-{launcher.pid}-") == []


def run_children(launcher: Child) -> dict[str, int]:
    """The world's and the agents' PIDs of a running ``ail run``."""
    kids: dict[str, int] = {}

    def seated() -> bool:
        for pid in children_of(launcher.pid):
            cmd = cmdline(pid).split()
            # python -m ail.entry <command> ...; a child not yet exec'd shows "run", ours
            if len(cmd) > 3 and cmd[3] in ("world", "observer", "mentor"):
                kids[cmd[3]] = pid
        return len(kids) == 3 or launcher.proc.poll() is not None

    wait_until(seated, EXIT_TIMEOUT_S, "the world and both agents of ail run")
    assert sorted(kids) == ["mentor", "observer", "world"], kids
    return kids


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGKILL])
def test_a_signal_to_ail_run_stops_every_child(
    procs: ProcessGroup, tmp_path: Path, sig: signal.Signals
) -> None:
    """SIGTERM, SIGINT or SIGHUP: ``ail run`` stops its children and exits 128 + signal;
    even SIGKILL, which it cannot catch, takes them along (they die with their parent)."""
    out = tmp_path / "run"
    launcher = procs.start("ail-run", [*CLI, "run", "fig2b", "--seeds", "1", "--games", "400",
                                       "--out", str(out), "--quiet"])  # fmt: skip
    kids = run_children(launcher)
    wait_until(lambda: games_done(out) >= 1 or launcher.proc.poll() is not None,
               EXIT_TIMEOUT_S, "a finished game")  # fmt: skip
    launcher.proc.send_signal(sig)
    code = launcher.wait(EXIT_TIMEOUT_S)
    assert code == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + sig), launcher.stderr()
    wait_until(lambda: not any(alive(p) for p in kids.values()), 10.0,
               "every child of ail run to stop")  # fmt: skip
    assert processes_matching(f"fig2b-{launcher.pid}-") == []
    assert summary(out)["status"] in ("interrupted", "running")
