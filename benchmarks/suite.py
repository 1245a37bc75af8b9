"""``python -m benchmarks``: every section, one table, one JSON (issue 14 point 1).

Every figure is a ratio against a baseline measured in the same run (the machine is shared
and its load drifts), except the few that are absolute by definition (memory, the
100,000-state solve), which never fail. A row's ``better`` says which way its ratio should
go: ``higher`` (a speed-up, ``ratio >= target``) or ``lower`` (an overhead,
``ratio <= target``). The command exits 1 only when a ratio is *far* from its target:
below half of it (``higher``) or above twice it (``lower``).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final, Literal, TypedDict

import numpy as np
import scipy
from rich.console import Console
from rich.table import Table

import ail
from benchmarks import bench_experiments, bench_observer, bench_solve
from mdp.domain import load_domain
from mdp.solve import policy_evaluation, solve_policy_iteration

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_JSON = Path("results/bench.json")
DOCS_JSON = ROOT / "docs" / "results" / "bench.json"
BENCHMARKS_MD = ROOT / "docs" / "BENCHMARKS.md"
README = ROOT / "README.md"
TABLE_MARK = "bench:table"
README_MARK = "bench:readme"
SCHEMA = 1


class Row(TypedDict):
    section: str
    what: str
    measured: float | None
    unit: str  # of measured and baseline: "s", "MB", "games/s", "ns/nz", "states", ""
    baseline: float | None
    baseline_what: str
    ratio: float | None
    target: float | None
    better: Literal["higher", "lower"]
    absolute: bool  # the target is an absolute figure: reported, never failing
    ok: bool | None
    note: str
    readme: bool  # one of the README's headline rows


def row(
    section: str,
    what: str,
    measured: float | None,
    *,
    unit: str = "s",
    baseline: float | None = None,
    baseline_what: str = "",
    ratio: float | None = None,
    target: float | None = None,
    better: Literal["higher", "lower"] = "higher",
    absolute: bool = False,
    note: str = "",
    readme: bool = False,
) -> Row:
    """One figure; ``ok`` from ``ratio`` (or, ``absolute``, ``measured``) and ``target``."""
    if ratio is None and measured is not None and baseline and not absolute:
        ratio = measured / baseline
    value = measured if absolute else ratio
    ok = None
    if target is not None and value is not None:
        ok = value >= target if better == "higher" else value <= target
    return Row(
        section=section,
        what=what,
        measured=measured,
        unit=unit,
        baseline=baseline,
        baseline_what=baseline_what,
        ratio=ratio,
        target=target,
        better=better,
        absolute=absolute,
        ok=ok,
        note=note,
        readme=readme,
    )


def far_from_target(r: Row) -> bool:
    """What fails the command: a ratio below half its target, or above twice it."""
    if r["absolute"] or r["target"] is None or r["ratio"] is None:
        return False
    if r["better"] == "higher":
        return r["ratio"] < r["target"] / 2
    return r["ratio"] > 2 * r["target"]


# ---------------------------------------------------------------------------- sections


def section_solve(short: bool) -> tuple[list[Row], Any]:
    """(a) bench_solve's figures: ours against pymdptoolbox, the bandwidth limit."""
    data = bench_solve.run(short)
    rows: list[Row] = []
    peer = data["peer"]
    for r in data["sizes"]:
        S = r["states"]
        for kind, label in (("pi", "policy iteration"), ("vi", "value iteration")):
            f = r[kind]
            skipped = f.get("peer_skipped")
            note = (
                "peer not installed"
                if skipped == "not installed"
                else f"peer skipped: {skipped}"
                if skipped
                else ""
            )
            rows.append(
                row(
                    "solve",
                    f"{label}, {S:,} states",
                    f["ours_s"],
                    baseline=f.get("peer_s"),
                    baseline_what="pymdptoolbox",
                    ratio=f.get("ratio"),
                    target=f.get("target"),
                    note=note,
                    readme=kind == "pi" and S in bench_solve.PI_TARGETS,
                )
            )
            # a ratio peer/ours: measured is ours, so the ratio is baseline / measured
        w = r["sweep"]
        rows.append(
            row(
                "solve",
                f"value iteration backup per nonzero, {S:,} states",
                w["ours_vi_ns_per_nz"],
                unit="ns/nz",
                baseline=w["limit_ns_per_nz"],
                baseline_what="bare CSR mat-vec",
                better="lower",
            )
        )
    for big in data.get("large", []):
        rows.append(
            row(
                "solve",
                f"policy iteration, {big['name']} ({big['states']:,} states)",
                big["ours_s"],
                target=big["target_s"],
                better="lower",
                absolute=True,
                note="absolute by definition (issue 14.2)",
                readme=True,
            )
        )
    largest = data.get("largest_within_10s", {})
    for kind, label in (("pi", "policy iteration"), ("vi", "value iteration")):
        if f"ours_{kind}" not in largest:
            continue
        ours = largest[f"ours_{kind}"]["states"]
        theirs = largest.get(f"peer_{kind}", {}).get("states")
        rows.append(
            row(
                "solve",
                f"largest gridworld within 10 s, {label}",
                ours,
                unit="states",
                baseline=theirs,
                baseline_what="pymdptoolbox",
                ratio=ours / theirs if ours and theirs else None,
                note="" if peer["available"] else "peer not installed",
            )
        )
    return rows, data


