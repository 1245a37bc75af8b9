"""Cost of one lockstep step of the world over Zenoh, against the raw get round trip.

Measured in one invocation, on loopback, between separate processes:

- ``raw_get``: ``bench_zenoh_rtt.measure_raw_rtt`` (an echo queryable: the floor);
- ``act_get_trivial``: a bare get of pre-encoded StepRequests to one real ``AgentNode``
  whose brain always answers action 0 (adds the agent's shell: decode, act, sign, reply);
- ``step_trivial``: ``ZenohHub.step`` to that agent (adds the world's side: encode, the
  states publish, decode + HMAC verify of the Action, key parsing);
- ``step_mentor``: ``ZenohHub.step`` to a real ``ail mentor`` process welcomed with
  fig2b's mentor (adds the brain's ``act``); ``step_mentor_contract``: the same with a
  recorded contract in every StepRequest, as in a paid game;
- ``raw_get_x2`` and ``step_2_agents``: the same with two agents answering each step;
- ``agent_instrumented``: ``act_get_trivial`` to an agent that times its own act handler
  (for the breakdown only: the timers slow it, so it is in no ratio).

This process plays the world: it listens, seats the agent through a real ``WorldNode``
join (a ready signal, not a sleep), welcomes it through a real ``ZenohHub``, starts a
game, then times ``n`` steps. The in-process breakdown (encode / decode / sign / verify
/ the brain's act) shows where a step's time goes beyond the raw round trip.

Run: ``.venv/bin/python benchmarks/bench_step.py [--n 2000] [--json]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling benchmark module

from bench_zenoh_rtt import (
    ECHO,
    MEASUREMENTS,
    START_TIMEOUT_S,
    bench_payload,
    report,
    start_echo,
    stop,
    summarize,
)

from ail.agents import build_agent
from ail.config import AgentConfig, ExperimentConfig, load_experiment
from ail.processes import agent_config_toml
from ail.session import welcomes
from mdp.domain import load_domain
from protocol import codec, keys
from protocol.agent_node import AgentNode
from protocol.brain import Brain
from protocol.messages import Action, Contract, GameStart, StepRequest, Welcome
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config
from world_server.node import Deadlines, WorldNode, ZenohHub

AGENT: Final = "mentor"
OBSERVER_STATE: Final = 39  # a second agent's state in every StepRequest (fig2b-like)
TARGET_RATIO: Final = 2.0
QUIET_STEAL: Final = 0.01  # a round with less CPU steal than this had the machine to itself
POLL_S: Final = 0.02


class TrivialBrain(Brain):
    """Always action 0: what is left of a step is the transport."""

    def act(self, msg: StepRequest) -> int:
        return 0


def fig2b_mentor() -> tuple[ExperimentConfig, AgentConfig]:
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,))
    (mentor,) = [a for a in cfg.agents_for(cfg.conditions[0]) if a.name == AGENT]
    return cfg, mentor


def mentor_welcome(cfg: ExperimentConfig, mentor: AgentConfig, run: str) -> Welcome:
    domain = load_domain(cfg.domain, failure=cfg.failure)
    return welcomes(cfg, domain, (mentor,), run, cfg.seeds[0])[AGENT]


# ------------------------------------------------------------ the trivial agent process


def serve_trivial(run: str, name: str, connect: str, *, instrument: bool) -> None:
    """An AgentNode with :class:`TrivialBrain` until Shutdown or the world's death; with
    ``instrument``, then the median time of its act handler and of the codec calls inside
    it (JSON, stdout). The instrumented agent is slower: it is timed on its own, never in a
    ratio.

    The instrumentation wraps ``AgentNode._on_act``, ``protocol.codec``'s decode and
    encode (in this process only) and the query (``reply``; ``finish``: leaving ``with
    query``, which sends Zenoh's final response); the rest of the handler (the lock,
    the brain, the reply key, the Action record) is the remainder.
    """
    spent: dict[str, list[int]] = {
        "handler": [], "decode": [], "encode": [], "reply": [], "finish": [],
    }  # fmt: skip
    real_decode, real_encode = codec.decode, codec.encode

    def timed_decode(data: bytes, expected: Any = None, **kw: Any) -> Any:
        t0 = time.perf_counter_ns()
        try:
            return real_decode(data, expected, **kw)
        finally:
            if expected is StepRequest:
                spent["decode"].append(time.perf_counter_ns() - t0)

    def timed_encode(msg: object, **kw: Any) -> bytes:
        t0 = time.perf_counter_ns()
        try:
            return real_encode(msg, **kw)
        finally:
            if isinstance(msg, Action):
                spent["encode"].append(time.perf_counter_ns() - t0)

    if instrument:
        setattr(codec, "decode", timed_decode)  # noqa: B010 (instrumenting this process only)
        setattr(codec, "encode", timed_encode)  # noqa: B010
    with open_session(zenoh_config(connect=[connect])) as session:
        node = AgentNode(session, run, name, "mentor", lambda w: TrivialBrain(w.agent))
        handler = node._on_act  # serve() declares the act queryable with this attribute
        if not instrument:
            node.install_signal_handlers()
            node.serve(join_timeout=START_TIMEOUT_S)
            return

        def timed(query: zenoh.Query) -> None:
            t0 = time.perf_counter_ns()
            handler(_TimedQuery(query, spent))  # type: ignore[arg-type]  # a proxy
            spent["handler"].append(time.perf_counter_ns() - t0)

        setattr(node, "_on_act", timed)  # noqa: B010 (mypy forbids assigning a method)
        node.install_signal_handlers()
        node.serve(join_timeout=START_TIMEOUT_S)
    med = {k: float(np.median(v)) / 1e3 if v else math.nan for k, v in spent.items()}
    print(json.dumps({f"{k}_us": v for k, v in med.items()}), flush=True)


class _TimedQuery:
    """A stand-in for ``zenoh.Query`` that times ``reply`` and finishing the query."""

    def __init__(self, query: zenoh.Query, spent: dict[str, list[int]]) -> None:
        self._q, self._spent = query, spent

    def __getattr__(self, name: str) -> Any:
        return getattr(self._q, name)

    def __enter__(self) -> _TimedQuery:
        self._q.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        t0 = time.perf_counter_ns()
        self._q.__exit__(*exc)  # type: ignore[no-untyped-call]  # zenoh stub lacks hints
        self._spent["finish"].append(time.perf_counter_ns() - t0)

    def reply(self, key: str, payload: bytes) -> None:
        t0 = time.perf_counter_ns()
        self._q.reply(key, payload)
        self._spent["reply"].append(time.perf_counter_ns() - t0)


def start_agent(
    name: str, run: str, endpoint: str, *, instrument: bool = False
) -> subprocess.Popen[bytes]:
    """The process of agent ``name``: a real ``ail mentor`` for :data:`AGENT`, else a
    trivial agent node (this file, ``--serve-trivial``; ``instrument``: reporting its
    handler's timings on its stdout)."""
    if name != AGENT:
        cmd = [sys.executable, os.path.abspath(__file__), "--serve-trivial", run,
               "--name", name, "--connect", endpoint]  # fmt: skip
        if instrument:
            cmd.append("--instrument")
        return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    cmd = [sys.executable, "-m", "ail.cli", "mentor", "--run", run, "--name", AGENT,
           "--connect", endpoint]  # fmt: skip
    return subprocess.Popen(cmd, stdin=subprocess.PIPE)


def _agent_report(proc: subprocess.Popen[bytes]) -> dict[str, float]:
    """The trivial agent's own timings (empty for an ``ail mentor``)."""
    if proc.stdout is None:
        return {}
    lines = proc.stdout.read().decode(errors="replace").strip().splitlines()
    proc.stdout.close()
    report: dict[str, float] = json.loads(lines[-1]) if lines else {}
    return report


# ----------------------------------------------------------------------- measuring


def measure_step(
    n: int = 2000,
    *,
    agents: Sequence[str] = (AGENT,),
    world: str = "hub",
    warmup: int = 200,
    instrument: bool = False,
    contracts: int = 0,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
) -> dict[str, float]:
    """Time ``n`` steps to the ``agents`` processes (after ``warmup``).

    :data:`AGENT` is a real ``ail mentor`` (fig2b's mentor); any other name is a trivial
    agent node. Every agent is active in every step, as in the world's lockstep loop.
    ``world="hub"`` times ``ZenohHub.step``; ``world="raw"`` times a bare get of the
    pre-encoded StepRequest on the act keys (no encode, decode or verify on this side).
    With ``instrument``, a trivial agent's own timings are added as ``agent_handler_us``
    (its act handler), ``agent_decode_us`` and ``agent_encode_us`` (the codec calls inside
    it), ``agent_reply_us`` and ``agent_finish_us``. ``contracts``: that many recorded
    contracts ride in every StepRequest, as in a paid game. Raises
    RuntimeError if a step does not return every agent's action.
    """
    if n < 1 or warmup < 0:
        raise ValueError(f"need n >= 1 and warmup >= 0, got n={n}, warmup={warmup}")
    if world not in ("hub", "raw"):
        raise ValueError(f"world must be 'hub' or 'raw', got {world!r}")
    names = tuple(agents)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"agents must be distinct names, got {names}")
    run = f"bench-step-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = free_tcp_endpoint()
    cfg, mentor = fig2b_mentor()
    welcome = mentor_welcome(cfg, mentor, run)
    s0 = int(welcome.model.start_states[0])
    samples: list[int] = []
    with open_session(zenoh_config(listen=[endpoint])) as session:
        node = WorldNode(session, run, dict.fromkeys(names, "mentor"))
        procs = [start_agent(name, run, endpoint, instrument=instrument) for name in names]
        for p in procs:
            if on_start is not None:
                on_start(p)
        hub: ZenohHub | None = None
        try:
            try:
                node.wait_for_agents(START_TIMEOUT_S)
            except TimeoutError as err:
                codes = [p.poll() for p in procs]
                raise RuntimeError(f"agent processes not ready (exit codes {codes})") from err
            config = agent_config_toml(mentor)
            hub = ZenohHub(session, run, names, dict.fromkeys(names, config),
                           deadlines=Deadlines(step=5.0, phase=10.0, welcome=10.0))  # fmt: skip
            hub.welcome({name: dataclasses.replace(welcome, agent=name) for name in names})
            if hub.stats.missing_replies:
                raise RuntimeError("an agent did not acknowledge its Welcome")
            states = {name: s0 for name in names}
            hub.game_start(GameStart(0, dict(states)))
            terms = tuple(
                Contract(
                    f"observer-g0-{AGENT}-p{i}",
                    "observer",
                    AGENT,
                    0,
                    OBSERVER_STATE,
                    s0,
                    1.5 + i,
                    OBSERVER_STATE,
                )
                for i in range(contracts)
            )
            msgs = [StepRequest(0, t, states, names, terms) for t in range(warmup + n)]
            step = _hub_step(hub, msgs) if world == "hub" else _raw_step(session, run, msgs)
            for t in range(warmup + n):
                t0 = time.perf_counter_ns()
                got = step(t)
                dt = time.perf_counter_ns() - t0
                if got != len(names):
                    raise RuntimeError(f"step {t}: {got} of {len(names)} actions ({hub.stats})")
                if t >= warmup:
                    samples.append(dt)
        finally:
            if hub is not None:
                hub.shutdown()
                hub.undeclare()
            node.close()
            for p in procs:
                stop(p)
    out = summarize(samples)
    for p in procs:
        out.update({f"agent_{k}": v for k, v in _agent_report(p).items()})
    return out


