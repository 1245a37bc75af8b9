"""``ail run`` against ``ail sim``, byte for byte, for experiments with many agents, N times.

For each experiment below (two observers and one mentor, one observer and three mentors,
three observers and two mentors, two agents of kind ``both``), each repetition runs it
with every agent its own process over Zenoh (``ail run``) and in process (``ail sim``),
and compares games.csv, events.jsonl, ledger.jsonl and metrics.csv. Prints one line per
comparison and exits non-zero if any differ. With ``--agents-per-process K`` the
``ail run`` side packs each kind's agents into hosts of K (which the world then asks
with one Batch query each, docs/PROTOCOL.md §8.11).

Run: ``.venv/bin/python scripts/equivalence.py [--times 5] [--games 10]
[--agents-per-process K]``.
"""

from __future__ import annotations

import argparse
import filecmp
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = (
    str(ROOT / "tests" / "experiments" / "obs2_men1.toml"),
    str(ROOT / "tests" / "experiments" / "obs1_men3.toml"),
    str(ROOT / "tests" / "experiments" / "obs3_men2.toml"),
    "flags",
)
FILES = ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv")


def ail(*args: str) -> None:
    cmd = [sys.executable, "-m", "ail.cli", *args, "--quiet"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--times", type=int, default=5)
    ap.add_argument("--games", type=int, default=10)
    ap.add_argument("--agents-per-process", type=int, default=None, metavar="K")
    args = ap.parse_args()
    packing = ([] if args.agents_per_process is None
               else ["--agents-per-process", str(args.agents_per_process)])  # fmt: skip
    differ = 0
    with tempfile.TemporaryDirectory(prefix="ail-equivalence-") as tmp:
        for experiment in EXPERIMENTS:
            name = Path(experiment).stem
            flags = ["--games", str(args.games)] + ([] if experiment.endswith(".toml")
                                                    else ["--seeds", "1"])  # fmt: skip
            sim = Path(tmp) / f"{name}-sim"
            ail("sim", experiment, "--out", str(sim), *flags)
            for i in range(args.times):
                run = Path(tmp) / f"{name}-run{i}"
                t0 = time.perf_counter()
                ail("run", experiment, "--out", str(run), *flags, *packing)
                same = [f for f in FILES if filecmp.cmp(run / f, sim / f, shallow=False)]
                differ += len(same) < len(FILES)
                verdict = (
                    "identical"
                    if len(same) == len(FILES)
                    else "DIFFERENT: " + ", ".join(f for f in FILES if f not in same)
                )
                print(f"{name:<10} run {i + 1}/{args.times}: {verdict} "
                      f"({time.perf_counter() - t0:.1f} s)", flush=True)  # fmt: skip
    print(f"{differ} comparison(s) differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