def section_observer(short: bool) -> tuple[list[Row], Any]:
    """(b) one game's work of an observer and a mentor on maze12, per policy evaluation."""
    data = bench_observer.measure(games=5 if short else 20)
    base = data["seconds"][bench_observer.BASELINE]
    rows = [
        row(
            "observer",
            f"{name}, {data['domain']}",
            s,
            baseline=base,
            baseline_what="one policy evaluation",
        )
        for name, s in data["seconds"].items()
        if name != bench_observer.BASELINE
    ]
    return rows, data


def shipped_experiments() -> list[str]:
    return sorted(
        p.parent.name for p in (Path(ail.__file__).parent / "experiments").glob("*/experiment.toml")
    )


def plain_evaluation_s(domain: str, gamma: float = 0.95) -> float:
    """One plain policy evaluation of ``domain``'s first role, at its optimal policy."""
    d = load_domain(domain)
    m = d.mdp(d.roles[0])
    pi, _ = solve_policy_iteration(m.T, m.R, gamma)
    return bench_observer.timed(lambda: policy_evaluation(m.T, m.R, gamma, pi))


FIG2B_JOBS_SEEDS: Final = (1, 2, 3, 4, 5)  # 3,000 games: the size issue 14.3's target is for
FIG2B_JOBS_TARGET_S: Final = 15.0


def section_sim(short: bool) -> tuple[list[Row], Any]:
    """(c) games per second of ``ail sim`` per shipped experiment (one seed, few games),
    and (full form) the full fig2b's wall time."""
    games = 2 if short else 30
    rows: list[Row] = []
    raw: list[dict[str, Any]] = []
    evals: dict[str, float] = {}
    for name in shipped_experiments():
        r = bench_experiments.measure(name, games=games, seeds=(1,))
        if r["domain"] not in evals:
            evals[r["domain"]] = plain_evaluation_s(r["domain"])
        r["plain_evaluation_s"] = evals[r["domain"]]
        raw.append(r)
        rows.append(
            row(
                "sim",
                f"{name}: one game ({r['games']} games, {r['games_per_s']:.1f} games/s)",
                r["s_per_game"],
                baseline=r["plain_evaluation_s"],
                baseline_what=f"one policy evaluation of {Path(r['domain']).stem}",
            )
        )
    if not short:
        r = bench_experiments.measure("fig2b")
        raw.append(r)
        rows.append(
            row(
                "sim",
                f"the full fig2b ({r['runs']} runs, {r['games']:,} games), wall time",
                r["seconds"],
                note=f"{r['games_per_s']:.0f} games/s, one core",
                readme=True,
            )
        )
        r = bench_experiments.measure("fig2b", seeds=FIG2B_JOBS_SEEDS, jobs=2)
        raw.append(r)
        rows.append(
            row(
                "sim",
                f"fig2b with `--jobs 2`, {len(FIG2B_JOBS_SEEDS)} seeds ({r['runs']} runs, "
                f"{r['games']:,} games), wall time; absolute by definition (issue 14.3)",
                r["seconds"],
                absolute=True,
                target=FIG2B_JOBS_TARGET_S,
                better="lower",
                note=f"{r['games_per_s']:.0f} games/s on 2 worker processes",
                readme=True,
            )
        )
    return rows, raw


