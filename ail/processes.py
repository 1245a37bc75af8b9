"""The three process kinds of a distributed run: ``ail world``, ``ail observer``, ``ail mentor``.

Each is a thin main around a node (``world_server.node``, ``protocol.agent_node``): parse
flags, open one Zenoh session (always closed, also on SIGTERM/SIGINT), run. The world
reads the experiment; agents learn their settings from the world's Welcome, so every
agent process is launched the same way: a run id, a name and where to connect.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import tomllib
from pathlib import Path
from types import FrameType

import tomli_w

from ail.agents import build_agent
from ail.config import AgentConfig, ConditionConfig, ExperimentConfig
from ail.schema import ConfigError, build, to_table
from protocol.agent_node import AgentNode
from protocol.brain import Brain
from protocol.errors import RemoteProtocolError
from protocol.messages import RunStart, Welcome
from protocol.zconfig import config_from_args, free_tcp_endpoint, open_session

READY = "READY"  # the world's first stdout line: "READY <run> <endpoint>"


class Terminated(Exception):  # noqa: N818 (a signal, not an error)
    """SIGTERM, turned into an exception so ``finally`` blocks close the session."""


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signal.Signals(signum).name)


def agent_config_toml(cfg: AgentConfig) -> str:
    return tomli_w.dumps(to_table(cfg))


def agent_config_from_welcome(msg: Welcome) -> AgentConfig:
    """The agent's settings carried by its Welcome, validated like an experiment file."""
    try:
        data = tomllib.loads(msg.config)
        return build(AgentConfig, data, "welcome.config")
    except (tomllib.TOMLDecodeError, ConfigError) as err:
        raise RemoteProtocolError(str(err), field="b.config", expected="an agent table") from err


# -- world ---------------------------------------------------------------------------


def world_main(args: argparse.Namespace, cfg: ExperimentConfig, out: Path) -> int:
    """Seat the experiment's agents, then play every condition × seed over Zenoh."""
    from ail.session import run_experiment, run_id
    from mdp.domain import load_domain
    from world_server.node import Deadlines, HubStats, WorldNode, ZenohHub

    domain = load_domain(cfg.domain, failure=cfg.failure)

    if not args.listen and not args.connect and args.mode == "peer":
        args.listen = [free_tcp_endpoint()]
    conf = config_from_args(args)
    signal.signal(signal.SIGTERM, _raise_terminated)
    stats = HubStats()
    try:
        with open_session(conf) as session:
            node = WorldNode(session, args.run, {a.name: a.kind for a in cfg.agents})
            endpoint = (args.listen or args.connect or ["-"])[0]
            print(f"{READY} {args.run} {endpoint}", flush=True)
            hub: ZenohHub | None = None
            try:
                node.wait_for_agents(args.join_timeout)
                deadlines = Deadlines(step=args.step_timeout, phase=args.phase_timeout)
                hub = ZenohHub(session, args.run, [a.name for a in cfg.agents], {},
                               deadlines=deadlines, stats=stats)  # fmt: skip
                live_hub = hub

                def factory(
                    c: ExperimentConfig, cond: ConditionConfig, seed: int,
                    agents: tuple[AgentConfig, ...],
                ) -> ZenohHub:  # fmt: skip
                    live_hub.configs = {a.name: agent_config_toml(a) for a in agents}
                    live_hub.run_start = RunStart(
                        run_id(c, cond.name, seed), c.name, cond.name, seed, domain.name,
                        domain.grid, {a.name: a.kind for a in agents}, c.games,
                    )  # fmt: skip
                    return live_hub

                run_experiment(
                    cfg, out, hub_factory=factory, transport="zenoh",
                    show_progress=not args.quiet,
                    extra=lambda: {"wire": {"missing_actions": stats.missing_actions,
                                            "bad_replies": stats.bad_replies,
                                            "missing_replies": stats.missing_replies,
                                            "bad_joins": node.bad_joins,
                                            "agents_left": sorted(node.left)}},
                )  # fmt: skip
            finally:
                if hub is not None:
                    hub.shutdown()
                    hub.undeclare()
                node.close()
    except Terminated as sig:
        print(f"ail world: stopped by {sig}", file=sys.stderr)
        return 143
    return 0


# -- agents --------------------------------------------------------------------------


def agent_main(args: argparse.Namespace, kind: str) -> int:
    """One agent process: join the world's run as ``--name`` and serve until told to stop."""

    def factory(msg: Welcome) -> Brain:
        cfg = agent_config_from_welcome(msg)
        if cfg.name != args.name:
            raise RemoteProtocolError("config for another agent", field="b.config",
                                      expected=args.name, got=cfg.name)  # fmt: skip
        if (kind == "mentor" and not cfg.mentors) or (kind == "observer" and not cfg.observes):
            raise RemoteProtocolError("wrong kind for this process", field="b.config.kind",
                                      expected=kind, got=cfg.kind)  # fmt: skip
        return build_agent(cfg)

    conf = config_from_args(args)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        with open_session(conf) as session:
            node = AgentNode(session, args.run, args.name, kind, factory,
                             offer_timeout=args.offer_timeout)  # fmt: skip
            node.install_signal_handlers()
            node.serve(join_timeout=args.join_timeout)
    except (TimeoutError, RuntimeError) as err:
        print(f"ail {kind}: {err}", file=sys.stderr)
        return 1
    return 0
