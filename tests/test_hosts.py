"""Many agents per process (``agent.host``): the same results, its own end, its own login.

- ``ail run --agents-per-process K`` packs a kind's agents into hosts and writes exactly
  what ``ail sim`` writes (which one process per agent does too: test_distributed), also
  with ``--secure``, where each host logs in as itself;
- a host ends when the last of its agents got its Shutdown, not at the first;
- names (``--name``, ``--count``) and host maps are checked up front, precisely;
- a host's login is allowed its own agents' keys and no other agent's, over real sessions.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import pytest
import zenoh
from conftest import (
    CLI,
    EXIT_TIMEOUT_S,
    ProcessGroup,
    assert_same_results,
    processes_matching,
    run_sim,
)

from agent.host import hosted_names
from ail.cli import main
from ail.config import load_experiment
from ail.launcher import PACK_ABOVE, AgentProcess, Launch, launch, processes
from protocol import codec, keys
from protocol.acl import WATCHER, WORLD, access_control, write_deployment
from protocol.errors import InvalidValueError
from protocol.messages import Kind, Shutdown
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config

pytestmark = pytest.mark.usefixtures("no_stray_children")

MARKETS = Path(__file__).resolve().parent / "experiments"
OBS1_MEN3 = MARKETS / "obs1_men3.toml"
MARKET10 = MARKETS / "market10.toml"  # 10 agents: more than PACK_ABOVE


# ------------------------------------------------------------------ ail run with hosts


@pytest.mark.timeout(120)
@pytest.mark.parametrize("secure", [False, True], ids=["peer", "secure"])
def test_a_host_of_three_mentors_writes_what_sim_writes(tmp_path: Path, secure: bool) -> None:
    """obs1_men3's three mentors in one host process, its observer alone: the results
    equal ``ail sim``'s byte for byte; in a secure run the host logs in as itself."""
    zen, sim = tmp_path / "run", tmp_path / "sim"
    flags = ["--games", "4"]
    extra = ["--agents-per-process", "3", "--quiet", *(["--secure"] if secure else [])]
    assert main(["run", str(OBS1_MEN3), "--out", str(zen), *flags, *extra]) == 0
    assert processes_matching(f"obs1_men3-{os.getpid()}-") == []
    run_sim(OBS1_MEN3, sim, *flags)
    assert_same_results(zen, sim)
    info = json.loads((zen / "summary.json").read_text())
    assert (info["status"], info["departures"]) == ("complete", [])
    assert info["wire"]["bad_joins"] == 0
    # the three mentors were asked together (PROTOCOL §8.11): at least once per game
    assert info["wire"]["by_kind"].get("batch_queries", 0) >= 4, info["wire"]


@pytest.mark.timeout(120)
def test_a_large_experiment_is_packed_by_default_and_writes_what_sim_writes(
    tmp_path: Path,
) -> None:
    """Ten agents (more than ``PACK_ABOVE``) with no ``--agents-per-process``: ``ail run``
    starts two agent processes, the observers' host and the eight mentors' host, and the
    results equal ``ail sim``'s byte for byte."""
    cfg = load_experiment(str(MARKET10))
    assert len(cfg.agents) > PACK_ABOVE
    handle = Launch()
    zen, sim = tmp_path / "run", tmp_path / "sim"
    assert launch(str(MARKET10), cfg, zen, quiet=True, handle=handle) == 0
    assert sorted(handle.agents) == ["host-mentor-1", "host-observer-1"]
    assert processes_matching(f"market10-{os.getpid()}-") == []
    run_sim(MARKET10, sim)
    assert_same_results(zen, sim)


def test_packing_rule() -> None:
    cfg = load_experiment(str(OBS1_MEN3))
    assert processes(cfg) == {a.name: AgentProcess(str(a.kind), (a.name,)) for a in cfg.agents}
    assert processes(cfg, 2) == {
        "observer": AgentProcess("observer", ("observer",)),
        "host-mentor-1": AgentProcess("mentor", ("m1", "m2")),
        "m3": AgentProcess("mentor", ("m3",)),
    }
    assert list(processes(cfg, 16)) == ["observer", "host-mentor-1"]
    with pytest.raises(ValueError, match="positive integer"):
        processes(cfg, 0)


# ------------------------------------------------------------------ a host's own end


@pytest.mark.parametrize("count", [2, 3], ids=["its_agents", "and_one_without_a_seat"])
def test_a_host_ends_when_its_last_agent_is_shut_down(
    procs: ProcessGroup, tmp_path: Path, count: int
) -> None:
    """Two mentors in one ``ail mentor --name m --count 2``: the first's Shutdown leaves
    the host serving the second (which still answers), the second's ends it with 0, and
    ``--stats`` holds each agent's counters by name. With ``--count 3`` the run has no
    seat for ``m3``: the host serves the two that have one (which the run may already be
    playing with) and exits 1 at its end, naming ``m3``."""
    from world_server.node import WorldNode

    run, endpoint = procs.run_id("host"), free_tcp_endpoint()
    stats = tmp_path / "stats.json"
    names = ("m1", "m2")
    with open_session(zenoh_config(listen=[endpoint])) as session:
        world = WorldNode(session, run, dict.fromkeys(names, Kind.MENTOR))
        try:
            cmd = [*CLI, "mentor", "--run", run, "--name", "m", "--count", str(count),
                   "--connect", endpoint, "--stats", str(stats)]  # fmt: skip
            host = procs.start("host", cmd)
            world.wait_for_agents(EXIT_TIMEOUT_S)
            for name in names:  # m2 answering after m1's Shutdown: the host still serves
                assert host.proc.poll() is None, f"the host ended before {name}'s Shutdown"
                key, bye = keys.agent_control(run, name), codec.encode(Shutdown())
                replies = list(session.get(key, payload=bye, timeout=10.0))
                assert [r.ok is not None for r in replies] == [True], host.stderr()
            assert host.wait() == (0 if count == 2 else 1), host.stderr()
        finally:
            world.close()
    if count == 3:
        assert "the world refused agent 'm3': refused: no such seat" in host.stderr()
    got = json.loads(stats.read_text())
    assert sorted(got) == [f"m{i}" for i in range(1, count + 1)]
    assert all(got[n]["handled"] == {"Shutdown": 1} for n in names)


