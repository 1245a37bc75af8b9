"""The floors under a networked step: raw Zenoh round trips between two processes (loopback).

An echo process (this file, ``--serve``) answers both patterns the protocol uses:

- ``raw_pubsub``: it subscribes to ``bench/<k>/ping`` and publishes every payload back on
  ``bench/<k>/pong`` (reliable, blocking congestion control), the pattern of a lockstep
  step (the world publishes the states, each agent publishes its action);
- ``raw_get``: a queryable that replies with the query's payload (QueryTarget.ALL,
  ConsolidationMode.NONE), the pattern of the control exchanges (and of v1's step);
- ``codec_pubsub``: ``raw_pubsub`` with each end doing a step's codec work and nothing
  else (the echo decodes the StepRequest and publishes a signed Action, the measuring side
  encodes the StepRequest and decodes and verifies the Action): what the wire format
  itself costs in the same pattern, the floor of any step that signs its actions with
  this codec (``bench_step``).

This process waits for the echo's liveliness token (no sleep as readiness), then times
``n`` round trips with a ~120-byte payload (an encoded StepRequest) after a warm-up. The
receiving side of ``raw_pubsub`` is a subscriber callback that wakes the timing thread
through a ``threading.Event``, exactly as ``world_server.node.ZenohHub`` collects actions.

Run: ``.venv/bin/python benchmarks/bench_zenoh_rtt.py [--n 2000] [--json]``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

import numpy as np
import zenoh

from agent.endpoint import CONTROL_TYPES
from protocol import codec, keys
from protocol.messages import (
    Action,
    Batch,
    BatchItem,
    BatchReply,
    Offer,
    OfferReply,
    Proposals,
    Reason,
    Replies,
    StepRequest,
)
from protocol.zconfig import free_tcp_endpoint, open_session, wait_for_tokens, zenoh_config

ECHO: Final = "echo"
START_TIMEOUT_S: Final = 20.0  # a cold start imports numpy, scipy and zenoh
STOP_TIMEOUT_S: Final = 5.0
SIGNAL_POLL_S: Final = 0.05
ROUND_TRIP_TIMEOUT_S: Final = 5.0

Measurement = Callable[[int], dict[str, float]]


def bench_step_request() -> StepRequest:
    """A realistic small message: one step request of a three-agent run (~120 bytes)."""
    agents = ("observer", "mentor", "mentor2")
    states = {"observer": 1017, "mentor": 9101, "mentor2": 44}
    return StepRequest("fig2b__side_payments__seed1", 12, 37, states, agents)


def bench_payload() -> bytes:
    """:func:`bench_step_request`, encoded."""
    return codec.encode(bench_step_request())


def bench_secret(run: str) -> bytes:
    """The echo's signing key for ``codec_pubsub``: both processes derive it from the run's
    name (a benchmark's, not a secret)."""
    return hashlib.sha256(run.encode()).digest()


def summarize(samples_ns: Sequence[int]) -> dict[str, float]:
    """Median, p90, p99, mean, min and max of round trips, in µs."""
    us = np.asarray(samples_ns, dtype=np.float64) / 1e3
    return {
        "n": float(us.size),
        "median_us": float(np.median(us)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
        "min_us": float(us.min()),
        "max_us": float(us.max()),
    }


def ping(run: str, k: int) -> str:
    return keys.bench(run, f"ping{k}")


def pong(run: str, k: int) -> str:
    return keys.bench(run, f"pong{k}")


def codec_ping(run: str, k: int) -> str:
    return keys.bench(run, f"cping{k}")


def codec_pong(run: str, k: int) -> str:
    return keys.bench(run, f"cpong{k}")


def codec_batch(run: str, k: int) -> str:
    return keys.bench(run, f"cbatch{k}")


def codec_control(run: str, k: int) -> str:
    return keys.bench(run, f"ccontrol{k}")


def query_bytes(query: zenoh.Query) -> bytes:
    return b"" if query.payload is None else query.payload.to_bytes()


def reliable(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher as the protocol declares them for states and actions."""
    block, reliable = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
    return session.declare_publisher(key, congestion_control=block, reliability=reliable)


# ------------------------------------------------------------------ the echo process


def serve(conf: zenoh.Config, run: str, k: int, stamps: str | None = None) -> None:
    """Echo queries and publications until SIGTERM / SIGINT or stdin closes (the parent
    died), then close the session: a session left open hangs the exit (docs/ZENOH.md). With
    ``stamps`` (a file), each publication echoed is timed (``time.monotonic_ns`` as it
    arrives and after its echo is published) and the times are written there at the end
    (``bench_legs``)."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    def watch_stdin() -> None:
        # os.read, not sys.stdin: a daemon thread blocked inside a buffered reader
        # aborts the interpreter at shutdown
        while os.read(sys.stdin.fileno(), 4096):
            pass
        stop.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    key = keys.bench(run, f"{ECHO}{k}")
    with open_session(conf) as session:
        back = reliable(session, pong(run, k))
        signed_back = reliable(session, codec_pong(run, k))
        secret = bench_secret(run)

        def on_query(query: zenoh.Query) -> None:
            with query:  # finish the query, or the caller waits for its timeout
                query.reply(key, query.payload if query.payload is not None else b"")

        def on_ping(sample: zenoh.Sample) -> None:
            back.put(sample.payload)

        def on_codec_ping(sample: zenoh.Sample) -> None:  # a step's codec work, no more
            msg = codec.decode(sample.payload.to_bytes(), StepRequest)
            signed_back.put(codec.encode(Action(msg.run_id, msg.game, msg.t, msg.active[0], 0),
                                         secret=secret))  # fmt: skip

        def signed_replies(agent: str, data: bytes) -> bytes:  # what a mentor's answer costs
            p = codec.decode(data, CONTROL_TYPES)
            assert isinstance(p, Proposals)
            out = Replies(
                p.run_id,
                p.game,
                agent,
                tuple(OfferReply(o, False, Reason.PRICE_TOO_LOW) for o in p.offers),
            )
            return codec.encode(out, secret=secret)

        def on_codec_batch(query: zenoh.Query) -> None:  # a host's codec work, no more
            with query:
                batch = codec.decode(query_bytes(query), Batch)
                items = tuple(BatchItem(i.agent, signed_replies(i.agent, i.data))
                              for i in batch.items)  # fmt: skip
                query.reply(query.key_expr, codec.encode(BatchReply(items)))

        def on_codec_proposals(query: zenoh.Query) -> None:  # one agent's, on its own key
            with query:
                query.reply(query.key_expr, signed_replies(ECHO, query_bytes(query)))

        times: list[tuple[int, int]] = []

        def on_ping_timed(sample: zenoh.Sample) -> None:
            t0 = time.monotonic_ns()
            back.put(sample.payload)
            times.append((t0, time.monotonic_ns()))

        # The token after the queryable and the subscriber: seeing it means they are
        # routable. Hold it: a dropped token is undeclared at once.
        with (
            session.declare_queryable(key, on_query),
            session.declare_subscriber(ping(run, k), on_ping if stamps is None else on_ping_timed),
            session.declare_subscriber(codec_ping(run, k), on_codec_ping),
            session.declare_queryable(codec_batch(run, k), on_codec_batch),
            session.declare_queryable(codec_control(run, k), on_codec_proposals),
            session.liveliness().declare_token(keys.alive(run, "bench", f"{ECHO}{k}")),
        ):
            # Poll: the OS may deliver SIGTERM to one of Zenoh's threads, and Python runs
            # the handler only when the main thread next runs bytecode.
            while not stop.wait(SIGNAL_POLL_S):
                pass
        for pub in (back, signed_back):
            # a last echo's callback may still hold it ("Already borrowed"): the session's
            # close undeclares it then (as agent.node's entities)
            with contextlib.suppress(RuntimeError):
                pub.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint
    if stamps is not None:
        Path(stamps).write_text(json.dumps(times))


# --------------------------------------------------------------------- the measuring side


def start_echo(
    run: str, endpoint: str, k: int = 0, stamps: str | None = None
) -> subprocess.Popen[bytes]:
    """Echo process ``k`` of ``run``, connecting to ``endpoint`` (stop it with :func:`stop`);
    with ``stamps``, it times each echo into that file (:func:`serve`)."""
    cmd = [sys.executable, os.path.abspath(__file__), "--serve", run, "--connect", endpoint,
           "--index", str(k)] + (["--stamps", stamps] if stamps is not None else [])  # fmt: skip
    return subprocess.Popen(cmd, stdin=subprocess.PIPE)


def stop(proc: subprocess.Popen[bytes], timeout: float = STOP_TIMEOUT_S) -> None:
    """Stop our child by its PID: close its stdin (it exits cleanly), then SIGTERM,
    then SIGKILL, each after ``timeout`` seconds without an exit."""
    if proc.stdin is not None:
        proc.stdin.close()
    for escalate in (None, proc.terminate, proc.kill):
        if escalate is not None:
            escalate()
        try:
            proc.wait(timeout)
            return
        except subprocess.TimeoutExpired:
            continue


@contextmanager
def echoes(
    count: int = 1,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
    stamps: str | None = None,
) -> Iterator[tuple[zenoh.Session, str]]:
    """A listening session with ``count`` ready echo processes; every child stopped after
    (echo 0 timing its echoes into ``stamps`` if given, :func:`serve`)."""
    run = f"bench-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = free_tcp_endpoint()
    with open_session(zenoh_config(listen=[endpoint])) as session:
        procs = [start_echo(run, endpoint, k, stamps if k == 0 else None) for k in range(count)]
        try:
            for p in procs:
                if on_start is not None:
                    on_start(p)
            selector = keys.alive_role(run, "bench")
            try:
                wait_for_tokens(session, selector, count, START_TIMEOUT_S)
            except TimeoutError as err:
                codes = [p.poll() for p in procs]
                raise RuntimeError(f"echo processes not ready (exit codes {codes})") from err
            yield session, run
        finally:
            for p in procs:
                stop(p)


def time_get(session: zenoh.Session, run: str, n: int, warmup: int) -> dict[str, float]:
    """``n`` gets to echo 0's queryable."""
    return summarize(time_get_samples(session, run, n, warmup))


def time_get_samples(session: zenoh.Session, run: str, n: int, warmup: int) -> list[int]:
    """Each of ``n`` gets to echo 0's queryable, in ns (after ``warmup`` untimed ones)."""
    payload, samples = bench_payload(), []
    with session.declare_querier(
        keys.bench(run, f"{ECHO}0"), target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE, timeout=ROUND_TRIP_TIMEOUT_S,
    ) as querier:  # fmt: skip
        for i in range(warmup + n):
            t0 = time.perf_counter_ns()
            replies = list(querier.get(payload=payload))
            dt = time.perf_counter_ns() - t0
            if len(replies) != 1 or replies[0].ok is None:
                raise RuntimeError(f"get {i}: expected one ok reply, got {len(replies)}")
            if i >= warmup:
                samples.append(dt)
    return samples


def time_pubsub(
    session: zenoh.Session,
    run: str,
    n: int,
    warmup: int,
    fanout: int = 1,
    legs: list[tuple[int, int, int, int]] | None = None,
) -> dict[str, float]:
    """``n`` publications to ``fanout`` echoes, each timed until every echo's copy is back.
    With ``legs``, each round trip's ``time.monotonic_ns`` before and after the publication,
    when the last copy's callback ran and when this thread woke are appended to it."""
    payload, samples = bench_payload(), []
    lock, done = threading.Lock(), threading.Event()
    waiting = [0]
    arrived = [0]

    def on_pong(sample: zenoh.Sample) -> None:
        with lock:
            waiting[0] -= 1
            if waiting[0] == 0:
                done.set()

    def on_pong_timed(sample: zenoh.Sample) -> None:
        with lock:
            waiting[0] -= 1
            if waiting[0] == 0:
                arrived[0] = time.monotonic_ns()
                done.set()

    callback = on_pong if legs is None else on_pong_timed
    subs = [session.declare_subscriber(pong(run, k), callback) for k in range(fanout)]
    pubs = [reliable(session, ping(run, k)) for k in range(fanout)]
    try:
        for i in range(warmup + n):
            with lock:
                waiting[0] = fanout
                done.clear()
            t0 = time.perf_counter_ns()
            m0 = time.monotonic_ns() if legs is not None else 0
            for p in pubs:
                p.put(payload)
            m1 = time.monotonic_ns() if legs is not None else 0
            if not done.wait(ROUND_TRIP_TIMEOUT_S):
                raise RuntimeError(f"publication {i}: an echo did not come back")
            dt = time.perf_counter_ns() - t0
            if legs is not None:
                legs.append((m0, m1, arrived[0], time.monotonic_ns()))
            if i >= warmup:
                samples.append(dt)
    finally:
        for sub in subs:  # zenoh's stubs lack hints here
            sub.undeclare()  # type: ignore[no-untyped-call,unused-ignore]
        for pub in pubs:
            pub.undeclare()  # type: ignore[no-untyped-call,unused-ignore]
    return summarize(samples)


def time_codec_pubsub(
    session: zenoh.Session,
    run: str,
    n: int,
    warmup: int,
    request: StepRequest | None = None,
) -> dict[str, float]:
    """``n`` round trips of ``codec_pubsub``: this thread encodes a StepRequest (of
    ``request``'s run, game, states and agents, step by step; by default
    :func:`bench_step_request`) and publishes it, echo 0 answers with an Action signed in
    the name of its first active agent, this process's subscriber callback decodes and
    verifies it and wakes this thread, as :func:`time_pubsub` does."""
    req = request if request is not None else bench_step_request()
    secret, samples = bench_secret(run), []
    lock, done = threading.Lock(), threading.Event()
    want = [-1]

    def on_action(sample: zenoh.Sample) -> None:
        a = codec.decode(sample.payload.to_bytes(), Action, secret=secret)
        with lock:
            if a.t == want[0]:
                done.set()

    sub = session.declare_subscriber(codec_pong(run, 0), on_action)
    pub = reliable(session, codec_ping(run, 0))
    try:
        for i in range(warmup + n):
            msg = StepRequest(req.run_id, req.game, i, req.states, req.active)
            with lock:
                want[0] = i
                done.clear()
            t0 = time.perf_counter_ns()
            pub.put(codec.encode(msg))
            if not done.wait(ROUND_TRIP_TIMEOUT_S):
                raise RuntimeError(f"step {i}: the echo's Action did not come back")
            if i >= warmup:
                samples.append(time.perf_counter_ns() - t0)
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint
        pub.undeclare()  # type: ignore[no-untyped-call]
    return summarize(samples)


def time_codec_round_samples(
    session: zenoh.Session, run: str, mentors: int, n: int, warmup: int, run_id: str = "r"
) -> list[int]:
    """Each of ``n`` negotiation rounds' codec work alone (after ``warmup``), in ns, as
    ``ZenohHub.propose`` of one offer per mentor to one host does it (``run_id`` the
    real round's): this process encodes one Proposals per mentor and, for two or more
    mentors, their Batch (one mentor is asked on its own key: ``plan_queries``) and gets
    echo 0's answer, in which each Proposals was decoded as an agent decodes its control
    messages and each Replies signed (nothing else); then it decodes and verifies every
    Replies and matches its offer: the floor of a round on a raw get (``bench_market``)."""
    secret, samples = bench_secret(run), []
    names = [f"m{i}" for i in range(1, mentors + 1)] if mentors > 1 else [ECHO]
    key = codec_batch(run, 0) if mentors > 1 else codec_control(run, 0)
    with session.declare_querier(
        key, target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE, timeout=ROUND_TRIP_TIMEOUT_S,
    ) as querier:  # fmt: skip
        for i in range(warmup + n):
            offers = {m: Offer(f"c{i}-{m}", 0, "observer", m, 39, 39, 120, 0.1, i) for m in names}
            t0 = time.perf_counter_ns()
            asks = {m: codec.encode(Proposals(run_id, 0, (o,))) for m, o in offers.items()}
            payload = (codec.encode(Batch(tuple(BatchItem(m, d) for m, d in asks.items())))
                       if mentors > 1 else asks[ECHO])  # fmt: skip
            replies = list(querier.get(payload=payload))
            if len(replies) != 1 or replies[0].ok is None:
                raise RuntimeError(f"codec round {i}: expected one ok reply, got {len(replies)}")
            data = replies[0].ok.payload.to_bytes()
            items = (codec.decode(data, BatchReply).items if mentors > 1
                     else (BatchItem(ECHO, data),))  # fmt: skip
            for item in items:
                r = codec.decode(item.data, Replies, secret=secret)
                if r.agent != item.agent or r.replies[0].offer != offers[item.agent]:
                    raise RuntimeError(f"codec round {i}: a wrong reply for {item.agent}")
            dt = time.perf_counter_ns() - t0
            if i >= warmup:
                samples.append(dt)
    return samples


Timer = Callable[[zenoh.Session, str, int, int], dict[str, float]]


def _measure(
    timer: Timer,
    n: int,
    warmup: int,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None,
) -> dict[str, float]:
    """``timer``'s ``n`` round trips (after ``warmup``) to one echo process, stopped after."""
    if n < 1 or warmup < 0:
        raise ValueError(f"need n >= 1 and warmup >= 0, got n={n}, warmup={warmup}")
    with echoes(1, on_start) as (session, run):
        return timer(session, run, n, warmup)


def measure_raw_rtt(
    n: int = 2000,
    *,
    warmup: int = 200,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
) -> dict[str, float]:
    """Time ``n`` gets to an echo queryable in another process (after ``warmup`` gets)."""
    return _measure(time_get, n, warmup, on_start)


def measure_raw_pubsub(
    n: int = 2000,
    *,
    warmup: int = 200,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
) -> dict[str, float]:
    """Time ``n`` publish → subscribe → publish round trips to another process."""
    return _measure(time_pubsub, n, warmup, on_start)


def measure_codec_pubsub(
    n: int = 2000,
    *,
    warmup: int = 200,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
) -> dict[str, float]:
    """Time ``n`` round trips of ``codec_pubsub`` (:func:`time_codec_pubsub`)."""
    return _measure(time_codec_pubsub, n, warmup, on_start)


MEASUREMENTS: dict[str, Measurement] = {
    "raw_pubsub": measure_raw_pubsub,
    "codec_pubsub": measure_codec_pubsub,
    "raw_get": measure_raw_rtt,
}
"""Name → measurement of ``n`` round trips; the first is the baseline of the ratios."""


def report(results: Mapping[str, Mapping[str, float]]) -> str:
    """A table of the results with each median's ratio to the first (the baseline)."""
    lines = [f"{'measurement':<22}{'n':>7}{'median':>10}{'p90':>10}{'p99':>10}{'ratio':>8}  (µs)"]
    base = next(iter(results.values()))["median_us"] if results else 1.0
    for name, r in results.items():
        lines.append(
            f"{name:<22}{int(r['n']):>7}{r['median_us']:>10.1f}{r['p90_us']:>10.1f}"
            f"{r['p99_us']:>10.1f}{r['median_us'] / base:>8.2f}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="timed round trips per measurement")
    ap.add_argument("--only", action="append", choices=sorted(MEASUREMENTS), default=None)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--serve", metavar="RUN", help=argparse.SUPPRESS)  # the echo child
    ap.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--stamps", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.serve:
        conf = zenoh_config(connect=[args.connect] if args.connect else [])
        serve(conf, args.serve, args.index, args.stamps)
        return 0
    names = args.only or list(MEASUREMENTS)
    results: dict[str, Any] = {name: MEASUREMENTS[name](args.n) for name in names}
    print(json.dumps(results, indent=2) if args.json else report(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
