"""Many mentors in one host process (``agent.host``): a negotiation round and lockstep
steps to 1 .. 64 of them, against the raw get round trip measured in the same run.

This process plays the world (a real ``WorldNode`` and ``ZenohHub``, listening on
loopback); each measurement starts one host process of N mentors, seats all N through
their joins (a ready signal, not a sleep), welcomes them and starts a game, then times:

- ``round``: one negotiation round, ``ZenohHub.propose`` of one offer to every mentor and
  their signed Replies (one ``Batch`` query, or without sharing N control queries in
  flight at once), against raw gets to an echo process timed in alternating blocks with
  the rounds (:func:`interleaved`);
- ``steps/s``: lockstep steps with every mentor active (each acts every step: publish
  the states, collect N signed Actions), as steps per second;
- the host's resident memory (VmRSS) after the steps, and per hosted agent the growth
  from 1 to N agents.

Two kinds of host: ``trivial`` (this file's child: an ``AgentHost`` whose brains answer
action 0 and refuse every offer, ``bench_step.TrivialBrain``: what is left is the
protocol, the transport and the hosting) and ``mentor`` (a real ``ail mentor --name m
--count N`` with fig2b's mentor settings, renamed ``m1`` .. ``mN``: real brains, whose
own cost is added). The trivial host of 16 (and of the largest size) also runs without
the host's sharing: one states subscriber per hosted agent instead of one for all, and
one control query per agent instead of one Batch for all (``AgentHost(shared_states=False,
batch=False)``), which is what N processes of one agent each would cost the world.

Run: ``.venv/bin/python benchmarks/bench_market.py [--sizes 1,4,16,64] [--steps 500]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final

import msgspec
import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from agent.brain import Brain
from agent.settings import AgentConfig
from benchmarks.bench_step import OTHER_STATE, fig2b_mentor, measure_floors
from benchmarks.bench_zenoh_rtt import (
    START_TIMEOUT_S,
    start_echo,
    stop,
    summarize,
    time_codec_round_samples,
    time_get_samples,
)
from mdp.domain import load_domain
from protocol import keys
from protocol.messages import GameStart, Kind, Offer, Proposals, StepRequest
from protocol.zconfig import free_tcp_endpoint, open_session, wait_for_tokens, zenoh_config
from world_server.node import WorldNode, ZenohHub
from world_server.wire import Deadlines

SIZES: Final = (1, 4, 16, 64)
ROUND_TARGET: Final = 3.0  # a 16-mentor round within 3x one raw get (issue 10)
STEPS_TARGET: Final = 100.0  # 64 active mentors at >= 100 steps/s on 2 cores (issue 10)
PREFIX: Final = "m"
BLOCKS: Final = 3  # alternating blocks of raw gets and rounds (interleaved)


def rss_kb(pid: int) -> int:
    """A process's resident set (VmRSS, kB; 0 where /proc is absent)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def start_host(
    run: str, count: int, endpoint: str, *, brain: str, shared: bool
) -> subprocess.Popen[bytes]:
    """``ail mentor --name m --count N`` for real brains, else this file's child."""
    if brain == "mentor" and shared:
        cmd = [sys.executable, "-m", "ail.cli", "mentor", "--run", run, "--name", PREFIX,
               "--count", str(count), "--connect", endpoint]  # fmt: skip
    else:
        cmd = [sys.executable, os.path.abspath(__file__), "--serve-host", run, "--count",
               str(count), "--connect", endpoint, "--brain", brain,
               *([] if shared else ["--unshared"])]  # fmt: skip
    return subprocess.Popen(cmd, stdin=subprocess.PIPE)


def serve_host(run: str, count: int, connect: str, *, brain: str, shared: bool) -> None:
    """The host ``ail mentor --count`` runs, with trivial brains or its own subscribers."""
    from agent.brain import build_agent
    from agent.endpoint import AgentEndpoint, BrainFactory
    from agent.host import AgentHost, hosted_names
    from benchmarks.bench_step import TrivialBrain

    def trivial(cfg: AgentConfig) -> Brain:
        return TrivialBrain(cfg.name)

    factory: BrainFactory = trivial if brain == "trivial" else build_agent
    endpoints = [AgentEndpoint(n, Kind.MENTOR, factory) for n in hosted_names([PREFIX], count)]
    with open_session(zenoh_config(connect=[connect])) as session:
        host = AgentHost(session, run, endpoints, shared_states=shared, batch=shared)
        host.serve(join_timeout=START_TIMEOUT_S)


