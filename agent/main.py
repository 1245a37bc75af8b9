"""``ail observer`` / ``ail mentor``: one agent process, a thin main around its host.

Parse flags, open one Zenoh session (always closed, also on SIGTERM/SIGINT), serve the
agents named (one ``--name``, several, or ``--name P --count K`` for ``P1``..``PK``:
``agent.host``) on it. Agents learn their settings from the world's Welcome, so every
agent process is launched the same way: a run id, its names and where to connect. Exit
status: 0 once every agent it serves got the world's Shutdown; 128 + the signal when
SIGTERM/SIGINT stopped it before that; 1 if a join failed or was refused (for a host: any
one agent's, and then it serves none and names each agent that failed; but a name the run
has no seat for is named and left out, the rest served, and 1 is its exit at the end),
or if an agent's own brain raised (a plugin's bug: the
process ends, its traceback logged, and the world counts its agents lost); 3 if the
world vanished without a Shutdown (its token gone for ``agent.node.WORLD_GRACE_S``: a
token that comes back, as after this process was paused past the lease, means a rejoin
instead). A client started before its router (the
world of a secure run) retries opening its session until ``--join-timeout``. With
``--stats FILE`` it writes its counters there at exit (``agent.endpoint.EndpointStats``;
for several agents, an object of them keyed by name).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Iterator

import zenoh

from agent.brain import build_agent
from agent.endpoint import AgentEndpoint
from agent.host import AgentHost, JoinFailedError, hosted_names
from agent.node import JoinRefusedError
from mdp.registry import REGISTRY
from protocol.messages import Kind
from protocol.zconfig import config_from_args

EXIT_JOIN_FAILED = 1
EXIT_WORLD_VANISHED = 3
EXIT_BRAIN_FAILED = 1  # an agent's own brain raised (a plugin's bug, say)
OPEN_RETRY_S = 0.25


def agent_main(args: argparse.Namespace, kind: Kind) -> int:
    """One agent process: join the world's run as every agent of ``--name`` (and
    ``--count``) and serve until told to stop. The names were checked by the CLI."""
    names = hosted_names(args.name, getattr(args, "count", None))
    REGISTRY.allow_only(getattr(args, "plugin", ()))  # the Welcome's settings are the world's
    conf = config_from_args(args)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    endpoints = [AgentEndpoint(name, kind, build_agent) for name in names]
    stop = threading.Event()
    signals: list[int] = []  # what stopped us, if a signal did

    def on_signal(signum: int, frame: object) -> None:
        signals.append(signum)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    try:
        with _session(conf, args.join_timeout, stop) as session:
            host = AgentHost(session, args.run, endpoints, stop=stop)
            host.serve(join_timeout=args.join_timeout)
    except (TimeoutError, JoinRefusedError, JoinFailedError) as err:
        print(f"ail {kind}: {err}", file=sys.stderr)
        return EXIT_JOIN_FAILED
    finally:
        if getattr(args, "stats", None) is not None:
            stats = {e.name: e.stats.as_dict() for e in endpoints}
            body = stats[names[0]] if len(names) == 1 else stats
            args.stats.write_text(json.dumps(body) + "\n", encoding="utf-8")
    if (failed := host.failure) is not None:  # its traceback is logged above
        print(f"ail {kind}: agent {failed[0]}'s brain raised {failed[1]!r}: the process "
              "ends (the world counts the agent lost)", file=sys.stderr)  # fmt: skip
        return EXIT_BRAIN_FAILED
    if host.world_gone:
        print(f"ail {kind}: the world vanished without a Shutdown", file=sys.stderr)
        return EXIT_WORLD_VANISHED
    if signals and not all(e.shut_down for e in endpoints if e.name not in host.refused):
        print(f"ail {kind}: stopped by {signal.Signals(signals[0]).name}", file=sys.stderr)
        return 128 + signals[0]  # stopped before the run's end
    for refusal in host.refused.values():  # the others played: this one never had a seat
        print(f"ail {kind}: {refusal}", file=sys.stderr)
    return EXIT_JOIN_FAILED if host.refused else 0


@contextlib.contextmanager
def _session(conf: zenoh.Config, timeout: float, stop: threading.Event) -> Iterator[zenoh.Session]:
    """A session, opened as soon as it can be: a client started before its router (the
    world of a secure run) cannot open one yet, so it tries again until ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError as err:
            if stop.is_set():
                raise TimeoutError(f"stopped before a Zenoh session could open: {err}") from err
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"could not open a Zenoh session within {timeout:g} s: {err}"
                ) from err
            stop.wait(OPEN_RETRY_S)
    with session:  # Session.__exit__ closes it
        yield session
