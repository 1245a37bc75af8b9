"""The ``ail`` command's entry point: ``ail.cli.main`` once it is imported.

Importing the CLI (numpy, scipy, zenoh, msgspec) takes most of a second; a Ctrl-C in that
second would otherwise end in a traceback. Here it ends as any other interruption does:
one line and exit 130.
"""

from __future__ import annotations

import sys

EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C
EXIT_USAGE = 2  # argparse's exit for a refused command line (every ail command's)


def main() -> int:
    try:
        from ail.cli import main as cli_main
    except KeyboardInterrupt:
        print("ail: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return cli_main()


if __name__ == "__main__":  # python -m ail.entry: what ail run starts its processes with
    sys.exit(main())