# ------------------------------------------------------------------ names, checked


@pytest.mark.parametrize(
    ("names", "count", "expected"),
    [(["m"], 3, ("m1", "m2", "m3")), (["a", "b"], None, ("a", "b")), (["x"], None, ("x",))],
)
def test_hosted_names(names: list[str], count: int | None, expected: tuple[str, ...]) -> None:
    assert hosted_names(names, count) == expected


@pytest.mark.parametrize(
    ("names", "count", "field", "expected"),
    [
        (["a", "b"], 2, "--count", "exactly one --name (the prefix)"),
        (["a", "a"], None, "--name", "distinct agent names"),
        (["bad name"], None, "--name", "1 to 64 characters"),
        (["m"], 0, "--count", "a positive integer"),
        ([], None, "--name", "at least one agent name"),
        (["world"], None, "--name", "a name other than world, watcher, router, _combined"),
        (["m", "router"], None, "--name", "a name other than"),
        (["_combined"], None, "--name", "a name other than"),
    ],
)
def test_bad_names_are_refused(names: list[str], count: int | None, field: str,
                               expected: str) -> None:  # fmt: skip
    with pytest.raises(InvalidValueError) as err:
        hosted_names(names, count)
    assert err.value.field == field
    assert err.value.expected is not None and err.value.expected.startswith(expected)


def test_the_cli_refuses_bad_names_before_any_session(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["mentor", "--run", "r", "--name", "a", "--name", "a", "--connect", "tcp/x:1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "ail mentor: error:" in err and "--name" in err and "distinct agent names" in err


SEATS = {"observer": Kind.OBSERVER, "m1": Kind.MENTOR, "m2": Kind.MENTOR, "m3": Kind.MENTOR}


@pytest.mark.parametrize(
    ("hosts", "field"),
    [
        ({"m1": ["m2"]}, "hosts"),  # an agent's name
        ({WORLD: ["m1"]}, "hosts"),  # reserved
        ({"h": []}, "hosts['h']"),
        ({"h": ["nobody"]}, "hosts['h']"),
        ({"h": ["m1"], "g": ["m1"]}, "hosts['g']"),
        ({"bad host": ["m1"]}, "host"),
    ],
)
def test_bad_host_maps_are_refused(hosts: dict[str, list[str]], field: str) -> None:
    with pytest.raises(InvalidValueError) as err:
        access_control("r", SEATS, hosts=hosts)
    assert err.value.field == field


# ------------------------------------------------------------------ a host's login


def test_a_hosts_rules_are_the_union_of_its_agents_rules_and_no_more() -> None:
    acl = access_control("r", SEATS, hosts={"h": ["m1", "m2"]})
    subjects = {s["id"] for s in acl["subjects"]}  # type: ignore[attr-defined]
    assert subjects == {f"user-{u}" for u in (WORLD, WATCHER, "observer", "m3", "h")}
    rules = {r["id"]: r for r in acl["rules"]}  # type: ignore[attr-defined]
    (policy,) = [p for p in acl["policies"] if p["subjects"] == ["user-h"]]  # type: ignore[attr-defined]
    exprs = {e for rid in policy["rules"] for e in rules[rid]["key_exprs"]}
    for mine in ("m1", "m2"):
        assert {keys.act("r", mine), keys.agent_control("r", mine), keys.join("r", mine)} <= exprs
    assert not any("m3" in e or "observer" in e for e in exprs), exprs


@pytest.mark.timeout(60)
def test_a_host_cannot_act_for_an_agent_it_does_not_host(tmp_path: Path) -> None:
    """Over a real router: the host's session publishes on m3's act key (not hosted),
    then on m1's (hosted); m1's arrives, m3's never does (the same link keeps order)."""
    run = "hosts-acl"
    files = write_deployment(run, SEATS, free_tcp_endpoint(), tmp_path, hosts={"h": ["m1", "m2"]})
    assert set(files) == {WORLD, WATCHER, "observer", "m3", "h"}
    got: list[str] = []
    arrived = threading.Event()

    def on_act(sample: zenoh.Sample) -> None:
        got.append(str(sample.key_expr))
        if got[-1] == keys.act(run, "m1"):
            arrived.set()

    with open_session(zenoh_config(config_file=str(files[WORLD]))) as world:
        sub = world.declare_subscriber(keys.act_all(run), on_act)
        with open_session(zenoh_config(config_file=str(files["h"]))) as host:
            pubs = [host.declare_publisher(keys.act(run, a),
                                           congestion_control=zenoh.CongestionControl.BLOCK)
                    for a in ("m3", "m1")]  # fmt: skip
            for _ in range(100):  # until the router has the world's subscriber routed
                for pub in pubs:
                    pub.put(b"x")
                if arrived.wait(0.1):
                    break
        sub.undeclare()  # type: ignore[no-untyped-call]
    assert arrived.is_set(), "the host's own agent's action never arrived"
    assert keys.act(run, "m3") not in got, got
