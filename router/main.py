"""``ail router``: a Zenoh router opened from the Python package, from a JSON5 config.

What ``zenohd`` does for a deployment, without a second binary: it routes, and with
the config ``ail acl --router`` writes it authenticates every process (user/password,
optionally TLS certificates) and enforces the run's access policy (``protocol.acl``).
It prints ``READY router <endpoint> <zenoh id>`` once listening, and closes on SIGTERM, SIGINT or
SIGHUP (exit 128 + the signal). The same config serves ``eclipse/zenoh`` in
``docker-compose.yml``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from protocol.zconfig import DEFAULT_ROUTER, READY, config_from_args


def router_main(args: argparse.Namespace) -> int:
    """Open the router session and hold it until a signal."""
    if args.mode not in (None, "router"):
        print(f"ail router: error: --mode {args.mode}: a router's mode is router", file=sys.stderr)
        return 2
    args.mode = "router"
    if not args.listen and not args.config:
        args.listen = [DEFAULT_ROUTER]
    stop = threading.Event()
    got: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        got.append(signum)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, on_signal)
    try:
        with zenoh.open(config_from_args(args)) as session:
            shown = (args.listen or ["(the config's)"])[0]
            print(f"{READY} router {shown} {session.info.zid()}", flush=True)
            while not stop.wait(0.2):
                pass
    except zenoh.ZError as err:
        print(f"ail router: Zenoh: {str(err).split(' at /')[0]}", file=sys.stderr)
        return 1
    return 128 + got[0] if got else 0
