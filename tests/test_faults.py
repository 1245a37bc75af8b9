"""Faults that must neither hang a run nor pass for success (issue 11.3-11.4).

Real processes over loopback Zenoh, each started through the ``procs`` fixture:

- a mentor that holds every proposal open: the game's control budget ends the
  negotiation, so a game costs ``--game-timeout`` plus two floors, not a phase per round;
- a mentor that never acts: one step deadline per game, then it is not waited for;
- the world of a secure run SIGKILLed: its agents exit 3 within seconds;
- agents started before their secure world (a router that is not there yet): they
  wait for it and the run completes;
- an agent paused past the lease: the world frees its seat, the agent sees the world's
  token come back, joins again and plays from the next game; the run ends degraded.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from conftest import (
    CLI,
    EXIT_TIMEOUT_S,
    READY_TIMEOUT_S,
    Child,
    ProcessGroup,
    _readline,
    assert_same_results,
    games_done,
    read_csv,
    read_events,
    wait_until,
    write_experiment,
)

from ail.cli import main
from protocol.zconfig import free_tcp_endpoint

ROGUE = (sys.executable, str(Path(__file__).resolve().parent / "rogue_agent.py"))
MAX_STEPS = 150
EXPERIMENT = """\
seeds = [1]
games = 3
max_steps = 150

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
pricing = "bayes"
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"

