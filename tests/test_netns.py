"""Hosts on one machine: network namespaces as hosts, joined by veth pairs and a bridge.

The router, the world and every agent each live in a namespace of their own with an
address that exists only there (10.77.0.0/24, the bridge in a namespace of its own too);
they reach each other only through the bridge, as hosts on a LAN do. The deployment is
the secure one (``ail acl --router``: passwords and the access policy held by an
``ail router`` apart). One mentor's link is rate-limited (``tc tbf``; these kernels
have no ``netem``). Then:

1. a short run of the shipped ``market`` (two observers, four mentors) completes through
   the router, and its files equal ``ail sim``'s byte for byte: the network changed
   nothing;
2. the same run with one mentor's link cut mid-run (``ip link set ... down``): the run
   completes, that mentor's later offers come back ``timeout``, and the results say the
   run was degraded (world exit 3, ``summary.json`` status and departures).

Skipped, saying why, where namespaces cannot be created (not root, no iproute2).
Everything created is removed, every process stopped by PID, whatever happens.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import (
    CLI,
    EXIT_TIMEOUT_S,
    READY_TIMEOUT_S,
    Child,
    ProcessGroup,
    _readline,
    assert_same_results,
    games_done,
    read_events,
    run_sim,
    wait_until,
)

from ail.cli import main
from ail.config import load_experiment

MARKET = "market"
SEED = ("--seeds", "1")
SUBNET = "10.77.0"
PORT = 7447


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def namespaces_work() -> str:
    """'' if namespaces can be made here, else why not."""
    if os.geteuid() != 0:
        return "not root: network namespaces need CAP_SYS_ADMIN"
    if shutil.which("ip") is None or shutil.which("tc") is None:
        return "iproute2 (ip, tc) is not installed"
    probe = f"ailp{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except (subprocess.CalledProcessError, OSError) as err:
        return f"ip netns add failed: {err}"
    _ip("netns", "del", probe)
    return ""


WHY_NOT = namespaces_work()
pytestmark = pytest.mark.skipif(bool(WHY_NOT), reason=WHY_NOT or "namespaces work")


class Hosts:
    """One namespace per host plus the bridge's; ``address(host)`` is its only address."""

    def __init__(self, names: list[str]) -> None:
        self.tag = f"ail{os.getpid() % 100000}"
        self.bridge = f"{self.tag}-br"
        self.names = names
        self.made: list[str] = []

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{self.names.index(host) + 1}"

    def dev(self, host: str) -> str:
        return f"v{self.names.index(host)}"  # the host's end, inside its namespace

    def up(self) -> None:
        _ip("netns", "add", self.bridge)
        self.made.append(self.bridge)
        _ip("-n", self.bridge, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge, "link", "set", "br0", "up")
        for i, host in enumerate(self.names):
            ns = self.ns(host)
            _ip("netns", "add", ns)
            self.made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            # the pair is made in the bridge's namespace; one end moves to the host's
            _ip("-n", self.bridge, "link", "add", f"p{i}", "type", "veth", "peer", "name",
                self.dev(host), "netns", ns)  # fmt: skip
            _ip("-n", self.bridge, "link", "set", f"p{i}", "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", self.dev(host))
            _ip("-n", ns, "link", "set", self.dev(host), "up")

    def slow(self, host: str, rate: str = "2mbit") -> None:
        """Rate-limit the host's link (tbf: the one shaper these kernels have)."""
        tbf = ["tbf", "rate", rate, "burst", "32kbit", "latency", "400ms"]
        cmd = self.cmd(host, "tc", "qdisc", "add", "dev", self.dev(host), "root", *tbf)
        subprocess.run(cmd, check=True, capture_output=True, timeout=10)

    def cut(self, host: str) -> None:
        _ip("-n", self.ns(host), "link", "set", self.dev(host), "down")

    def down(self) -> None:
        for ns in reversed(self.made):
            with contextlib.suppress(subprocess.CalledProcessError, OSError):
                _ip("netns", "del", ns)
        self.made.clear()

    def cmd(self, host: str, *args: str) -> list[str]:
        """``args`` run on ``host`` (``ip netns exec`` execs: the PID is the process's)."""
        return ["ip", "netns", "exec", self.ns(host), *args]


@contextlib.contextmanager
def hosts(names: list[str]) -> Iterator[Hosts]:
    h = Hosts(names)
    try:
        h.up()
        yield h
    finally:
        h.down()