def measure_size(
    count: int, *, steps: int, rounds: int, brain: str, shared: bool = True, warmup: int = 50
) -> dict[str, Any]:
    """One host of ``count`` mentors: negotiation rounds, lockstep steps and its memory."""
    run = f"bench-market-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = free_tcp_endpoint()
    cfg, mentor = fig2b_mentor()
    domain = load_domain(cfg.domain)
    cond = cfg.conditions[0]
    from ail.session import run_id, run_start, welcomes

    rid = run_id(cfg, cond.name, 1)
    names = [f"{PREFIX}{i}" for i in range(1, count + 1)]
    seats = tuple(msgspec.structs.replace(mentor, name=n, role=mentor.domain_role) for n in names)
    welcome = welcomes(cfg, domain, seats, rid, 1)
    s0 = int(welcome[names[0]].model.start_states[0])
    states = {"observer": OTHER_STATE} | dict.fromkeys(names, s0)
    out: dict[str, Any] = {"agents": count, "brain": brain, "shared_states": shared}
    with open_session(zenoh_config(listen=[endpoint])) as session:
        node = WorldNode(session, run, dict.fromkeys(names, Kind.MENTOR))
        proc = start_host(run, count, endpoint, brain=brain, shared=shared)
        hub: ZenohHub | None = None
        try:
            t0 = time.perf_counter()
            try:
                node.wait_for_agents(START_TIMEOUT_S + count)
            except TimeoutError as err:
                raise RuntimeError(f"host not ready (exit code {proc.poll()})") from err
            out["join_s"] = time.perf_counter() - t0
            hub = ZenohHub(session, run, names, node.seating,
                           deadlines=Deadlines(step=5.0, phase=10.0))  # fmt: skip
            hub.welcome(run_start(cfg, domain, cond, 1), welcome)
            hub.game_start(GameStart(rid, 0, dict(states)))
            if hub.stats.missing_replies or hub.stats.bad_replies:
                raise RuntimeError(f"the host did not answer its Welcomes ({hub.stats})")
            if brain == "trivial":

                def one_round(t: int) -> int:
                    offers = {n: Proposals(rid, 0, (Offer(f"c{t}-{n}", 0, "observer", n,
                                                          OTHER_STATE, OTHER_STATE % domain.n_cells,
                                                          s0, 0.1, t),))
                              for n in names}  # fmt: skip
                    t1 = time.perf_counter_ns()
                    replies = hub.propose(offers)
                    dt = time.perf_counter_ns() - t1
                    if sum(len(r) for r in replies.values()) != count:
                        raise RuntimeError(f"round {t}: {len(replies)} of {count} replied")
                    return dt

                floor = count if shared else None  # the codec's floor, once per size
                out.update(interleaved(session, endpoint, one_round, rounds, warmup,
                                       codec_mentors=floor, run_id=rid))  # fmt: skip
            msgs = [StepRequest(rid, 0, t, states, tuple(names)) for t in range(warmup + steps)]
            for msg in msgs[:warmup]:
                hub.step(msg)
            t1 = time.perf_counter_ns()
            for msg in msgs[warmup:]:
                if len(hub.step(msg)) != count:
                    raise RuntimeError(f"step {msg.t}: not every mentor acted ({hub.stats})")
            took = (time.perf_counter_ns() - t1) / 1e9
            out["steps_per_s"] = steps / took
            out["step_us"] = took / steps * 1e6
            out["rss_kb"] = rss_kb(proc.pid)
        finally:
            if hub is not None:
                node.closing = True
                hub.shutdown()
                hub.undeclare()
            node.close()
            stop(proc)
    return out


