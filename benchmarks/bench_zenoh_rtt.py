"""Round-trip time of a raw Zenoh get/queryable between two processes on loopback.

The echo side runs as a subprocess (``sys.executable``); this process waits for its
liveliness token (no sleep as readiness), then times ``n`` gets with a ~100-byte msgpack
payload (an encoded StepRequest) using QueryTarget.ALL + ConsolidationMode.NONE, exactly
as the world's lockstep step will. It is the floor under one networked step: later
measurements (e.g. one lockstep step of the world over Zenoh) register in
:data:`MEASUREMENTS` and are printed with their ratio to this baseline.

Run: ``.venv/bin/python benchmarks/bench_zenoh_rtt.py [--n 2000] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final

import numpy as np
import zenoh

from protocol import codec, keys
from protocol.messages import StepRequest
from protocol.zconfig import free_tcp_endpoint, open_session, wait_for_tokens, zenoh_config

ECHO: Final = "echo"
START_TIMEOUT_S: Final = 20.0  # a cold start imports numpy, scipy and zenoh
STOP_TIMEOUT_S: Final = 5.0
SIGNAL_POLL_S: Final = 0.05

Measurement = Callable[[int], dict[str, float]]


def bench_payload() -> bytes:
    """A realistic small message: one step request of a three-agent run (~110 bytes)."""
    agents = ("observer", "mentor", "mentor2")
    msg = StepRequest(12, 37, {"observer": 1017, "mentor": 9101, "mentor2": 44}, agents)
    return codec.encode(msg)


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


# ------------------------------------------------------------------ the echo process


def serve(conf: zenoh.Config, run: str) -> None:
    """Echo every query's payload until SIGTERM / SIGINT or stdin closes (the parent
    died), then close the session: a session left open hangs the exit (ZENOH.md)."""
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
    key = keys.bench(run, ECHO)
    with open_session(conf) as session:

        def on_query(query: zenoh.Query) -> None:
            with query:  # finish the query, or the caller waits for its timeout
                query.reply(key, query.payload if query.payload is not None else b"")

        # Hold the token (a dropped token is undeclared at once). It comes after the
        # queryable: seeing it means the queryable is routable.
        with (
            session.declare_queryable(key, on_query),
            session.liveliness().declare_token(keys.alive(run, "bench", ECHO)),
        ):
            # Poll: the OS may deliver SIGTERM to one of Zenoh's threads, and Python runs
            # the handler only when the main thread next runs bytecode; a bare wait()
            # could then sleep through it.
            while not stop.wait(SIGNAL_POLL_S):
                pass


# --------------------------------------------------------------------- the measuring side


def start_echo(run: str, endpoint: str) -> subprocess.Popen[bytes]:
    """The echo process of ``run``, listening on ``endpoint`` (stop it with :func:`stop`)."""
    cmd = [sys.executable, os.path.abspath(__file__), "--serve", run, "--listen", endpoint]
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


def measure_raw_rtt(
    n: int = 2000,
    *,
    warmup: int = 200,
    timeout: float = 5.0,
    on_start: Callable[[subprocess.Popen[bytes]], None] | None = None,
) -> dict[str, float]:
    """Time ``n`` gets to an echo queryable in another process (after ``warmup`` gets).

    ``on_start`` sees the child process (tests check that it was stopped). Raises
    RuntimeError if a get does not come back with exactly one reply.
    """
    if n < 1 or warmup < 0:
        raise ValueError(f"need n >= 1 and warmup >= 0, got n={n}, warmup={warmup}")
    run = f"bench-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = free_tcp_endpoint()
    proc = start_echo(run, endpoint)
    if on_start is not None:
        on_start(proc)
    payload = bench_payload()
    samples: list[int] = []
    try:
        with open_session(zenoh_config(connect=[endpoint])) as session:
            try:
                wait_for_tokens(session, keys.alive(run, "bench", ECHO), 1, START_TIMEOUT_S)
            except TimeoutError as err:
                raise RuntimeError(f"echo process not ready (exit code {proc.poll()})") from err
            with session.declare_querier(
                keys.bench(run, ECHO),
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=timeout,
            ) as querier:
                for i in range(warmup + n):
                    t0 = time.perf_counter_ns()
                    replies = list(querier.get(payload=payload))
                    dt = time.perf_counter_ns() - t0
                    if len(replies) != 1 or replies[0].ok is None:
                        raise RuntimeError(f"get {i}: expected one ok reply, got {len(replies)}")
                    if i >= warmup:
                        samples.append(dt)
    finally:
        stop(proc)
    return summarize(samples)


MEASUREMENTS: dict[str, Measurement] = {"raw_get": measure_raw_rtt}
"""Name → measurement of ``n`` round trips; the first is the baseline of the ratios."""


def report(results: Mapping[str, Mapping[str, float]]) -> str:
    """A table of the results with each median's ratio to the first (the baseline)."""
    lines = [f"{'measurement':<16}{'n':>7}{'median':>10}{'p90':>10}{'p99':>10}{'ratio':>8}  (µs)"]
    base = next(iter(results.values()))["median_us"] if results else 1.0
    for name, r in results.items():
        lines.append(
            f"{name:<16}{int(r['n']):>7}{r['median_us']:>10.1f}{r['p90_us']:>10.1f}"
            f"{r['p99_us']:>10.1f}{r['median_us'] / base:>8.2f}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="timed round trips per measurement")
    ap.add_argument("--only", action="append", choices=sorted(MEASUREMENTS), default=None)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--serve", metavar="RUN", help=argparse.SUPPRESS)  # the echo child
    ap.add_argument("--listen", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.serve:
        serve(zenoh_config(listen=[args.listen] if args.listen else []), args.serve)
        return 0
    names = args.only or list(MEASUREMENTS)
    results: dict[str, Any] = {name: MEASUREMENTS[name](args.n) for name in names}
    print(json.dumps(results, indent=2) if args.json else report(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
