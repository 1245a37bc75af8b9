"""``ail world``: the world process of a distributed run, a thin main around its node.

It reads the experiment, seats its agents (the join queryables of ``world_server.node``),
prints ``READY <run> <endpoint>`` on its standard output, then plays every condition ×
seed over Zenoh through the one game loop, exactly as ``ail sim`` does in process.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from ail.config import AgentConfig, ConditionConfig, ExperimentConfig, dump_experiment
from ail.lifetime import Terminated, raise_on_signals
from ail.results import Mode, check_out, describe_departures, reserve
from protocol.zconfig import READY, config_from_args, free_tcp_endpoint, open_session, pick_port
from world_server.ports import RunStoppedError

if TYPE_CHECKING:
    from world_server.node import WorldNode

EXIT_FAILED = 1  # no run: the agents did not all join in time, or Zenoh would not open
EXIT_DEGRADED = 3  # every game played, but an agent was lost on the way
EXIT_STOPPED = 4  # stopped early: an agent was lost and --on-agent-lost is stop
RELEASE_S = 5.0  # how long the agents of a run that never started have to acknowledge


def _release(session: zenoh.Session, run: str, node: WorldNode) -> None:
    """Shutdown (``interrupted``) to the agents that joined a run that will not start, so
    that they end at once, not after waiting for a world that is gone."""
    from world_server.node import ZenohHub
    from world_server.wire import Deadlines

    seated = sorted(node.seating.secrets)
    if not seated:
        return
    node.closing = True
    hub = ZenohHub(session, run, seated, node.seating, deadlines=Deadlines(phase=RELEASE_S))
    try:
        hub.shutdown("interrupted")
    finally:
        hub.undeclare()


def world_main(
    args: argparse.Namespace, cfg: ExperimentConfig, out: Path, mode: Mode = "new"
) -> int:
    """Seat the experiment's agents, then play every condition × seed over Zenoh."""
    check_out(out, dump_experiment(cfg), mode)  # before READY: a bad --out fails fast
    peer = args.mode == "peer" or (args.mode is None and not args.config)
    if not args.listen and not args.connect and peer:  # somewhere agents can reach
        args.listen = [free_tcp_endpoint()]
    args.listen = [pick_port(e) for e in args.listen]  # READY names the port taken
    conf = config_from_args(args)  # a bad --config fails before the folder is made
    made = not out.exists()
    reserve(out)  # and nobody else writes it while the agents come
    try:
        return _serve(args, cfg, out, mode, conf)
    finally:
        if made:  # a world that could not start (a busy port, no agents) leaves no folder
            with contextlib.suppress(OSError):
                out.rmdir()  # only if still empty


def _serve(
    args: argparse.Namespace, cfg: ExperimentConfig, out: Path, mode: Mode, conf: zenoh.Config
) -> int:
    from ail.session import run_experiment
    from world_server.node import WorldNode, ZenohHub
    from world_server.wire import Deadlines, HubStats

    # once: the first signal ends the run (its summary says interrupted); those after it
    # are ignored, since two at once (a launcher's death: SIGTERM, and its orphaned
    # group's SIGHUP) cut the cleanup the first began, and the world hung; a world that
    # hangs anyway is SIGKILLed by whoever started it
    raise_on_signals(signal.SIGTERM, signal.SIGINT, signal.SIGHUP, once=True)
    stats = HubStats()
    stop_on_loss = getattr(args, "on_agent_lost", "continue") == "stop"
    try:
        with open_session(conf) as session:
            node = WorldNode(session, args.run, cfg.seats)
            endpoint = (args.listen or args.connect or ["-"])[0]
            print(f"{READY} {args.run} {endpoint}", flush=True)
            hub: ZenohHub | None = None
            try:
                try:
                    node.wait_for_agents(args.join_timeout)
                except TimeoutError:  # no run: the agents that came are told (exit 0)
                    _release(session, args.run, node)
                    raise
                deadlines = Deadlines(step=args.step_timeout, phase=args.phase_timeout,
                                      game=args.game_timeout, join=args.join_timeout)  # fmt: skip
                hub = ZenohHub(session, args.run, [a.name for a in cfg.agents], node.seating,
                               deadlines=deadlines, stats=stats, stop_on_loss=stop_on_loss,
                               rejoin=node.wait_for_agents)  # fmt: skip
                node.attach(hub)
                live = hub

                def factory(
                    c: ExperimentConfig, cond: ConditionConfig, seed: int,
                    agents: tuple[AgentConfig, ...],
                ) -> ZenohHub:  # fmt: skip
                    return live

                info = run_experiment(
                    cfg, out, hub_factory=factory, transport="zenoh",
                    show_progress=not args.quiet, mode=mode,
                    extra=lambda: {"wire": stats.summary(node.bad_joins)},
                )  # fmt: skip
            finally:
                if hub is not None:
                    node.closing = True
                    err = sys.exc_info()[1]  # why the run ends, if early: the agents are told
                    stopped = isinstance(err, RunStoppedError)
                    why = "done" if err is None else "stopped" if stopped else "interrupted"
                    acks = hub.shutdown(why)  # every agent acknowledges before the token goes
                    if unacked := sorted(a for a, ok in acks.items() if not ok):
                        # the results are written and whole: said, not a failure of the run
                        print(f"ail world: no Shutdown acknowledgement from {', '.join(unacked)}"
                              f" (not waited for past {args.phase_timeout:g} s)",
                              file=sys.stderr)  # fmt: skip
                    hub.undeclare()
                node.close()
    except Terminated as sig:
        print(f"ail world: stopped by {sig}", file=sys.stderr)
        return sig.exit_code
    except TimeoutError as err:  # the seats were not all taken in time: no game was played
        print(f"ail world: {err}", file=sys.stderr)
        return EXIT_FAILED
    except zenoh.ZError as err:  # e.g. the --listen endpoint is in use
        print(f"ail world: Zenoh: {str(err).split(' at /')[0]}", file=sys.stderr)
        return EXIT_FAILED
    except RunStoppedError as err:
        print(f"ail world: run stopped: {err}; results in {out} (status stopped)", file=sys.stderr)
        return EXIT_STOPPED
    if info.summary["status"] == "degraded":
        lost = describe_departures(info.summary["departures"])
        print(f"ail world: run degraded: {lost}; results in {out}", file=sys.stderr)
        return EXIT_DEGRADED
    return 0
