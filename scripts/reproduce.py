"""Run every shipped experiment and its ablations, check the claims, write the tables.

    .venv/bin/python scripts/reproduce.py [fig2b fig2d@mu0_observer ...] [--jobs N]
    .venv/bin/python scripts/reproduce.py --render

See ``ail.reproduce``: exits 0 only when every claim holds.
"""

from __future__ import annotations

from ail.reproduce import main

if __name__ == "__main__":
    raise SystemExit(main())