def section_transport(short: bool) -> tuple[list[Row], Any]:
    """(d) bench_step's ratios: a lockstep step over Zenoh against a raw round trip."""
    from benchmarks import bench_step, bench_zenoh_rtt  # zenoh only where needed

    n, rounds, warmup = (200, 3, 50) if short else (2000, 3, 200)
    data = bench_step.measure(n, rounds, warmup)
    mid = data["rounds"][len(data["rounds"]) // 2]
    floors = {"raw_pubsub": "raw pub-sub round trip", "raw_get": "raw get round trip",
              "codec_pubsub": "the codec's round trip"}  # fmt: skip
    what = {
        "codec_pubsub": "the codec's round trip (a step's encode, decode and HMACs, nothing else)",
        "step_trivial": "step to a trivial agent (protocol + transport)",
        "step_mentor": "step to a real `ail mentor`",
        "raw_get": "raw get round trip",
        "propose_trivial": "negotiation round (one offer, signed replies) to a trivial agent",
    }
    rows = []
    for name, ratio in data["ratios"].items():
        measured, floor = name.split("/")
        rows.append(
            row(
                "transport",
                f"{what[measured]} / {floors[floor]}",
                mid[measured]["median_us"] * 1e-6,
                baseline=mid[floor]["median_us"] * 1e-6,
                baseline_what=floors[floor],
                ratio=ratio,
                target=bench_step.TARGETS.get(measured) if floor == "raw_pubsub" else None,
                better="lower",
                note=f"ratio: the median of {rounds} rounds' ratios ({n} each); "
                f"times: round {len(data['rounds']) // 2 + 1}'s",
                readme=measured == "step_mentor",
            )
        )
    with bench_zenoh_rtt.echoes(2) as (session, run):
        one = bench_zenoh_rtt.time_pubsub(session, run, n, warmup, fanout=1)
        two = bench_zenoh_rtt.time_pubsub(session, run, n, warmup, fanout=2)
    data["fanout"] = {"1": one, "2": two}
    rows.append(
        row(
            "transport",
            "fan-out to 2 echoes / 1 echo (raw pub-sub)",
            two["median_us"] * 1e-6,
            baseline=one["median_us"] * 1e-6,
            baseline_what="one echo",
            better="lower",
        )
    )
    return rows, data


def section_market(short: bool) -> tuple[list[Row], Any]:
    """(d') issue 10's market figures (``benchmarks/bench_market.py``): one host process
    of N mentors; a negotiation round to all N against the raw get, lockstep steps with
    all N active against the raw pub-sub round trip, and memory per hosted agent."""
    from benchmarks import bench_market  # zenoh only where needed

    sizes, steps, rounds = ((1, 4), 100, 50) if short else (bench_market.SIZES, 500, 300)
    data = bench_market.measure(sizes, steps, rounds)
    pubsub = data["floors"]["raw_pubsub"]["median_us"] * 1e-6
    blocks = bench_market.BLOCKS
    interleaved_note = (f"ratio: the median of {blocks} blocks' ratios, each {rounds // blocks} "
                        f"rounds against {rounds // blocks} raw gets timed just before; times: "
                        "medians over all blocks")  # fmt: skip
    rows: list[Row] = []
    shared = [r for r in data["sizes"] if r["shared_states"]]
    for r in shared:
        if "round" in r:
            n = r["agents"]
            rows.append(row(
                "market", f"negotiation round to {n} hosted mentor(s) (trivial brains) / "
                "raw get round trip", r["round"]["median_us"] * 1e-6,
                baseline=r["raw_get"]["median_us"] * 1e-6, ratio=r["round_ratio"],
                baseline_what="raw get round trip", better="lower",
                target=bench_market.ROUND_TARGET if n == 16 else None,
                note=interleaved_note,
            ))  # fmt: skip
    for r in data["sizes"]:
        if not r["shared_states"] and "round" in r:  # what N one-agent processes would cost
            rows.append(row(
                "market", f"negotiation round to {r['agents']} hosted mentor(s), one query "
                "each (no Batch, PROTOCOL §8.11) / raw get round trip",
                r["round"]["median_us"] * 1e-6, baseline=r["raw_get"]["median_us"] * 1e-6,
                ratio=r["round_ratio"], baseline_what="raw get round trip",
                better="lower", note=interleaved_note,
            ))  # fmt: skip
    for r in shared:
        n, brain = r["agents"], r["brain"]
        rows.append(row(
            "market", f"lockstep step, {n} active hosted mentor(s) ({brain} brains), "
            f"{r['steps_per_s']:.0f} steps/s", r["step_us"] * 1e-6, baseline=pubsub,
            baseline_what="raw pub-sub round trip", better="lower",
            note=f"{steps} steps",
        ))  # fmt: skip
        if n == 64:
            rows.append(row(
                "market", f"steps/s with 64 active hosted mentors ({brain} brains); absolute "
                "by definition (issue 10)", r["steps_per_s"], unit="steps/s", absolute=True,
                target=bench_market.STEPS_TARGET, better="higher", readme=brain == "mentor",
            ))  # fmt: skip
    plain = [r for r in data["sizes"] if not r["shared_states"]]
    if len(plain) > 1:  # without the batch path's fixed cost (docs/BENCHMARKS.md)
        one, big = plain[0], plain[-1]
        per = (big["rss_kb"] - one["rss_kb"]) / (big["agents"] - one["agents"]) / 1024
        rows.append(row(
            "market", f"memory per hosted trivial agent, no sharing (RSS growth "
            f"{one['agents']} -> {big['agents']}); absolute", per, unit="MB", absolute=True,
        ))  # fmt: skip
    for brain in ("trivial", "mentor"):
        mine = [r for r in shared if r["brain"] == brain]
        one, big = mine[0], mine[-1]
        if big["agents"] > one["agents"]:
            per = (big["rss_kb"] - one["rss_kb"]) / (big["agents"] - one["agents"]) / 1024
            rows.append(row(
                "market", f"memory per hosted {brain} agent (RSS growth {one['agents']} -> "
                f"{big['agents']}); absolute", per, unit="MB", absolute=True,
                baseline=one["rss_kb"] / 1024, baseline_what="a host of one agent",
            ))  # fmt: skip
    return rows, data


def _children(pid: int) -> list[int]:
    out = []
    for status in Path("/proc").glob("[0-9]*/status"):
        with contextlib.suppress(OSError):
            text = status.read_text()
            ppid = int(text.split("PPid:")[1].split()[0])
            if ppid == pid:
                out.append(int(status.parent.name))
    return out


def _hwm_kb(pid: int) -> int | None:
    with contextlib.suppress(OSError, IndexError, ValueError):
        text = Path(f"/proc/{pid}/status").read_text()
        return int(text.split("VmHWM:")[1].split()[0])
    return None


def _kind(pid: int) -> str:
    with contextlib.suppress(OSError):
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if b"ail.cli" in argv:
            return argv[argv.index(b"ail.cli") + 1].decode()
    return "other"


def section_memory(short: bool) -> tuple[list[Row], Any]:
    """(e) peak RSS (VmHWM, polled) of each process kind of a short ``ail run fig2b``."""
    games = 3 if short else 20
    peak: dict[int, tuple[str, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "ail.cli",
            "run",
            "fig2b",
            "--seeds",
            "1",
            "--games",
            str(games),
            "--out",
            tmp,
            "--quiet",
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while proc.poll() is None:
                for pid in _children(proc.pid):
                    kb = _hwm_kb(pid)
                    if kb is not None:
                        kind = peak[pid][0] if pid in peak else _kind(pid)
                        peak[pid] = (kind, max(kb, peak.get(pid, ("", 0))[1]))
                time.sleep(0.05)
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(10)
    if proc.returncode != 0:
        raise RuntimeError(f"ail run fig2b exited {proc.returncode}")
    by_kind: dict[str, float] = {}
    for kind, kb in peak.values():
        by_kind[kind] = max(by_kind.get(kind, 0.0), kb / 1024)
    rows = [
        row(
            "memory",
            f"peak RSS of the {kind} process (`ail run fig2b`, {games} games)",
            mb,
            unit="MB",
            note="VmHWM, polled every 50 ms",
            readme=True,
        )
        for kind, mb in sorted(by_kind.items())
    ]
    return rows, {"games": games, "peak_mb": by_kind}


SECTIONS: dict[str, Callable[[bool], tuple[list[Row], Any]]] = {
    "solve": section_solve,
    "observer": section_observer,
    "sim": section_sim,
    "transport": section_transport,
    "market": section_market,
    "memory": section_memory,
}


# ---------------------------------------------------------------------------- the machine


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "zenoh": _version("eclipse-zenoh"),
        "pymdptoolbox": _version("pymdptoolbox"),
    }


def run(sections: Sequence[str], short: bool) -> dict[str, Any]:
    """Every row of ``sections`` and their raw figures, as JSON-able data."""
    rows: list[Row] = []
    raw: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    for name in sections:
        t0 = time.perf_counter()
        got, raw[name] = SECTIONS[name](short)
        seconds[name] = time.perf_counter() - t0
        rows.extend(got)
    for r in rows:  # JSON has no NaN or infinity
        for k in ("measured", "baseline", "ratio"):
            v = r[k]
            if isinstance(v, float) and not math.isfinite(v):
                r[k] = None
    return {
        "schema": SCHEMA,
        "date": datetime.date.today().isoformat(),
        "short": short,
        "machine": machine(),
        "sections": list(sections),
        "section_seconds": seconds,
        "rows": rows,
        "raw": raw,
    }


# ---------------------------------------------------------------------------- rendering


def fmt_value(v: float | None, unit: str) -> str:
    if v is None:
        return "—"
    if unit == "s":
        if v < 1e-3:
            return f"{v * 1e6:.3g} µs"
        return f"{v * 1e3:.3g} ms" if v < 1.0 else f"{v:.3g} s"
    if unit == "states":
        return f"{v:,.0f}"
    if unit == "MB":
        return f"{v:.0f} MB" if v >= 10 else f"{v:.2g} MB"
    return f"{v:.3g} {unit}".strip()


def fmt_ratio(r: float | None) -> str:
    if r is None:
        return "—"
    return f"{r:,.0f}×" if r >= 100 else f"{r:.3g}×"


def fmt_target(r: Row) -> str:
    t = r["target"]
    if t is None:
        return "—"
    sign = "≥" if r["better"] == "higher" else "≤"
    if r["absolute"]:
        return f"{'≥' if r['better'] == 'higher' else '<'} {fmt_value(t, r['unit'])}"
    return f"{sign} {fmt_ratio(t)}"


def fmt_ok(r: Row) -> str:
    if r["ok"] is None:
        return ""
    return "yes" if r["ok"] else ("FAR" if far_from_target(r) else "no")


def cells(r: Row) -> list[str]:
    base = fmt_value(r["baseline"], r["unit"])
    if r["baseline"] is not None and r["baseline_what"]:
        base = f"{base} ({r['baseline_what']})"
    elif r["baseline_what"]:
        base = f"— ({r['baseline_what']})"
    return [
        r["section"],
        f"{r['what']}; {r['note']}" if r["note"] else r["what"],
        fmt_value(r["measured"], r["unit"]),
        base,
        fmt_ratio(r["ratio"]),
        fmt_target(r),
        fmt_ok(r),
    ]


HEAD = ["section", "what", "measured", "baseline", "ratio", "target", "ok"]


def machine_line(m: dict[str, Any]) -> str:
    return (
        f"{m['cpu']}, {m['cores']} cores, load {m['load_average'][0]:.2f}; Python "
        f"{m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, zenoh {m['zenoh']}, "
        f"pymdptoolbox {m['pymdptoolbox']}"
    )


def print_table(data: dict[str, Any], console: Console | None = None) -> None:
    console = console or Console(width=None if sys.stdout.isatty() else 200)
    console.print(machine_line(data["machine"]))
    table = Table(*HEAD, title=f"python -m benchmarks{' --short' if data['short'] else ''}")
    for r in data["rows"]:
        table.add_row(*cells(r))
    console.print(table)


def _md(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def esc(c: str) -> str:
        return c.replace("|", "\\|")

    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def render_docs_table(data: dict[str, Any]) -> str:
    """What ``docs/BENCHMARKS.md`` holds between its table markers."""
    form = "python -m benchmarks --short" if data["short"] else "python -m benchmarks"
    return f"`{form}` on {data['date']}: {machine_line(data['machine'])}.\n\n" + _md(
        HEAD, [cells(r) for r in data["rows"]]
    )


def render_readme_table(data: dict[str, Any]) -> str:
    """What the README's "Speed" section holds between its markers: the headline rows."""
    rows = [
        [r["what"], fmt_value(r["measured"], r["unit"]), fmt_ratio(r["ratio"]), fmt_target(r)]
        for r in data["rows"]
        if r["readme"]
    ]
    return (
        f"On {data['date']} ({data['machine']['cpu']}, {data['machine']['cores']} cores), "
        "from `docs/results/bench.json`:\n\n" + _md(["what", "measured", "ratio", "target"], rows)
    )


def replace_between(text: str, mark: str, body: str) -> str:
    start, end = f"<!-- {mark} -->", f"<!-- /{mark} -->"
    i, j = text.index(start) + len(start), text.index(end)
    return text[:i] + "\n" + body + "\n" + text[j:]


def between(text: str, mark: str) -> str:
    start, end = f"<!-- {mark} -->", f"<!-- /{mark} -->"
    return text[text.index(start) + len(start) : text.index(end)].strip("\n")


def write_docs(data: dict[str, Any]) -> None:
    for path, mark, body in (
        (BENCHMARKS_MD, TABLE_MARK, render_docs_table(data)),
        (README, README_MARK, render_readme_table(data)),
    ):
        path.write_text(
            replace_between(path.read_text(encoding="utf-8"), mark, body), encoding="utf-8"
        )


# ---------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("--short", action="store_true", help="the CI form: seconds, not minutes")
    ap.add_argument(
        "--only",
        action="append",
        choices=list(SECTIONS),
        metavar="SECTION",
        help=f"run only this section (repeatable): {', '.join(SECTIONS)}",
    )
    ap.add_argument(
        "--json",
        type=Path,
        default=DEFAULT_JSON,
        metavar="PATH",
        help=f"where the JSON goes (default {DEFAULT_JSON})",
    )
    ap.add_argument(
        "--write-docs",
        action="store_true",
        help="also copy the JSON to docs/results/bench.json and regenerate the "
        "tables of docs/BENCHMARKS.md and README.md from it",
    )
    ap.add_argument(
        "--from",
        dest="source",
        type=Path,
        default=None,
        metavar="PATH",
        help="measure nothing: print (with --write-docs: render) this JSON",
    )
    args = ap.parse_args(argv)
    if args.source is not None:
        text = args.source.read_text(encoding="utf-8")
        data = json.loads(text)
        if args.write_docs and args.source.resolve() != DOCS_JSON:
            DOCS_JSON.parent.mkdir(parents=True, exist_ok=True)
            DOCS_JSON.write_text(text, encoding="utf-8")
    else:
        data = run(args.only or list(SECTIONS), args.short)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(data, indent=1, ensure_ascii=False) + "\n"
        args.json.write_text(text, encoding="utf-8")
        if args.write_docs:
            DOCS_JSON.parent.mkdir(parents=True, exist_ok=True)
            DOCS_JSON.write_text(text, encoding="utf-8")
    print_table(data)
    if args.write_docs:
        write_docs(data)
    far = [r for r in data["rows"] if far_from_target(r)]
    for r in far:
        print(
            f"far from target: {r['what']}: {fmt_ratio(r['ratio'])} (target {fmt_target(r)})",
            file=sys.stderr,
        )
    return 1 if far else 0
