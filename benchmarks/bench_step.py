"""Cost of one lockstep step of the world over Zenoh, against the raw round trip of the same
pattern, measured in the same run (docs/PROTOCOL.md §5: states published, actions
published back).

Measured in one invocation, on loopback, between separate processes, in interleaved rounds:

- ``raw_pubsub``: publish → subscribe → publish back (``bench_zenoh_rtt``): the floor;
- ``raw_get``: a get/queryable round trip, beside it for comparison with protocol v1;
- ``codec_pubsub``: ``raw_pubsub`` with each end doing a step's codec work and nothing else
  (encode the states; decode them, encode and sign an Action; decode and verify it): what
  the wire format alone costs in the pattern, the floor of any step of this protocol, so
  ``step_trivial / codec_pubsub`` is what the world's and the agent's own logic add;
- ``step_trivial``: ``ZenohHub.step`` to a real agent node (``agent.node.AgentNode``)
  whose brain always answers action 0: the protocol's own cost (encode the states,
  decode them, check run/game/step, encode and sign the Action, decode and verify it);
- ``step_mentor``: ``ZenohHub.step`` to a real ``ail mentor`` process welcomed with fig2b's
  mentor: adds the brain's ``act``;
- ``propose_trivial``: a negotiation round, ``ZenohHub.propose`` of one offer to the trivial
  agent (it refuses) and its signed Replies, against ``raw_get`` (the same pattern).

This process plays the world: it listens, seats each agent through a real ``WorldNode``
join (a ready signal, not a sleep), welcomes it through the real hub, starts a game,
then times ``n`` steps. Each ratio compares a step with its floor measured in the same
round (the host's load drifts between rounds); the median over rounds is reported with
every round's value and the CPU steal of the round. The in-process codec cost of one
StepRequest and one signed Action is printed too.

Run: ``.venv/bin/python benchmarks/bench_step.py [--n 2000] [--rounds 3] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final, Literal

import msgspec
import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from agent.brain import Brain
from agent.endpoint import AgentEndpoint
from agent.node import AgentNode
from agent.settings import AgentConfig
from ail.config import ExperimentConfig, load_experiment
from ail.session import run_id, run_start, welcomes
from benchmarks.bench_zenoh_rtt import (
    START_TIMEOUT_S,
    echoes,
    report,
    stop,
    summarize,
    time_codec_pubsub,
    time_get,
    time_pubsub,
)
from mdp.domain import load_domain
from protocol import codec
from protocol.messages import Action, GameStart, Kind, Offer, Proposals, StepRequest, Welcome
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config
from world_server.node import WorldNode, ZenohHub
from world_server.wire import Deadlines

MENTOR: Final = "mentor"
TRIVIAL: Final = "trivial"
TARGETS: Final = {"step_trivial": 1.3, "step_mentor": 1.5}
"""Each step's ratio to ``raw_pubsub`` of its round must stay within its target (issue 9)."""
QUIET_STEAL: Final = 0.01  # a round with less CPU steal than this had the machine to itself
OTHER_STATE: Final = 39  # a second agent's state in every StepRequest (fig2b-like)


class TrivialBrain(Brain):
    """Always action 0: what is left of a step is the protocol and the transport."""

    def act(self, msg: StepRequest) -> int:
        return 0


def fig2b_mentor() -> tuple[ExperimentConfig, AgentConfig]:
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,))
    (mentor,) = [a for a in cfg.agents_for(cfg.conditions[0]) if a.name == MENTOR]
    return cfg, mentor