def deploy(procs: ProcessGroup, h: Hosts, tmp: Path, out: Path, *world_flags: str,
           lease: str = "1000") -> tuple[Child, Child, dict[str, Child]]:  # fmt: skip
    """The secure deployment on the hosts: the router, the world, one process per agent."""
    cfg = load_experiment(MARKET)
    run = procs.run_id("netns")
    endpoint = f"tcp/{h.address('router')}:{PORT}"
    acl = tmp / "acl"
    assert main(["acl", str(MARKET), "--run", run, "--listen", endpoint, "--out", str(acl),
                 "--router"]) == 0  # fmt: skip
    serve = h.cmd("router", *CLI, "router", "--config", str(acl / "router.json5"))
    router = procs.start("router", serve, stdout=subprocess.PIPE)
    line = _readline(router.proc.stdout, READY_TIMEOUT_S)
    assert line.startswith("READY router"), f"router said {line!r}: {router.stderr()}"
    procs.markers.append(str(out))
    world = procs.start("world", h.cmd("world", *CLI, "world", str(MARKET), "--run", run,
                        "--config", str(acl / "world.json5"), "--out", str(out), "--quiet",
                        "--lease-ms", lease, *SEED, *world_flags),
                        stdout=subprocess.PIPE)  # fmt: skip
    line = _readline(world.proc.stdout, READY_TIMEOUT_S)
    assert line.startswith(f"READY {run}"), f"world said {line!r}: {world.stderr()}"
    agents = {}
    for a in cfg.agents:
        kind = "mentor" if a.kind.mentors else "observer"
        agents[a.name] = procs.start(a.name, h.cmd(a.name, *CLI, kind, "--run", run, "--name",
                                     a.name, "--config", str(acl / f"{a.name}.json5"),
                                     "--lease-ms", lease))  # fmt: skip
    return router, world, agents


def host_names() -> list[str]:
    return ["router", "world", *(a.name for a in load_experiment(MARKET).agents)]


@pytest.mark.timeout(240)
def test_a_market_across_hosts_through_a_secure_router_equals_sim(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    games = 2
    mentor = next(a.name for a in load_experiment(MARKET).agents if a.kind.mentors)
    out = tmp_path / "net"
    with hosts(host_names()) as h:
        h.slow(mentor)
        router, world, agents = deploy(procs, h, tmp_path, out, "--games", str(games))
        assert world.wait(EXIT_TIMEOUT_S * 2) == 0, world.stderr()
        assert all(a.wait() == 0 for a in agents.values())
        router.proc.terminate()
        router.wait()
    run_sim(MARKET, tmp_path / "sim", "--games", str(games), *SEED)
    assert_same_results(out, tmp_path / "sim")
    info = json.loads((out / "summary.json").read_text())
    assert (info["status"], info["departures"]) == ("complete", [])


@pytest.mark.timeout(300)
def test_a_mentor_cut_off_mid_run_leaves_a_degraded_run(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    games = 8
    cfg = load_experiment(MARKET)
    mentor = next(a.name for a in cfg.agents if a.kind.mentors)
    out = tmp_path / "net"
    with hosts(host_names()) as h:
        router, world, agents = deploy(procs, h, tmp_path, out, "--games", str(games))
        wait_until(lambda: games_done(out) >= 3 or world.proc.poll() is not None,
                   EXIT_TIMEOUT_S * 2, "three finished games")  # fmt: skip
        cut_at = games_done(out)
        h.cut(mentor)
        assert world.wait(EXIT_TIMEOUT_S * 3) == 3, world.stderr()  # degraded
        assert agents[mentor].wait() == 3  # its world vanished (its link did)
        assert all(a.wait() == 0 for n, a in agents.items() if n != mentor)
        router.proc.terminate()
        router.wait()
    assert cut_at < games * len(cfg.conditions) - 5, "the run ended before the cut"
    info = json.loads((out / "summary.json").read_text())
    assert info["status"] == "degraded"
    lost = info["departures"][0]
    assert (lost["agent"], lost["what"]) == (mentor, "lost")
    evs = read_events(out)
    offers = {e["contract_id"]: e for e in evs if e["type"] == "Offer"}
    late = [e for e in evs if e["type"] == "Answer" and offers[e["contract_id"]]["mentor"] == mentor
            and e["condition"] == lost["condition"] and e["game"] > lost["game"]]  # fmt: skip
    assert late, "no offer to the cut mentor after the cut: nothing was tested"
    assert {e["reason"] for e in late} == {"timeout"}