def _hub_step(hub: ZenohHub, msgs: Sequence[StepRequest]) -> Callable[[int], int]:
    """Step ``t`` as the world's loop does it: the number of actions collected."""
    return lambda t: len(hub.step(msgs[t]))


def _raw_step(
    session: zenoh.Session, run: str, msgs: Sequence[StepRequest]
) -> Callable[[int], int]:
    """Step ``t`` without the world's side: requests encoded in advance, ok replies
    counted, not decoded or verified (what is left is the wire and the agent)."""
    payloads = [codec.encode(m) for m in msgs]
    querier = session.declare_querier(
        keys.act_all(run), target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0,
    )  # fmt: skip
    return lambda t: sum(1 for r in querier.get(payload=payloads[t]) if r.ok is not None)


def measure_raw_fanout(n: int = 2000, *, k: int = 2, warmup: int = 200) -> dict[str, float]:
    """Raw gets answered by ``k`` echo processes (the floor under a ``k``-agent step).

    The echoes share one key, so their liveliness tokens do too: readiness is a get
    answered by all ``k`` (polled with a deadline), not a token count.
    """
    if n < 1 or warmup < 0 or k < 1:
        raise ValueError(f"need n >= 1, warmup >= 0, k >= 1, got {n}, {warmup}, {k}")
    run = f"bench-fan-{os.getpid()}-{time.monotonic_ns()}"
    endpoints = [free_tcp_endpoint() for _ in range(k)]
    procs = [start_echo(run, ep) for ep in endpoints]
    payload = bench_payload()
    samples: list[int] = []
    try:
        with (
            open_session(zenoh_config(connect=endpoints)) as session,
            session.declare_querier(
                keys.bench(run, ECHO), target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0,
            ) as querier,
        ):  # fmt: skip
            deadline = time.monotonic() + START_TIMEOUT_S
            while len(list(querier.get(payload=payload))) < k:
                if time.monotonic() > deadline:
                    codes = [p.poll() for p in procs]
                    raise RuntimeError(f"{k} echo processes not ready (exit codes {codes})")
                time.sleep(POLL_S)  # a poll interval (not readiness): let the echoes start
            for i in range(warmup + n):
                t0 = time.perf_counter_ns()
                replies = list(querier.get(payload=payload))
                dt = time.perf_counter_ns() - t0
                if len(replies) != k or any(r.ok is None for r in replies):
                    raise RuntimeError(f"get {i}: expected {k} ok replies, got {len(replies)}")
                if i >= warmup:
                    samples.append(dt)
    finally:
        for p in procs:
            stop(p)
    return summarize(samples)


