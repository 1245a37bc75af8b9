"""``ail observer`` / ``ail mentor``: one agent process, a thin main around its node.

Parse flags, open one Zenoh session (always closed, also on SIGTERM/SIGINT), serve.
Agents learn their settings from the world's Welcome, so every agent process is launched
the same way: a run id, a name and where to connect. Exit status: 0 after the world's
Shutdown; 1 if the join failed or was refused; 3 if the world vanished without one.
"""

from __future__ import annotations

import argparse
import logging
import sys

import zenoh

from agent.brain import build_agent
from agent.endpoint import AgentEndpoint
from agent.node import AgentNode, JoinRefusedError
from protocol.messages import Kind
from protocol.zconfig import config_from_args, open_session

EXIT_JOIN_FAILED = 1
EXIT_WORLD_VANISHED = 3


def agent_main(args: argparse.Namespace, kind: Kind) -> int:
    """One agent process: join the world's run as ``--name`` and serve until told to stop."""
    conf = config_from_args(args)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    endpoint = AgentEndpoint(args.name, kind, build_agent)
    try:
        with open_session(conf) as session:
            node = AgentNode(session, args.run, endpoint)
            node.install_signal_handlers()
            node.serve(join_timeout=args.join_timeout)
    except (TimeoutError, JoinRefusedError, zenoh.ZError) as err:
        print(f"ail {kind}: {err}", file=sys.stderr)
        return EXIT_JOIN_FAILED
    if node.world_gone.is_set() and not endpoint.shut_down:
        print(f"ail {kind}: the world vanished without a Shutdown", file=sys.stderr)
        return EXIT_WORLD_VANISHED
    return 0
