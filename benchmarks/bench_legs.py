"""Where a lockstep step's time goes, leg by leg, against the legs of the raw pub-sub
round trip measured in the same run (issue 9: why a step is not within 1.3× its floor).

Both are timed with ``time.monotonic_ns``, one clock for every process of the machine, at
the same points of the same pattern:

- ``raw``: this process publishes on ``ping``, the echo's subscriber callback publishes the
  payload back (``bench_zenoh_rtt``, its echo timing itself), this process's subscriber
  callback wakes the waiting thread (``time_pubsub``);
- ``step``: ``ZenohHub.step`` to a trivial agent (``bench_step.TimedAgentNode``, action 0):
  the world encodes and publishes the StepRequest, the agent's callback decodes and
  checks it, encodes and signs its Action and publishes it, the world's callback checks
  it (``action_of``: decode, verify, match) and wakes the step.

Each leg is the median over ``n`` round trips of the time from one point to the next; the
legs of one kind add up to about its total (medians do not add exactly).

Run: ``.venv/bin/python benchmarks/bench_legs.py [--n 2000] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from benchmarks.bench_step import TRIVIAL, TimedPublisher, seated, steps
from benchmarks.bench_zenoh_rtt import echoes, time_pubsub
from protocol.messages import StepRequest
from world_server.node import ZenohHub

WARMUP: Final = 200


class TimedHub(ZenohHub):
    """A ZenohHub that notes, for the step in flight, when its states' publication began
    and ended, when its action callback began, and when its check of the Action
    (``action_of``) began and ended."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.marks: dict[str, int] = {}
        self._plain_states = self._states
        self._states = TimedPublisher(self._states, self._record)  # type: ignore[assignment]

    def _record(self, t0: int, t1: int) -> None:
        self.marks["put0"], self.marks["put1"] = t0, t1

    def _on_action(self, sample: zenoh.Sample) -> None:
        self.marks["callback"] = time.monotonic_ns()
        super()._on_action(sample)

    def action_of(self, agent: str, data: bytes, msg: StepRequest) -> int | None:
        self.marks["check0"] = time.monotonic_ns()
        out = super().action_of(agent, data, msg)
        self.marks["check1"] = time.monotonic_ns()
        return out

    def undeclare(self) -> None:
        self._states = self._plain_states
        super().undeclare()


def _medians(legs: dict[str, list[int]]) -> dict[str, float]:
    return {name: float(np.median(v)) / 1e3 for name, v in legs.items()}


def raw_legs(n: int) -> dict[str, float]:
    """The raw pub-sub round trip's legs (µs, medians of ``n``)."""
    with tempfile.TemporaryDirectory() as tmp:
        stamps = str(Path(tmp) / "echo.json")
        rows: list[tuple[int, int, int, int]] = []
        with echoes(1, stamps=stamps) as (session, run):
            time_pubsub(session, run, n, WARMUP, legs=rows)
        echo = json.loads(Path(stamps).read_text())
    rows, echo = rows[-n:], echo[-n:]
    return _medians({
        "the world publishes": [r[1] - r[0] for r in rows],
        "→ the other's callback": [e[0] - r[1] for r, e in zip(rows, echo, strict=True)],
        "the other's work and publication": [e[1] - e[0] for e in echo],
        "→ the world's callback": [r[2] - e[1] for r, e in zip(rows, echo, strict=True)],
        "the world's callback, to the waiting thread awake": [r[3] - r[2] for r in rows],
        "total": [r[3] - r[0] for r in rows],
    })  # fmt: skip


def step_legs(n: int) -> dict[str, float]:
    """A step's legs to a trivial agent (µs, medians of ``n``)."""
    with tempfile.TemporaryDirectory() as tmp:
        stamps = str(Path(tmp) / "agent.json")
        rows: list[tuple[int, ...]] = []
        with seated(TRIVIAL, hub_type=TimedHub, stamps=stamps) as (hub, game, _):
            assert isinstance(hub, TimedHub)
            m = hub.marks
            for msg in steps(game, TRIVIAL, WARMUP + n):
                t0 = time.monotonic_ns()
                if len(hub.step(msg)) != 1:
                    raise RuntimeError(f"step {msg.t}: no action ({hub.stats})")
                t1 = time.monotonic_ns()
                rows.append((t0, m["put0"], m["put1"], m["callback"], m["check0"], m["check1"], t1))
        agent = json.loads(Path(stamps).read_text())
    rows, agent = rows[-n:], agent[-n:]
    pairs = list(zip(rows, agent, strict=True))
    return _medians({
        "the world's set-up (encode the StepRequest, arm the step)": [r[1] - r[0] for r in rows],
        "the world publishes": [r[2] - r[1] for r in rows],
        "→ the other's callback": [a[0] - r[2] for r, a in pairs],
        "the other's work (decode, check, act, encode, sign)": [a[1] - a[0] for a in agent],
        "the other's publication": [a[2] - a[1] for a in agent],
        "→ the world's callback": [r[3] - a[2] for r, a in pairs],
        "the world's callback, to its check": [r[4] - r[3] for r in rows],
        "the world's check (decode, verify, match)": [r[5] - r[4] for r in rows],
        "the rest, to the step returned": [r[6] - r[5] for r in rows],
        "total": [r[6] - r[0] for r in rows],
    })  # fmt: skip


def render(raw: dict[str, float], step: dict[str, float]) -> str:
    lines = ["raw pub-sub round trip (µs, medians):"]
    lines += [f"  {k:<64}{v:>8.1f}" for k, v in raw.items()]
    lines += ["step to a trivial agent (µs, medians):"]
    lines += [f"  {k:<64}{v:>8.1f}" for k, v in step.items()]
    lines.append(f"step / raw: {step['total'] / raw['total']:.2f}×")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="timed round trips of each kind")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"--n must be >= 1, got {args.n}")
    raw, step = raw_legs(args.n), step_legs(args.n)
    print(json.dumps({"raw": raw, "step": step}, indent=2) if args.json else render(raw, step))
    return 0


if __name__ == "__main__":
    sys.exit(main())