def _median_ns(fn: Callable[[], object], n: int) -> float:
    """Median time of one call of ``fn`` in µs (batches of 10 calls, ``n`` calls)."""
    batches = max(1, n // 10)
    out = np.empty(batches)
    for i in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(10):
            fn()
        out[i] = (time.perf_counter_ns() - t0) / 10
    return float(np.median(out)) / 1e3


def breakdown(n: int = 2000) -> dict[str, float]:
    """In-process cost (µs, median) of each piece of one step, world side + agent side."""
    cfg, mentor = fig2b_mentor()
    welcome = mentor_welcome(cfg, mentor, "bench")
    s0 = int(welcome.model.start_states[0])
    brain = build_agent(mentor)
    brain.welcome(welcome)
    brain.game_start(GameStart(0, {AGENT: s0, "observer": OBSERVER_STATE}))
    secret = os.urandom(16)
    req = StepRequest(0, 5, {"observer": OBSERVER_STATE, AGENT: s0}, (AGENT,))
    req_bytes = codec.encode(req)
    act = Action(AGENT, 0, 5, 1)
    act_bytes = codec.encode(act, secret=secret)
    key = keys.act("bench", AGENT)
    with (
        open_session(zenoh_config()) as session,
        session.declare_publisher(keys.states("bench")) as pub,
    ):
        publish = _median_ns(lambda: pub.put(req_bytes), n)
    return {
        "publish states (world)": publish,
        "encode StepRequest (world)": _median_ns(lambda: codec.encode(req), n),
        "decode StepRequest (agent)": _median_ns(lambda: codec.decode(req_bytes, StepRequest), n),
        "brain act (agent)": _median_ns(lambda: brain.act(req), n),
        "encode+sign Action (agent)": _median_ns(lambda: codec.encode(act, secret=secret), n),
        "decode+verify Action (world)": _median_ns(
            lambda: codec.decode(act_bytes, Action, secret=lambda m: secret), n
        ),
        "HMAC-SHA256 alone": _median_ns(lambda: codec.sign(act_bytes, secret), n),
        "parse reply key (world)": _median_ns(lambda: keys.parse_act(key), n),
    }


def decomposition(results: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """The step's cost split by who spends it (medians of separate runs: noisy)."""
    med = {name: r["median_us"] for name, r in results.items()}
    agent = results["agent_instrumented"]
    nan = math.nan
    return {
        "agent side: act_get_trivial - raw_get": med["act_get_trivial"] - med["raw_get"],
        "  inside the agent's act handler (total)": agent.get("agent_handler_us", nan),
        "    decode StepRequest": agent.get("agent_decode_us", nan),
        "    encode + sign Action": agent.get("agent_encode_us", nan),
        "    query.reply (Zenoh)": agent.get("agent_reply_us", nan),
        "    finishing the query (Zenoh)": agent.get("agent_finish_us", nan),
        "world side: step_trivial - act_get_trivial": med["step_trivial"] - med["act_get_trivial"],
        "brain: step_mentor - step_trivial": med["step_mentor"] - med["step_trivial"],
    }


MEASUREMENTS["act_get_trivial"] = lambda n: measure_step(n, agents=("trivial",), world="raw")
MEASUREMENTS["agent_instrumented"] = lambda n: measure_step(
    n, agents=("trivial",), world="raw", instrument=True
)
MEASUREMENTS["step_trivial"] = lambda n: measure_step(n, agents=("trivial",))
MEASUREMENTS["step_mentor"] = lambda n: measure_step(n, agents=(AGENT,))
MEASUREMENTS["step_mentor_contract"] = lambda n: measure_step(n, agents=(AGENT,), contracts=1)
MEASUREMENTS["raw_get_x2"] = lambda n: measure_raw_fanout(n, k=2)
MEASUREMENTS["step_2_agents"] = lambda n: measure_step(n, agents=(AGENT, "trivial"))
RATIOS: Final = (("step_mentor", "raw_get"), ("step_trivial", "raw_get"),
                 ("step_mentor_contract", "raw_get"),
                 ("step_2_agents", "raw_get_x2"))  # fmt: skip
"""(step, its floor): the ratios the benchmark reports (target: at most 2x)."""


def cpu_ticks() -> tuple[int, int]:
    """(all, steal) jiffies of the machine so far (/proc/stat; zeros where it is absent)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return 0, 0
    ticks = [int(x) for x in fields]
    return sum(ticks), ticks[7] if len(ticks) > 7 else 0


def steal_share(before: tuple[int, int], after: tuple[int, int]) -> float:
    """The share of CPU time the hypervisor gave to other guests in between: a run with a
    few % of steal is not a quiet machine, and its ratios drift."""
    total = after[0] - before[0]
    return (after[1] - before[1]) / total if total > 0 else 0.0


def run_rounds(n: int, rounds: int) -> list[dict[str, dict[str, float]]]:
    """Every measurement ``rounds`` times, interleaved (a shared machine's load drifts);
    each with the CPU steal share during it (``steal``)."""
    runs: list[dict[str, dict[str, float]]] = []
    for _ in range(rounds):
        run: dict[str, dict[str, float]] = {}
        for name, measure in MEASUREMENTS.items():
            t0 = cpu_ticks()
            run[name] = measure(n)
            run[name]["steal"] = steal_share(t0, cpu_ticks())
        runs.append(run)
    return runs


def median_round(runs: Sequence[Mapping[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """For each measurement, the round whose median is the median of its rounds."""
    return {
        name: sorted((r[name] for r in runs), key=lambda r: r["median_us"])[len(runs) // 2]
        for name in runs[0]
    }


def round_ratios(runs: Sequence[Mapping[str, Mapping[str, float]]]) -> dict[str, list[float]]:
    """Each (step, floor) ratio of :data:`RATIOS`, per round: both medians from the same
    round, so a drift of the machine's load between rounds cancels."""
    return {f"{a}/{b}": [r[a]["median_us"] / r[b]["median_us"] for r in runs] for a, b in RATIOS}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="timed round trips per measurement")
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved rounds: the table shows each measurement's median round, the ratios "
        "are the median of per-round ratios",
    )
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--serve-trivial", metavar="RUN", help=argparse.SUPPRESS)  # the child
    ap.add_argument("--name", default="trivial", help=argparse.SUPPRESS)
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--instrument", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.serve_trivial:
        serve_trivial(args.serve_trivial, args.name, args.connect, instrument=args.instrument)
        return 0
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    runs = run_rounds(args.n, args.rounds)
    results = median_round(runs)
    parts = breakdown(args.n)
    per_round = round_ratios(runs)
    ratios = {name: float(np.median(rs)) for name, rs in per_round.items()}
    if args.json:
        out = {"results": results, "breakdown_us": parts, "ratios": ratios,
               "ratios_per_round": per_round,
               "decomposition_us": decomposition(results)}  # fmt: skip
        print(json.dumps(out, indent=2))
        return 0
    print(report(results))
    print("\nin-process cost of the pieces of one step (median µs per call):")
    for name, us in parts.items():
        print(f"  {name:<30}{us:>8.1f}")
    print("\nwhere a one-agent step's time goes (differences of medians, µs):")
    for name, us in decomposition(results).items():
        print(f"  {name:<52}{us:>8.1f}")
    print()
    steal = [max(m["steal"] for m in r.values()) for r in runs]
    print("\nCPU steal (time the host gave other guests), most in a measurement, per round: "
          + ", ".join(f"{x:.1%}" for x in steal))  # fmt: skip
    print(f"ratios: the median over {args.rounds} round(s) of each round's step/floor")
    for name, ratio in ratios.items():
        verdict = "within" if ratio <= TARGET_RATIO else "ABOVE"
        spread = ", ".join(f"{r:.2f}" for r in per_round[name])
        print(f"{name:<28} = {ratio:5.2f} ({verdict} the {TARGET_RATIO:g}x target; "
              f"rounds: {spread})")  # fmt: skip
    quiet = [i for i, x in enumerate(steal) if x < QUIET_STEAL]
    if 0 < len(quiet) < len(runs):
        print(f"in the {len(quiet)} round(s) with less than {QUIET_STEAL:.0%} steal:")
        for name, rs in per_round.items():
            print(f"{name:<28} = {float(np.median([rs[i] for i in quiet])):5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