class TimedAgentNode(AgentNode):
    """An AgentNode that times each StepRequest it answers (``bench_legs``): when its
    subscriber's callback began, when the Action's publication began and ended
    (``time.monotonic_ns``, one clock for every process of the machine)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.times: list[tuple[int, int, int]] = []
        self._began = 0

    def open(self, *, states: bool = True) -> None:
        super().open(states=states)
        self._act = TimedPublisher(self._act, self._record)  # type: ignore[assignment]

    def _record(self, t0: int, t1: int) -> None:
        self.times.append((self._began, t0, t1))

    def _on_states(self, sample: zenoh.Sample) -> None:
        self._began = time.monotonic_ns()
        super()._on_states(sample)


class TimedPublisher:
    """A publisher whose ``put`` hands its start and end (``time.monotonic_ns``) to
    ``record``."""

    def __init__(self, inner: zenoh.Publisher, record: Callable[[int, int], None]) -> None:
        self._inner, self._record = inner, record

    def put(self, data: bytes) -> None:
        t0 = time.monotonic_ns()
        self._inner.put(data)
        self._record(t0, time.monotonic_ns())

    def undeclare(self) -> None:
        self._inner.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint


def serve_trivial(run: str, name: str, connect: str, stamps: str | None = None) -> None:
    """An AgentNode with :class:`TrivialBrain` until Shutdown or the world's death; with
    ``stamps``, a :class:`TimedAgentNode` that writes its times there at the end."""
    endpoint = AgentEndpoint(name, Kind.MENTOR, lambda cfg: TrivialBrain(name))
    with open_session(zenoh_config(connect=[connect])) as session:
        node = (AgentNode if stamps is None else TimedAgentNode)(session, run, endpoint)
        node.install_signal_handlers()
        node.serve(join_timeout=START_TIMEOUT_S)
    if isinstance(node, TimedAgentNode) and stamps is not None:
        Path(stamps).write_text(json.dumps(node.times))


def start_agent(
    name: str, run: str, endpoint: str, stamps: str | None = None
) -> subprocess.Popen[bytes]:
    """A real ``ail mentor`` for :data:`MENTOR`, else a trivial agent (this file; timed
    into the file ``stamps`` if given)."""
    if name == MENTOR:
        cmd = [sys.executable, "-m", "ail.cli", "mentor", "--run", run, "--name", MENTOR,
               "--connect", endpoint]  # fmt: skip
    else:
        cmd = [sys.executable, os.path.abspath(__file__), "--serve-trivial", run,
               "--name", name, "--connect", endpoint]  # fmt: skip
        cmd += ["--stamps", stamps] if stamps is not None else []
    return subprocess.Popen(cmd, stdin=subprocess.PIPE)


def measure_step(
    n: int = 2000,
    *,
    agent: str = MENTOR,
    warmup: int = 200,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
    exchange: Literal["step", "propose"] = "step",
) -> dict[str, float]:
    """Time ``n`` steps to one agent process (after ``warmup``), active in every step; or,
    ``exchange="propose"``, ``n`` negotiation rounds: Proposals of one offer to it, its
    signed Replies back (the world's control exchange, a get round trip)."""
    if n < 1 or warmup < 0:
        raise ValueError(f"need n >= 1 and warmup >= 0, got n={n}, warmup={warmup}")
    samples: list[int] = []
    with seated(agent, on_start=on_start) as (hub, game, n_cells):
        s0 = game.states[agent]
        if exchange == "propose":
            offers = [
                Proposals(game.run_id, 0, (Offer(f"c{t}", 0, "observer", agent, OTHER_STATE,
                                                 OTHER_STATE % n_cells, s0, 0.1, t),))
                for t in range(warmup + n)
            ]  # fmt: skip
            for t, proposals in enumerate(offers):
                t0 = time.perf_counter_ns()
                replies = hub.propose({agent: proposals})
                dt = time.perf_counter_ns() - t0
                if len(replies.get(agent, ())) != 1:
                    raise RuntimeError(f"round {t}: no reply ({hub.stats})")
                if t >= warmup:
                    samples.append(dt)
            return summarize(samples)
        for t, msg in enumerate(steps(game, agent, warmup + n)):
            t0 = time.perf_counter_ns()
            got = hub.step(msg)
            dt = time.perf_counter_ns() - t0
            if len(got) != 1:
                raise RuntimeError(f"step {t}: no action ({hub.stats})")
            if t >= warmup:
                samples.append(dt)
    return summarize(samples)


def first_game(agent: str) -> tuple[GameStart, Welcome]:
    """The GameStart of fig2b's first run with ``agent`` in the mentor's seat (its start
    state), and that seat's Welcome: what :func:`seated` plays."""
    cfg, mentor = fig2b_mentor()
    domain = load_domain(cfg.domain)
    rid = run_id(cfg, cfg.conditions[0].name, 1)
    seat = msgspec.structs.replace(mentor, name=agent, role=mentor.domain_role)
    welcome = welcomes(cfg, domain, (seat,), rid, 1)[agent]
    s0 = int(welcome.model.start_states[0])
    return GameStart(rid, 0, {"observer": OTHER_STATE, agent: s0}), welcome


def step_like(agent: str) -> StepRequest:
    """The first StepRequest of :func:`seated`'s game: the codec floor's message, so that
    it encodes and decodes exactly what a step does (its run id, states and agents)."""
    return steps(first_game(agent)[0], agent, 1)[0]


def steps(game: GameStart, agent: str, n: int) -> list[StepRequest]:
    """``n`` steps of ``game`` with ``agent`` active in each."""
    return [StepRequest(game.run_id, game.game, t, dict(game.states), (agent,)) for t in range(n)]


@contextmanager
def seated(
    agent: str,
    *,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
    hub_type: type[ZenohHub] = ZenohHub,
    stamps: str | None = None,
) -> Iterator[tuple[ZenohHub, GameStart, int]]:
    """A world (this process) with ``agent``'s process joined, welcomed to fig2b's first
    run and in its game 0: the hub (a ``hub_type``), the GameStart and the domain's cell
    count; the agent is shut down and its process stopped after."""
    run = f"bench-step-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = free_tcp_endpoint()
    cfg, _ = fig2b_mentor()
    domain = load_domain(cfg.domain)
    cond = cfg.conditions[0]
    game, welcome = first_game(agent)
    with open_session(zenoh_config(listen=[endpoint])) as session:
        node = WorldNode(session, run, {agent: Kind.MENTOR})
        proc = start_agent(agent, run, endpoint, stamps)
        if on_start is not None:
            on_start(proc)
        hub: ZenohHub | None = None
        try:
            try:
                node.wait_for_agents(START_TIMEOUT_S)
            except TimeoutError as err:
                raise RuntimeError(f"agent process not ready (exit code {proc.poll()})") from err
            hub = hub_type(session, run, [agent], node.seating,
                           deadlines=Deadlines(step=5.0, phase=10.0))  # fmt: skip
            hub.welcome(run_start(cfg, domain, cond, 1), {agent: welcome})
            if hub.stats.missing_replies or hub.stats.bad_replies:
                raise RuntimeError(f"the agent did not acknowledge its Welcome ({hub.stats})")
            hub.game_start(game)
            yield hub, game, domain.n_cells
        finally:
            if hub is not None:
                node.closing = True
                hub.shutdown()
                hub.undeclare()
            node.close()
            stop(proc)  # a timed agent writes its times as it ends (at its Shutdown)


def measure_floors(n: int, warmup: int = 200) -> dict[str, dict[str, float]]:
    with echoes(1) as (session, run):
        return {
            "raw_pubsub": time_pubsub(session, run, n, warmup),
            "codec_pubsub": time_codec_pubsub(session, run, n, warmup, step_like(TRIVIAL)),
            "raw_get": time_get(session, run, n, warmup),
        }


def _median_us(fn: Callable[[], object], n: int) -> float:
    """Median time of one call of ``fn`` in µs (batches of 10 calls, ``n`` calls)."""
    batches = max(1, n // 10)
    out = np.empty(batches)
    for i in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(10):
            fn()
        out[i] = (time.perf_counter_ns() - t0) / 10
    return float(np.median(out)) / 1e3


def codec_costs(n: int = 20_000) -> dict[str, float]:
    """In-process codec cost (µs, median) of the two messages of every step."""
    secret = os.urandom(32)
    req = StepRequest("fig2b__side_payments__seed1", 3, 17, {"observer": 39, MENTOR: 120},
                      ("observer", MENTOR))  # fmt: skip
    act = Action(req.run_id, 3, 17, MENTOR, 2)
    req_bytes, act_bytes = codec.encode(req), codec.encode(act, secret=secret)
    return {
        "encode StepRequest": _median_us(lambda: codec.encode(req), n),
        "decode StepRequest": _median_us(lambda: codec.decode(req_bytes, StepRequest), n),
        "encode + sign Action": _median_us(lambda: codec.encode(act, secret=secret), n),
        "decode + verify Action": _median_us(
            lambda: codec.decode(act_bytes, Action, secret=secret), n
        ),
    }


def cpu_ticks() -> tuple[int, int]:
    """(all, steal) jiffies of the machine so far (/proc/stat; zeros where it is absent)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return 0, 0
    ticks = [int(x) for x in fields]
    return sum(ticks), ticks[7] if len(ticks) > 7 else 0


def steal_share(before: tuple[int, int], after: tuple[int, int]) -> float:
    """The share of CPU time the hypervisor gave to other guests in between."""
    total = after[0] - before[0]
    return (after[1] - before[1]) / total if total > 0 else 0.0


def run_round(n: int, warmup: int = 200) -> dict[str, dict[str, float]]:
    t0 = cpu_ticks()
    out = measure_floors(n, warmup)
    out["step_trivial"] = measure_step(n, agent=TRIVIAL, warmup=warmup)
    out["step_mentor"] = measure_step(n, agent=MENTOR, warmup=warmup)
    out["propose_trivial"] = measure_step(n, agent=TRIVIAL, warmup=warmup, exchange="propose")
    steal = steal_share(t0, cpu_ticks())
    for r in out.values():
        r["steal"] = steal
    return out


def round_ratios(runs: Sequence[Mapping[str, Mapping[str, float]]]) -> dict[str, list[float]]:
    """Each step's median over the same round's ``raw_pubsub`` median, per round."""
    return {
        f"{s}/raw_pubsub": [r[s]["median_us"] / r["raw_pubsub"]["median_us"] for r in runs]
        for s in TARGETS
    } | {"codec_pubsub/raw_pubsub": [r["codec_pubsub"]["median_us"]
                                     / r["raw_pubsub"]["median_us"] for r in runs],
         "step_trivial/codec_pubsub": [r["step_trivial"]["median_us"]
                                       / r["codec_pubsub"]["median_us"] for r in runs],
         "raw_get/raw_pubsub": [r["raw_get"]["median_us"] / r["raw_pubsub"]["median_us"]
                                for r in runs],
         "propose_trivial/raw_get": [r["propose_trivial"]["median_us"]
                                     / r["raw_get"]["median_us"] for r in runs]}  # fmt: skip


def measure(n: int, rounds: int, warmup: int = 200) -> dict[str, Any]:
    """``rounds`` interleaved rounds of ``n`` timed steps: every round, the per-round ratios
    and their medians (what ``python -m benchmarks`` reports)."""
    runs = [run_round(n, warmup) for _ in range(rounds)]
    per_round = round_ratios(runs)
    ratios = {name: float(np.median(rs)) for name, rs in per_round.items()}
    return {"rounds": runs, "ratios": ratios, "ratios_per_round": per_round, "targets": TARGETS}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="timed round trips per measurement")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median reported)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--serve-trivial", metavar="RUN", help=argparse.SUPPRESS)  # the child
    ap.add_argument("--name", default=TRIVIAL, help=argparse.SUPPRESS)
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--stamps", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.serve_trivial:
        serve_trivial(args.serve_trivial, args.name, args.connect, args.stamps)
        return 0
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    out = measure(args.n, args.rounds)
    runs, per_round, ratios = out["rounds"], out["ratios_per_round"], out["ratios"]
    costs = codec_costs()
    if args.json:
        print(json.dumps(out | {"codec_us": costs}, indent=2))
        return 0
    middle = {
        name: sorted((r[name] for r in runs), key=lambda r: r["median_us"])[len(runs) // 2]
        for name in runs[0]
    }
    print(report(middle))
    print("\ncodec, in process (median µs per call):")
    for name, us in costs.items():
        print(f"  {name:<26}{us:>7.2f}")
    steal = [r["raw_pubsub"]["steal"] for r in runs]
    print("\nCPU steal (time the host gave other guests) per round: "
          + ", ".join(f"{x:.1%}" for x in steal))  # fmt: skip
    print(f"ratios: the median over {args.rounds} round(s) of each round's step / raw_pubsub")
    for name, ratio in ratios.items():
        spread = ", ".join(f"{r:.2f}" for r in per_round[name])
        step, _, floor = name.partition("/")
        target = TARGETS.get(step) if floor == "raw_pubsub" else None
        verdict = "" if target is None else (
            f"within the {target:g}x target" if ratio <= target else f"ABOVE the {target:g}x target"
        )  # fmt: skip
        print(f"  {name:<24} = {ratio:5.2f}  {verdict} (rounds: {spread})")
    quiet = [i for i, x in enumerate(steal) if x < QUIET_STEAL]
    if 0 < len(quiet) < len(runs):
        print(f"in the {len(quiet)} round(s) with less than {QUIET_STEAL:.0%} steal:")
        for name, rs in per_round.items():
            print(f"  {name:<24} = {float(np.median([rs[i] for i in quiet])):5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