def interleaved(
    session: zenoh.Session,
    endpoint: str,
    one_round: Callable[[int], int],
    rounds: int,
    warmup: int,
    blocks: int = BLOCKS,
    codec_mentors: int | None = None,
    run_id: str = "r",
) -> dict[str, Any]:
    """Rounds against raw gets in alternating blocks, in the same minute: this machine's
    speed drifts by tens of percent between minutes, so a get timed before every size
    would flatter or sink a ratio at random. An echo process joins the world's session
    (its own key space); each block times ``rounds // blocks`` gets and as many rounds;
    the ratio is the median of the blocks' ratios (as ``bench_step``'s). With
    ``codec_mentors``, each block also times as many rounds' codec work alone for that
    many mentors of run ``run_id`` (``time_codec_round_samples``): the floor of a round
    with this codec."""
    echo_run = f"bench-echo-{os.getpid()}-{time.monotonic_ns()}"
    echo = start_echo(echo_run, endpoint)
    try:
        try:
            wait_for_tokens(session, keys.alive_role(echo_run, "bench"), 1, START_TIMEOUT_S)
        except TimeoutError as err:
            raise RuntimeError(f"echo not ready (exit code {echo.poll()})") from err
        for t in range(warmup):
            one_round(t)
        per = max(1, rounds // blocks)
        gets: list[int] = []
        samples: list[int] = []
        ratios: list[float] = []
        codec_samples: list[int] = []
        codec_ratios: list[float] = []
        t = warmup
        for _ in range(blocks):
            got = time_get_samples(session, echo_run, per, warmup=20)
            if codec_mentors is not None:
                floor = time_codec_round_samples(session, echo_run, codec_mentors, per, 20,
                                                 run_id=run_id)  # fmt: skip
                codec_ratios.append(float(np.median(floor)) / float(np.median(got)))
                codec_samples += floor
            mine = []
            for _ in range(per):
                mine.append(one_round(t))
                t += 1
            ratios.append(float(np.median(mine)) / float(np.median(got)))
            gets += got
            samples += mine
        out = {
            "round": summarize(samples),
            "raw_get": summarize(gets),
            "round_ratio": float(np.median(ratios)),
            "round_ratios": ratios,
        }
        if codec_samples:
            out |= {"codec_round": summarize(codec_samples),
                    "codec_round_ratio": float(np.median(codec_ratios))}  # fmt: skip
        return out
    finally:
        stop(echo)


def measure(sizes: Sequence[int], steps: int, rounds: int) -> dict[str, Any]:
    """The floors, then every size with trivial brains, the largest again with per-agent
    subscribers, and every size with real brains."""
    floors = measure_floors(rounds)
    results = [measure_size(n, steps=steps, rounds=rounds, brain="trivial") for n in sizes]
    for n in sorted({max(sizes), *(n for n in sizes if n == 16)}):
        results.append(measure_size(n, steps=steps, rounds=rounds, brain="trivial",
                                    shared=False))  # fmt: skip
    results += [measure_size(n, steps=steps, rounds=rounds, brain="mentor") for n in sizes]
    return {"floors": floors, "sizes": results}


def _row(r: dict[str, Any], get: float) -> str:
    rnd = r.get("round")
    own_get = r["raw_get"]["median_us"] if "raw_get" in r else get
    cells = (f"{rnd['median_us']:>9.0f} {own_get:>8.0f} {round_ratio(r, get):>9.2f}" if rnd
             else f"{'-':>9} {'-':>8} {'-':>9}")  # fmt: skip
    subs = "shared" if r["shared_states"] else "per agent"  # states and control queries
    rate, step, rss = r["steps_per_s"], r["step_us"], r["rss_kb"] / 1024
    return (f"{r['brain']:>7} {r['agents']:>7} {subs:>10} {cells} {rate:>8.0f} {step:>8.0f} "
            f"{rss:>8.1f} {r['join_s']:>7.2f}")  # fmt: skip


def round_ratio(r: dict[str, Any], get: float) -> float:
    """A size's round / raw get: the interleaved blocks' median ratio (older results: the
    round against the run's one get measurement ``get``)."""
    if "round_ratio" in r:
        return float(r["round_ratio"])
    return float(r["round"]["median_us"]) / get


def render(data: dict[str, Any]) -> str:
    get = data["floors"]["raw_get"]["median_us"]
    pubsub = data["floors"]["raw_pubsub"]["median_us"]
    heads = ("brains", "mentors", "sharing", "round µs", "get µs", "/raw get", "steps/s",
             "step µs", "RSS MiB", "join s")  # fmt: skip
    widths = (7, 7, 10, 9, 8, 9, 8, 8, 8, 7)
    lines = [f"raw get round trip (same run): median {get:.1f} µs; raw pub/sub {pubsub:.1f} µs",
             "a round's ratio: the median over blocks of its rounds against raw gets timed "
             "just before them (get µs)",
             "", " ".join(h.rjust(w) for h, w in zip(heads, widths, strict=True))]  # fmt: skip
    lines += [_row(r, get) for r in data["sizes"]]
    lines.append("")
    plain = [r for r in data["sizes"] if not r["shared_states"]]
    if len(plain) > 1:
        one, big = plain[0], plain[-1]
        per = (big["rss_kb"] - one["rss_kb"]) / (big["agents"] - one["agents"]) / 1024
        lines.append(f"memory per hosted trivial agent, no sharing (RSS growth {one['agents']} "
                     f"-> {big['agents']}): {per:.2f} MiB")  # fmt: skip
    for brain in ("trivial", "mentor"):
        shared = [r for r in data["sizes"] if r["shared_states"] and r["brain"] == brain]
        one, big = shared[0], shared[-1]
        if big["agents"] > one["agents"]:
            per = (big["rss_kb"] - one["rss_kb"]) / (big["agents"] - one["agents"]) / 1024
            lines.append(f"memory per hosted {brain} agent (RSS growth {one['agents']} -> "
                         f"{big['agents']}): {per:.2f} MiB; a host of one: "
                         f"{one['rss_kb'] / 1024:.1f} MiB")  # fmt: skip
        for r in shared:
            if r["agents"] == 16 and "round" in r:
                ratio = round_ratio(r, get)
                ok = "within" if ratio <= ROUND_TARGET else "ABOVE"
                lines.append(f"16-mentor round / raw get = {ratio:.2f} ({brain} brains): {ok} "
                             f"the {ROUND_TARGET:g}x target")  # fmt: skip
            if "codec_round_ratio" in r:
                lines.append(f"{r['agents']}-mentor round's codec work alone (encode, sign, "
                             f"decode, verify; no checks, no brains) / raw get = "
                             f"{r['codec_round_ratio']:.2f} "
                             f"({r['codec_round']['median_us']:.0f} µs)")  # fmt: skip
            if r["agents"] == 64:
                ok = "meets" if r["steps_per_s"] >= STEPS_TARGET else "MISSES"
                lines.append(f"64 active mentors ({brain} brains): {r['steps_per_s']:.0f} "
                             f"steps/s: {ok} the >= {STEPS_TARGET:g} target")  # fmt: skip
    return "\n".join(lines)


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sizes like 1,4,16, got {text!r}") from None
    if not sizes or min(sizes) < 1 or list(sizes) != sorted(set(sizes)):
        raise argparse.ArgumentTypeError(f"expected increasing positive sizes, got {text!r}")
    return sizes


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=_sizes, default=SIZES, help="mentors per host (1,4,16,64)")
    ap.add_argument("--steps", type=int, default=500, help="timed lockstep steps per size")
    ap.add_argument("--rounds", type=int, default=300, help="timed negotiation rounds per size")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--serve-host", metavar="RUN", help=argparse.SUPPRESS)  # the child
    ap.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--brain", default="trivial", help=argparse.SUPPRESS)
    ap.add_argument("--unshared", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.serve_host:
        serve_host(
            args.serve_host,
            args.count,
            args.connect,
            brain=args.brain,
            shared=not args.unshared,
        )
        return 0
    if args.steps < 1 or args.rounds < 1:
        ap.error(f"--steps and --rounds must be >= 1, got {args.steps}, {args.rounds}")
    data = measure(args.sizes, args.steps, args.rounds)
    print(json.dumps(data, indent=2) if args.json else render(data))
    return 0


if __name__ == "__main__":
    sys.exit(main())