[[conditions]]
name = "paid"
description = "The observer offers; the mentor answers (or not)."
"""


def summary(out: Path) -> dict[str, Any]:
    result: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return result


def rogue_mentor(procs: ProcessGroup, world: Any, mode: str, kind: str = "mentor") -> Child:
    cmd = [*ROGUE, "--mode", mode, "--kind", kind, "--run", world.run, "--name", kind,
           "--connect", world.endpoint]  # fmt: skip
    return procs.start(f"rogue-{mode}", cmd)


@pytest.mark.timeout(120)
def test_a_mentor_holding_every_query_costs_a_game_its_budget(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """It holds each game's start, proposals, end and settlement: a phase (5 s) each, 20 s
    a game, before the budget; with the game's budget (3 s) the negotiation ends once it
    is spent and the end and settlement wait a floor (1 s) each: 5 s a game."""
    games, budget, phase = 2, 3.0, 5.0
    exp = write_experiment(tmp_path, "hold", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    world = procs.world(exp, out, "--games", str(games), "--phase-timeout", str(phase),
                        "--game-timeout", str(budget), "--step-timeout", "0.5")  # fmt: skip
    observer = procs.agent("observer", world.run, "observer", world.endpoint)
    t0 = time.monotonic()
    rogue = rogue_mentor(procs, world, "hold")
    assert (world.wait(), observer.wait(), rogue.wait()) == (3, 0, 0), world.stderr()
    assert "mentor silent in paid seed 1 at game 0" in world.stderr()  # not plain success
    took = time.monotonic() - t0
    by_kind = summary(out)["wire"]["by_kind"]
    # each held query ends in Zenoh's own Timeout reply: game start, end and settlement
    assert by_kind["error_transport"] >= 3 * games, by_kind
    evs = read_events(out)
    assert [e for e in evs if e["type"] == "Offer"], "the observer made no offer"
    assert by_kind["game_budget_spent"] >= 1, by_kind  # a proposal round it cut
    assert {e["reason"] for e in evs if e["type"] == "Answer"} == {"timeout"}
    # 2 x 5 s held, a missed step each (0.5 s: it never learns the game), the start-up of
    # a mentor process, the games themselves
    assert took < games * (budget + 2 * 1.0 + 0.5) + 12.0, took  # 2 x 20 s = 40 s without
    assert len(read_csv(out / "games.csv")) == games * 2


@pytest.mark.timeout(150)
def test_an_agent_flooding_replies_to_its_own_queries_stalls_nothing(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """The mentor (the later seat) answers each of its queries with 1,000 garbage replies
    first: into a bounded channel they filled it while the world read the observer's,
    the Zenoh thread delivering them blocked, and with it every reply, the observer's
    too; the world hung for ever (attacker review, session 13; with 300 replies the
    innocent observer was named lost and silent). Now the world keeps a few replies per
    query, drops the rest (counted) and plays on: degraded, the mentor alone named."""
    games = 2
    exp = write_experiment(tmp_path, "flood", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    world = procs.world(exp, out, "--games", str(games), "--phase-timeout", "5",
                        "--game-timeout", "10", "--step-timeout", "0.5")  # fmt: skip
    observer = procs.agent("observer", world.run, "observer", world.endpoint)
    rogue = rogue_mentor(procs, world, "flood")
    assert (world.wait(90), observer.wait(), rogue.wait()) == (3, 0, 0), world.stderr()
    said = world.stderr()
    assert "mentor silent" in said and "observer silent" not in said, said
    assert "observer lost" not in said, said
    assert "rogue: flooded a query" in rogue.stderr()
    assert summary(out)["wire"]["by_kind"]["replies_dropped"] >= 900, summary(out)["wire"]
    assert len(read_csv(out / "games.csv")) == games * 2


@pytest.mark.timeout(120)
def test_a_query_in_flight_to_a_process_that_dies_ends_when_its_token_goes(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """The mentor holds the first game's start and is SIGKILLed holding it: the world does
    not wait for the 60 s phase, and plays the run to its (degraded) end. (The world stops
    waiting for a query when its agent's token goes; Zenoh also ends this query when the
    link closes, so this passes without that rule too. The case the rule is for, a query
    that Zenoh keeps open after its agent died, was seen twice under load, once in CI and
    once in `test_stop_policy_ends_the_run_and_resume_finishes_it`: the world stuck in
    the proposals' query for the whole phase. It was not reproduced on demand.)"""
    games, phase = 3, 60.0
    exp = write_experiment(tmp_path, "died", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    world = procs.world(exp, out, "--games", str(games), "--phase-timeout", str(phase),
                        "--game-timeout", "120", "--step-timeout", "0.5")  # fmt: skip
    observer = procs.agent("observer", world.run, "observer", world.endpoint)
    rogue = rogue_mentor(procs, world, "hold")
    wait_until(lambda: "rogue: holding query 1" in rogue.stderr(), 30.0, "a held query")
    t0 = time.monotonic()
    os.kill(rogue.pid, signal.SIGKILL)
    assert (world.wait(), observer.wait()) == (3, 0), world.stderr()
    took = time.monotonic() - t0
    assert took < phase / 3, took  # 3 games with the mentor gone: a few seconds
    assert "agent mentor left the run" in world.stderr()
    assert len(read_csv(out / "games.csv")) == games * 2
    assert summary(out)["status"] == "degraded"


@pytest.mark.timeout(120)
def test_a_mentor_that_never_acts_costs_one_step_deadline_per_game(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """Without the rule every one of its 150 steps would wait the deadline (150 s a game)."""
    games, step = 3, 1.0
    exp = write_experiment(tmp_path, "mute", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    t0 = time.monotonic()
    world = procs.world(exp, out, "--games", str(games), "--step-timeout", str(step))
    observer = procs.agent("observer", world.run, "observer", world.endpoint)
    rogue = rogue_mentor(procs, world, "mute")
    assert (world.wait(), observer.wait(), rogue.wait()) == (3, 0, 0), world.stderr()
    assert [(d["agent"], d["what"]) for d in summary(out)["departures"]] == [("mentor", "silent")]
    took = time.monotonic() - t0
    info = summary(out)
    assert info["wire"]["by_kind"]["slow_agent"] == games  # once per game, at its first step
    mentor = [r for r in read_csv(out / "games.csv") if r["agent"] == "mentor"]
    assert [r["noops"] for r in mentor] == [str(MAX_STEPS)] * games
    # and whose they are: every count is the mentor's, the observer has none
    mine = info["wire"]["by_agent"]
    assert set(mine) == {"mentor"}, mine
    assert mine["mentor"]["slow_agent"] == games
    assert mine["mentor"]["missing_actions"] == info["wire"]["missing_actions"] == games * MAX_STEPS
    assert took < games * step + 40.0, took


# ------------------------------------------------------------------- secure runs


def secure_deployment(tmp_path: Path, run: str, *flags: str) -> tuple[str, Path]:
    endpoint = free_tcp_endpoint()
    acl = tmp_path / "acl"
    cmd = ["acl", "fig2b", "--run", run, "--listen", endpoint, "--out", str(acl), *flags]
    assert main(cmd) == 0
    return endpoint, acl


def secure_world(procs: ProcessGroup, run: str, acl: Path, out: Path, *flags: str) -> Child:
    procs.markers.append(str(out))
    cmd = [*CLI, "world", "fig2b", "--run", run, "--config", str(acl / "world.json5"),
           "--out", str(out), "--quiet", "--seeds", "1", *flags]  # fmt: skip
    world = procs.start("world", cmd, stdout=subprocess.PIPE)
    line = _readline(world.proc.stdout, READY_TIMEOUT_S)
    assert line.startswith(f"READY {run} "), f"world said {line!r}; stderr:\n{world.stderr()}"
    return world


def secure_agents(procs: ProcessGroup, run: str, acl: Path) -> list[Child]:
    configs = {n: str(acl / f"{n}.json5") for n in ("observer", "mentor")}
    return [procs.start(n, [*CLI, n, "--run", run, "--name", n, "--config", c])
            for n, c in configs.items()]  # fmt: skip


@pytest.mark.timeout(120)
def test_agents_exit_3_soon_after_their_secure_world_dies(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    run = procs.run_id("secure-kill")
    _, acl = secure_deployment(tmp_path, run)
    out = tmp_path / "out"
    world = secure_world(procs, run, acl, out, "--games", "400")
    agents = secure_agents(procs, run, acl)
    wait_until(lambda: games_done(out) >= 1 or world.proc.poll() is not None, EXIT_TIMEOUT_S,
               "a finished game")  # fmt: skip
    os.kill(world.pid, signal.SIGKILL)
    t0 = time.monotonic()
    codes = [a.wait(20.0) for a in agents]
    assert codes == [3, 3], [a.stderr() for a in agents]
    assert time.monotonic() - t0 < 15.0
    assert all("the world vanished without a Shutdown" in a.stderr() for a in agents)


@pytest.mark.timeout(120)
def test_a_run_through_ail_router_with_passwords_and_access_control(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """``ail acl --router``: a router process of its own holds the passwords and the
    policy, the world is a client like its agents; the run equals ``ail sim``, and the
    listen-only watcher gets every key the world publishes (before, only the states: the
    world's login did not learn of subscribers to the others, so it sent them nowhere)."""

    from protocol import keys
    from protocol.zconfig import open_session, zenoh_config

    run = procs.run_id("router-apart")
    _, acl = secure_deployment(tmp_path, run, "--router")
    router = procs.start("router", [*CLI, "router", "--config", str(acl / "router.json5")],
                         stdout=subprocess.PIPE)  # fmt: skip
    line = _readline(router.proc.stdout, READY_TIMEOUT_S)
    assert line.startswith("READY router "), f"router said {line!r}; {router.stderr()}"
    out = tmp_path / "out"
    seen = {name: 0 for name in ("game", "states", "events")}

    def count(name: str) -> Any:
        def on(_: zenoh.Sample) -> None:
            seen[name] += 1

        return on

    with open_session(zenoh_config(config_file=str(acl / "watcher.json5"))) as watcher:
        for name in seen:
            watcher.declare_subscriber(getattr(keys, name)(run), count(name))
        world = secure_world(procs, run, acl, out, "--games", "4")
        agents = secure_agents(procs, run, acl)
        assert (world.wait(), *[a.wait() for a in agents]) == (0, 0, 0), world.stderr()
    assert all(n > 0 for n in seen.values()), seen
    router.proc.send_signal(signal.SIGTERM)
    assert router.wait() == 128 + signal.SIGTERM
    sim = tmp_path / "sim"
    assert main(["sim", "fig2b", "--seeds", "1", "--games", "4", "--out", str(sim), "--quiet",
                 "--jobs", "1"]) == 0  # fmt: skip
    assert_same_results(out, sim)


@pytest.mark.timeout(120)
def test_agents_started_before_their_secure_world_wait_for_it(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    run = procs.run_id("secure-late")
    _, acl = secure_deployment(tmp_path, run)
    out = tmp_path / "out"
    agents = secure_agents(procs, run, acl)  # no router yet: they cannot open a session
    time.sleep(0)  # (no readiness to wait for: the point is that nothing is there yet)
    assert [a.proc.poll() for a in agents] == [None, None]
    world = secure_world(procs, run, acl, out, "--games", "4")
    assert (world.wait(), *[a.wait() for a in agents]) == (0, 0, 0), world.stderr()
    assert summary(out)["status"] == "complete"


# ---------------------------------------------------------------- a paused agent

PAUSE = EXPERIMENT.replace('name = "paid"', 'name = "ignored"') + "[conditions.agents.mentor]\n"
PAUSE += "mentor.responds = false\n"


@pytest.mark.timeout(180)
def test_an_agent_paused_past_the_lease_rejoins_at_a_later_game(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """SIGSTOP the mentor for three leases: the world frees its seat (its token went)
    and plays on; on SIGCONT the mentor sees the world's token again, joins again and is
    welcomed before the next game; the run ends degraded and every process exits."""
    games, lease_ms = 300, 1000
    exp = write_experiment(tmp_path, "pause", PAUSE, domain="maze12")
    out = tmp_path / "out"
    lease = ("--lease-ms", str(lease_ms))
    world = procs.world(exp, out, "--games", str(games), *lease)
    observer = procs.agent("observer", world.run, "observer", world.endpoint, *lease)
    mentor = procs.agent("mentor", world.run, "mentor", world.endpoint, *lease)
    wait_until(lambda: games_done(out) >= 2 or world.proc.poll() is not None, EXIT_TIMEOUT_S,
               "two finished games")  # fmt: skip
    os.kill(mentor.pid, signal.SIGSTOP)
    try:
        wait_until(lambda: "agent mentor left the run" in world.stderr(), 10 * lease_ms / 1000,
                   "the world seeing the paused mentor go")  # fmt: skip
        paused_at = games_done(out)
    finally:
        os.kill(mentor.pid, signal.SIGCONT)
    assert paused_at < games - 20, "the run ended during the pause: nothing tested"
    assert (world.wait(EXIT_TIMEOUT_S * 2), observer.wait(), mentor.wait()) == (3, 0, 0), (
        world.stderr()
    )
    info = summary(out)
    assert info["status"] == "degraded"
    moves = [(d["agent"], d["what"]) for d in info["departures"]]
    assert moves == [("mentor", "lost"), ("mentor", "rejoined")], info["departures"]
    back = info["departures"][1]["game"]
    rows = {int(r["game"]): r for r in read_csv(out / "games.csv") if r["agent"] == "mentor"}
    assert all(rows[g]["noops"] == "0" for g in range(back, games))
    assert "joining again" in mentor.stderr()


# ------------------------------------------------------------- a world that cannot run


@pytest.mark.timeout(60)
def test_a_world_that_cannot_run_says_why_in_one_line(procs: ProcessGroup, tmp_path: Path) -> None:
    """Its agents never come (the join timeout), or its endpoint is taken: exit 1 and one
    line on stderr, no traceback; nothing is written."""
    out = tmp_path / "out"
    run = procs.run_id("lonely")
    lonely = procs.start("world", [*CLI, "world", "fig2b", "--run", run, "--out", str(out),
                                   "--quiet", "--join-timeout", "1"])  # fmt: skip
    assert lonely.wait() == 1
    said = "ail world: agents ['mentor', 'observer'] did not join within 1 s"
    assert lonely.stderr().strip() == said
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        taken = procs.start("world", [*CLI, "world", "fig2b", "--run", procs.run_id("taken"),
                                      "--listen", f"tcp/127.0.0.1:{port}", "--out", str(out),
                                      "--quiet"])  # fmt: skip
        assert taken.wait() == 1
    err = taken.stderr().strip()
    assert err.startswith("ail world: Zenoh: ") and "Address already in use" in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (out / "games.csv").exists()


def test_the_agents_of_a_run_that_never_starts_are_told_so(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """The mentor never comes: the world exits 1 at its join timeout, and the observer that
    did join gets a Shutdown (``interrupted``) and exits 0 then, rather than 3 after
    waiting for a world that is gone. The world listens on port 0: its READY line names
    the port it took, which the observer reaches."""
    from protocol import keys
    from protocol.zconfig import open_session, wait_for_tokens, zenoh_config

    run = procs.run_id("half")
    world = procs.world("fig2b", tmp_path / "out", "--join-timeout", "12", run=run,
                        endpoint="tcp/127.0.0.1:0")  # fmt: skip
    assert not world.endpoint.endswith(":0"), world.endpoint
    observer = procs.agent("observer", run, "observer", world.endpoint)
    with open_session(zenoh_config(connect=[world.endpoint])) as session:
        wait_for_tokens(session, keys.alive(run, "observer", "observer"), 1, 60.0)
    assert world.wait() == 1
    assert observer.wait() == 0, observer.stderr()
    assert "did not join" in world.stderr()


def test_a_token_lost_twice_before_it_returns_is_one_departure() -> None:
    """Zenoh may deliver a token's DELETE twice (zenoh#1438): the agent left once; a loss
    after its token came back is a second one."""
    from protocol.messages import Kind
    from protocol.zconfig import open_session, zenoh_config
    from world_server.node import ZenohHub
    from world_server.wire import Seating

    with open_session(zenoh_config()) as session:
        hub = ZenohHub(session, "run1", ["m1"], Seating({"m1": Kind.MENTOR}))
        try:
            hub.presence("m1", False)
            hub.presence("m1", False)
            assert [(d.agent, d.what) for d in hub.departures] == [("m1", "lost")]
            hub.presence("m1", True)
            hub.presence("m1", False)
            assert [(d.agent, d.what) for d in hub.departures] == [("m1", "lost")] * 2
        finally:
            hub.undeclare()


def test_a_world_whose_every_agent_is_gone_waits_for_them_once_before_a_game() -> None:
    """Nobody seated, nothing paces the world: it played the rest of its run in a second,
    before the agents ``ail run`` restarted were up. It waits for a first seat before the
    next game (up to the join timeout, as at its start), then the grace for the rest (one
    whose restarts ran out never comes: it waited the whole join timeout for it); once
    nobody came in time it plays on and never waits again; the stop policy stops."""
    from protocol.messages import GameStart, Kind
    from protocol.zconfig import open_session, zenoh_config
    from world_server.node import REJOIN_GRACE_S, ZenohHub
    from world_server.ports import RunStoppedError
    from world_server.wire import Deadlines, Seating

    waits: list[tuple[float, int | None]] = []

    def nobody_comes(timeout: float, at_least: int | None) -> None:
        waits.append((timeout, at_least))
        raise TimeoutError("agents ['m1'] did not join")

    two = Seating({"m1": Kind.MENTOR, "m2": Kind.MENTOR})

    def one_comes(timeout: float, at_least: int | None) -> None:
        waits.append((timeout, at_least))
        if at_least != 1:
            raise TimeoutError("agents ['m2'] did not join")
        two.secrets["m1"] = b"k" * 32

    seats = {"m1": Kind.MENTOR}
    with open_session(zenoh_config()) as session:
        hub = ZenohHub(session, "run1", ["m1"], Seating(seats), deadlines=Deadlines(join=70.0),
                       rejoin=nobody_comes)  # fmt: skip
        stop = ZenohHub(session, "run2", ["m1"], Seating(seats), stop_on_loss=True,
                        rejoin=nobody_comes)  # fmt: skip
        back = ZenohHub(session, "run3", ["m1", "m2"], two, deadlines=Deadlines(join=70.0),
                        rejoin=one_comes)  # fmt: skip
        try:
            hub.game_start(GameStart("r", 0, {"m1": 0}))
            hub.game_start(GameStart("r", 1, {"m1": 0}))
            assert waits == [(70.0, 1)]
            stop.agent_left("m1")
            with pytest.raises(RunStoppedError):
                stop.game_start(GameStart("r", 0, {"m1": 0}))
            assert waits == [(70.0, 1)]
            waits.clear()
            back.game_start(GameStart("r", 0, {"m1": 0, "m2": 0}))
            assert waits == [(70.0, 1), (REJOIN_GRACE_S, None)] and REJOIN_GRACE_S < 70.0
            del two.secrets["m1"]  # gone again: someone came back last time, so it waits
            back.game_start(GameStart("r", 1, {"m1": 0, "m2": 0}))
            assert len(waits) == 4
        finally:
            hub.undeclare()
            stop.undeclare()
            back.undeclare()


class _Token:
    """What the world's liveliness callback reads of a sample: its key and its kind."""

    def __init__(self, key: str, kind: Any) -> None:
        self.key_expr, self.kind = key, kind


@pytest.mark.timeout(150)
def test_a_duplicate_waiting_for_a_held_seat_does_not_hide_its_holders_death(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """A second ``ail mentor`` with the mentor's own login waits (refused: the seat is
    taken) and the holder is SIGKILLed meanwhile: the world must see the holder go, free
    the seat, and the seat must be played again from a later game. Zenoh merges the
    tokens of one key where they meet, so a waiting process's token can hide the end of
    the holder's: a clean-room review saw a restarted agent refused for all 15 s after
    such a kill (session 13). The reference agent now withdraws its token and control
    queryable between tries; this scenario held before that change too (the merge did
    not reproduce here), so it guards the behaviour, not the cause."""
    run = procs.run_id("secure-dup")
    _, acl = secure_deployment(tmp_path, run)
    out = tmp_path / "out"
    world = secure_world(procs, run, acl, out, "--games", "60", "--step-timeout", "0.5")
    observer, holder = secure_agents(procs, run, acl)
    wait_until(lambda: games_done(out) >= 1, EXIT_TIMEOUT_S * 2, "a first game")
    duplicate = procs.start("duplicate", [*CLI, "mentor", "--run", run, "--name", "mentor",
                                          "--config", str(acl / "mentor.json5")])  # fmt: skip
    wait_until(lambda: "the seat is taken" in duplicate.stderr(), EXIT_TIMEOUT_S * 2,
               "the duplicate refused")  # fmt: skip
    assert duplicate.proc.poll() is None and world.proc.poll() is None, duplicate.stderr()
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait()
    assert (world.wait(120), observer.wait(), duplicate.wait(30)) == (3, 0, 0), world.stderr()
    said = world.stderr()
    assert "mentor lost" in said and "mentor rejoined" in said, said
    rows = [r for r in read_csv(out / "games.csv") if r["agent"] == "mentor"]
    assert int(rows[-1]["noops"]) == 0, rows[-1]  # the last game was played by a mentor


def test_only_the_seat_holders_token_says_it_left() -> None:
    """A second process for a held seat declares its token under its own role (PROTOCOL
    §2), is refused and exits: its token's end is not the holder's, whose seat stays
    taken, before the run and during it; the holder's own token's end is a departure."""
    import zenoh

    from protocol import codec, keys
    from protocol.messages import JoinRequest, Kind
    from protocol.zconfig import open_session, zenoh_config
    from world_server.node import WorldNode, ZenohHub

    put, delete = zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE
    with open_session(zenoh_config()) as session:
        node = WorldNode(session, "run1", {"m1": Kind.MENTOR, "o1": Kind.OBSERVER})
        hub = None
        try:
            for name, kind in (("m1", Kind.MENTOR), ("o1", Kind.OBSERVER)):
                node.seating.join(name, codec.encode(JoinRequest(name, kind)))
            impostor = keys.alive("run1", "observer", "m1")
            node._on_alive(_Token(impostor, put))  # before the run
            node._on_alive(_Token(impostor, delete))
            assert "m1" in node.seating.secrets
            hub = ZenohHub(session, "run1", ["m1", "o1"], node.seating)
            node.attach(hub)
            node._on_alive(_Token(impostor, put))
            node._on_alive(_Token(impostor, delete))
            assert hub.departures == [] and "m1" in node.seating.secrets
            node._on_alive(_Token(keys.alive("run1", "mentor", "m1"), delete))
            assert [(d.agent, d.what) for d in hub.departures] == [("m1", "lost")]
            assert "m1" not in node.seating.secrets  # free for its return
        finally:
            if hub is not None:
                hub.undeclare()
            node.close()


def test_a_lost_agent_is_asked_nothing_until_it_is_welcomed_back() -> None:
    """PROTOCOL §8.10: proposals to a lost mentor, and answers to a lost observer, are not
    sent (its offers come back ``timeout``, it makes no more); a process paused past the
    lease that never joins again is sent nothing either."""
    from protocol.messages import Answers, Kind, Offer, Proposals
    from world_server.wire import Inbox, Seating, WireHub

    class Recording(WireHub):
        def __init__(self) -> None:
            super().__init__(["o", "m"], Seating({"o": Kind.OBSERVER, "m": Kind.MENTOR}))
            self.asked: list[set[str]] = []

        def _ask(self, requests: Any, inbox: Inbox[Any]) -> None:
            self.asked.append(set(requests))

    hub = Recording()
    o = Offer("o:1", 0, "o", "m", 1, 1, 2, 0.5)
    hub.propose({"m": Proposals("r", 0, (o,))})
    hub.answer({"o": Answers("r", 0, ())})
    assert hub.asked == [{"m"}, {"o"}]
    hub.agent_left("m")
    hub.agent_left("o")
    assert hub.propose({"m": Proposals("r", 0, (o,))}) == {}
    assert hub.answer({"o": Answers("r", 0, ())}) == {}
    assert hub.asked[2:] == [set(), set()]


@pytest.mark.timeout(120)
def test_an_agent_refused_a_held_seat_ends_soon_after_its_world(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """A second ``ail mentor`` for a held seat waits (the seat is taken) when the run ends:
    it saw the world go, yet retried to its --join-timeout (2 minutes) and outlived its
    run (clean-room review, session 13). It now gives up once the world that refused it
    has been gone WORLD_GRACE_S: exit 1, saying so."""
    from agent.node import WORLD_GRACE_S

    exp = write_experiment(tmp_path, "late", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    world = procs.world(exp, out, "--games", "400", "--step-timeout", "0.5")
    agents = [procs.agent(k, world.run, k, world.endpoint) for k in ("observer", "mentor")]
    wait_until(lambda: games_done(out) >= 1, EXIT_TIMEOUT_S * 2, "a first game")
    duplicate = procs.agent("mentor", world.run, "mentor", world.endpoint)
    wait_until(lambda: "the seat is taken" in duplicate.stderr(), EXIT_TIMEOUT_S * 2,
               "the duplicate refused")  # fmt: skip
    world.proc.send_signal(signal.SIGTERM)  # the run ends: its token goes
    assert world.wait() == 128 + signal.SIGTERM, world.stderr()
    t0 = time.monotonic()
    assert duplicate.wait(WORLD_GRACE_S + 15) == 1
    assert time.monotonic() - t0 < WORLD_GRACE_S + 10
    assert "went away" in duplicate.stderr(), duplicate.stderr()
    for a in agents:  # told (Shutdown interrupted): they end too
        a.wait()


def test_an_agent_killed_while_its_welcome_is_in_flight_is_lost_once() -> None:
    """Its Ack never comes and its token goes during the Welcome: one loss, said once
    (it was two identical ``lost`` entries at game -1: clean-room review, session 13); a
    later loss after it came back is a loss of its own."""
    from ail.config import load_experiment, resolve
    from ail.session import run_id, run_start, welcomes
    from protocol import codec
    from protocol.messages import JoinRequest, Kind
    from world_server.wire import Inbox, Seating, WireHub

    class Dying(WireHub):
        def __init__(self) -> None:
            seats = {"observer": Kind.OBSERVER, "mentor": Kind.MENTOR}
            super().__init__(list(seats), Seating(seats))

        def _ask(self, requests: Any, inbox: Inbox[Any]) -> None:
            self.agent_left("mentor")  # its token went meanwhile; nobody answers

    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=2)
    cond, domain = cfg.conditions[0], resolve(cfg)
    rid = run_id(cfg, cond.name, 1)
    hub = Dying()
    for name, kind in (("observer", Kind.OBSERVER), ("mentor", Kind.MENTOR)):
        hub.seating.join(name, codec.encode(JoinRequest(name, kind)))
    hub.welcome(
        run_start(cfg, domain, cond, 1), welcomes(cfg, domain, cfg.agents_for(cond), rid, 1)
    )
    said = [(d.agent, d.what) for d in hub.departures]
    assert said.count(("mentor", "lost")) == 1 and said.count(("observer", "lost")) == 1, said


@pytest.mark.timeout(120)
def test_an_agent_that_answers_each_step_just_in_time_costs_a_game_its_budget(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """The observer answers every step 0.3 s late, inside the 1 s deadline: 150 steps,
    45 s a game, nothing counted (the attacker review's attack 2: 0.45 s against 0.5 s
    stretched a 3 s game to 71 s). Once its answers have taken the game's budget (2 s) it
    is not waited for again that game: its actions are no-ops from then on."""
    games, budget = 2, 2.0
    exp = write_experiment(tmp_path, "dawdle", EXPERIMENT, domain="maze12")
    out = tmp_path / "out"
    t0 = time.monotonic()
    world = procs.world(exp, out, "--games", str(games), "--step-timeout", "1.0",
                        "--game-timeout", str(budget))  # fmt: skip
    mentor = procs.agent("mentor", world.run, "mentor", world.endpoint)
    rogue = rogue_mentor(procs, world, "dawdle", kind="observer")
    assert (world.wait(), mentor.wait(), rogue.wait()) == (3, 0, 0), world.stderr()
    assert [(d["agent"], d["what"]) for d in summary(out)["departures"]] == [("observer", "silent")]
    took = time.monotonic() - t0
    assert summary(out)["wire"]["by_kind"]["slow_agent"] == games
    observer = [r for r in read_csv(out / "games.csv") if r["agent"] == "observer"]
    # 2 s of 0.3 s answers is 7 steps acted; every other step of the 150 a no-op
    assert all(int(r["noops"]) >= MAX_STEPS - int(budget / 0.3) - 1 for r in observer), observer
    assert took < games * (2 * budget + 2.0) + 20.0, took  # 2 x 45 s without the budget


def test_an_answer_during_a_blocked_states_put_costs_the_agent_no_time() -> None:
    """A put of the states blocked by a frozen subscriber (congestion control BLOCK: a
    watcher's SIGSTOPped process) is not the agents' time: an Action that arrives while
    it lasts adds 0 to its agent's game budget (it added the whole block: attacker
    review), one after it the time since the put returned."""
    from protocol import codec, keys
    from protocol.messages import Action, Kind, StepRequest
    from protocol.zconfig import open_session, zenoh_config
    from world_server.node import ZenohHub
    from world_server.wire import Seating

    run, secret = f"putat-{os.getpid()}", b"s" * 32
    seating = Seating({"m": Kind.MENTOR})
    seating.secrets["m"] = secret

    class Sample:
        def __init__(self, t: int) -> None:
            self.key_expr = keys.act(run, "m")
            self.payload = zenoh.ZBytes(codec.encode(Action(run, 0, t, "m", 1), secret=secret))

    with open_session(zenoh_config()) as session:
        hub = ZenohHub(session, run, ["m"], seating)
        real_put = hub._states

        class Blocked:
            def put(self, data: bytes) -> None:
                time.sleep(0.3)  # the put blocks ...
                hub._on_action(Sample(0))  # ... and the answer arrives before it returns
                real_put.put(data)

        hub._states = Blocked()  # type: ignore[assignment]
        assert hub._step(b"", StepRequest(run, 0, 0, {"m": 0}, ("m",))) == {"m": 1}
        assert hub._took["m"] == 0.0
        hub._states = real_put
        hub.undeclare()
