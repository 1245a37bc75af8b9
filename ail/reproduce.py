"""Reproduce every shipped experiment and write the tables that report it.

For each experiment: the paper's method (its ``experiment.toml`` as it stands) and then
each of its named ablations (``[[ablations]]``), each run in full in process; the claims
of ``ail/experiments/<name>/claims.py`` on each; all of it recorded in
``docs/results/claims.json``. The tables of ``docs/RESULTS.md`` and the README (between
``<!-- claims:... -->`` markers) are rendered from that file and nothing else, so a test
can check that what is committed is what the recorded results say. Exit status: 0 only
when every claim of every run holds, 1 otherwise, 2 for a usage error.

    python scripts/reproduce.py [fig2b fig2d@mu0_observer ...] [--jobs N] [--out DIR]
    python scripts/reproduce.py --render     # the tables from claims.json only
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ail.claims import (
    ALPHA,
    GENERATED_RULE,
    Claim,
    check,
    claim_p,
    from_paper,
    generated_verdict,
    holm,
)

ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "docs" / "results" / "claims.json"
GENERATED = ROOT / "docs" / "results" / "generated.json"  # scripts/generated_sweep.py --record
RESULTS_MD = ROOT / "docs" / "RESULTS.md"
README = ROOT / "README.md"
MARK = "<!-- claims:{} -->"
END = "<!-- /claims:{} -->"


def runs_of(names: list[str]) -> list[str]:
    """Every run to make: each experiment, then its ablations, in the registry's order;
    ``X@A`` names one run."""
    from ail.config import ConfigError, load_experiment
    from mdp.registry import REGISTRY

    out: list[str] = []
    shipped = set(REGISTRY.names("experiment"))
    for name in names or list(REGISTRY.names("experiment")):
        if name.partition("@")[0] not in shipped:  # before anything is played
            raise ConfigError(
                name,
                f"not a shipped experiment (one of {', '.join(sorted(shipped))}): "
                "this script reproduces docs/RESULTS.md; for your own experiment use "
                "`ail sim FILE` and `ail claims RESULTS --claims YOUR_CLAIMS.py`",
            )
        if "@" in name:
            load_experiment(name)  # an unknown experiment or ablation fails here
            out.append(name)
            continue
        out.append(name)
        out += [f"{name}@{a.name}" for a in load_experiment(name).ablations]
    return out


def run_one(label: str, out_root: Path, jobs: int, *, play: bool = True) -> dict[str, Any]:
    """Play one run in full (or, ``play`` false, take the results folder it left) and
    return its record: the claims, with what was run."""
    from ail.config import load_experiment
    from ail.session import run_experiment

    cfg = load_experiment(label)
    out = out_root / cfg.label
    t0 = time.perf_counter()
    if play:
        run_experiment(cfg, out, show_progress=False, mode="force", jobs=jobs)
    else:
        summary = out / "summary.json"
        status = json.loads(summary.read_text()).get("status") if summary.exists() else None
        if status != "complete":
            raise FileNotFoundError(f"{out}: no complete results to re-check")
    seconds = time.perf_counter() - t0
    ablation = next(
        (a for a in load_experiment(cfg.name).ablations if a.name == cfg.ablation), None
    )
    return {
        "label": cfg.label,
        "experiment": cfg.name,
        "ablation": cfg.ablation,
        "ablation_description": ablation.description if ablation else "",
        "seeds": len(cfg.seeds),
        "games": cfg.games,
        "conditions": [c.name for c in cfg.conditions],
        "seconds": round(seconds, 1),
        "date": time.strftime("%Y-%m-%d"),
        "claims": [asdict(c) for c in check(out)],
    }


def claims_of(record: dict[str, Any]) -> list[Claim]:
    return [Claim(**c) for c in record["claims"]]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_results(record: dict[str, Any]) -> str:
    """The RESULTS.md table: the paper's method first, each ablation beside it."""
    lines = [
        "| figure | the paper's claim | run | measured | decision rule | holds |",
        "|---|---|---|---|---|---|",
    ]
    for run in record["runs"]:
        method = f"`{run['ablation']}` (ablation)" if run["ablation"] else "**the paper's method**"
        for c in claims_of(run):
            holds = "yes" if c.holds else "**no**"
            lines.append(
                f"| {c.figure} | {_cell(c.text)} | {method} | {_cell(c.measured)} | "
                f"{_cell(c.rule)} | {holds} |"
            )
    lines.append("")
    lines.append("Ablations (each a departure from the paper's method, run on its own):")
    lines.append("")
    for run in record["runs"]:
        if run["ablation"]:
            lines.append(
                f"- `{run['experiment']}@{run['ablation']}`: {run['ablation_description']}"
            )
    runs = record["runs"]
    held = sum(c["holds"] for r in runs for c in r["claims"])
    total = sum(len(r["claims"]) for r in record["runs"])
    head = [r for r in record["runs"] if not r["ablation"]]

    def tally(rs: list[dict[str, Any]]) -> str:
        return f"{sum(c['holds'] for r in rs for c in r['claims'])} of " + str(
            sum(len(r["claims"]) for r in rs)
        )

    paper = [r for r in head if from_paper(r["experiment"])]
    ours = [r for r in head if not from_paper(r["experiment"])]
    lines += [
        "",
        f"Under the paper's method **{tally(paper)}** of the paper's claims hold ("
        + ", ".join(sorted({r["experiment"] for r in paper}))
        + (
            f"), and {tally(ours)} of this project's own ("
            + ", ".join(sorted({r["experiment"] for r in ours}))
            + ": claims the paper does not make, on an experiment it only proposes)"
            if ours
            else ")"
        )
        + f"; over every run, ablations included, {held} of {total}. Runs: "
        + ", ".join(
            f"{r['label']} ({r['seeds']} seeds × {r['games']} games)" for r in record["runs"]
        )
        + f". Recorded on {record['machine']}, "
        + ", ".join(sorted({r["date"] for r in record["runs"]}))
        + ".",
        "",
        *render_holm(record),
    ]
    return "\n".join(lines)


def holm_of(run: dict[str, Any]) -> list[tuple[Claim, float, float]]:
    """The claims of one run that rest on a test, each with its p and its Holm-adjusted p
    over that run's tested claims (one family per run)."""
    tested = [(c, p) for c in claims_of(run) if (p := claim_p(c.numbers)) is not None]
    return [(c, p, adj) for (c, p), adj in zip(tested, holm([p for _, p in tested]), strict=True)]


def render_holm(record: dict[str, Any]) -> list[str]:
    """What Holm's correction within each run would change: the claims that hold at
    p < α alone but not once the run's other tests are counted."""
    lost = [
        (run["label"], c, p, adj)
        for run in record["runs"]
        for c, p, adj in holm_of(run)
        if c.holds and not adj < ALPHA
    ]
    head = (
        f"Each claim is tested on its own at p < {ALPHA}. Corrected for the other tests of "
        "its run (Holm's step-down method, one family per run: the claims that rest on a "
        "p-value, a claim of several tested conjuncts by its largest)"
    )
    if not lost:
        return [head + ", every claim that holds still holds."]
    return [
        head + f", {len(lost)} that hold would not:",
        "",
        *(
            f"- `{label}`: {_cell(c.text)} (p = {p:.2g}, Holm-adjusted {adj:.2g})"
            for label, c, p, adj in lost
        ),
    ]


def render_readme(record: dict[str, Any], gen: dict[str, Any] | None = None) -> str:
    """The README's table: the paper's method only, one row per claim, and the generated
    domains' claim (``gen``, scripts/generated_sweep.py) last."""
    lines = ["| figure | claim | measured (the paper's method) | holds |", "|---|---|---|---|"]
    for run in record["runs"]:
        if run["ablation"]:
            continue
        for c in claims_of(run):
            lines.append(
                f"| {c.figure} | {_cell(c.text)} | {_cell(c.measured)} | "
                f"{'yes' if c.holds else '**no**'} |"
            )
    if gen is not None:
        holds, p = generated_verdict(gen["wins"], gen["domains"])
        better, worse = domain_split(gen)
        lines.append(
            f"| generated | {_cell(gen['claim'])} (fig2b's conditions on {gen['domains']} "
            f"domains nobody tuned) | paid ahead on **{gen['wins']} of {gen['domains']}** "
            f"(sign test p = {p:.2g}); per domain ({gen['seeds']} seeds, two-sided Welch p < "
            f"{ALPHA}): paid significantly better on {better}, worse on {worse} | "
            f"{'yes' if holds else '**no**'} |"
        )
    return "\n".join(lines)


def domain_split(gen: dict[str, Any]) -> tuple[int, int]:
    """On how many generated domains paid is significantly better, and worse, than the
    control (two-sided Welch's t-test at α from each arm's recorded mean and 95 % CI
    half-width over ``seeds``: the standard deviation is the half-width · √n / t)."""
    from scipy import stats

    n = int(gen["seeds"])
    t = float(stats.t.ppf(0.975, n - 1))
    better = worse = 0
    for r in gen["results"]:
        (mp, hp), (mc, hc) = r["paid"], r["control"]
        res = stats.ttest_ind_from_stats(
            mp, hp * n**0.5 / t, n, mc, hc * n**0.5 / t, n, equal_var=False
        )
        if res.pvalue < ALPHA:
            better += mp > mc
            worse += mp < mc
    return better, worse


def render_generated(gen: dict[str, Any] | None) -> str:
    """The generated-domains claim (scripts/generated_sweep.py): one row per domain."""
    if gen is None:
        return (
            "(not recorded yet: `python scripts/generated_sweep.py --record "
            "docs/results/generated.json`)"
        )
    holds, p = generated_verdict(gen["wins"], gen["domains"])
    lines = [
        f"**{gen['claim']}**: {'yes' if holds else '**no**'} — paid beats the control "
        f"on **{gen['wins']} of {gen['domains']}** domains (sign test p = {p:.2g}; "
        f"{gen['seeds']} seeds × {gen['games']} games each, generator seeds {gen['first']}–"
        f"{gen['first'] + gen['domains'] - 1}; rule: {GENERATED_RULE}; recorded {gen['date']}).",
        "",
        "| domain | size | paid | control | seeds paid ahead | offers | accepted | why not |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in gen["results"]:
        lines.append(
            f"| {r['name']} | {r['size']} | {r['paid'][0]:.1f} ± {r['paid'][1]:.1f} | "
            f"{r['control'][0]:.1f} ± {r['control'][1]:.1f} | {r['seed_wins']}/{gen['seeds']} | "
            f"{r['offers']} | {r['accepted']} | {_cell('; '.join(r['causes']))} |"
        )
    return "\n".join(lines)


def load_generated() -> dict[str, Any] | None:
    if not GENERATED.exists():
        return None
    data: dict[str, Any] = json.loads(GENERATED.read_text(encoding="utf-8"))
    return data


def splice(text: str, name: str, table: str) -> str:
    """``text`` with the block between the ``name`` markers replaced by ``table``."""
    start, end = MARK.format(name), END.format(name)
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise ValueError(f"no {start} ... {end} block")
    return pattern.sub(lambda _: f"{start}\n{table}\n{end}", text)


def write_tables(record: dict[str, Any]) -> None:
    for path, name, table in (
        (RESULTS_MD, "results", render_results(record)),
        (RESULTS_MD, "generated", render_generated(load_generated())),
        (README, "readme", render_readme(record, load_generated())),
    ):
        path.write_text(splice(path.read_text(encoding="utf-8"), name, table), encoding="utf-8")


def load_record(path: Path | None = None) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((path or RECORD).read_text(encoding="utf-8"))
    return data


def failed(record: dict[str, Any]) -> list[str]:
    out = [
        f"{r['label']}: {c['text']}" for r in record["runs"] for c in r["claims"] if not c["holds"]
    ]
    gen = load_generated()
    if gen is not None and not generated_verdict(gen["wins"], gen["domains"])[0]:
        out.append(f"generated domains: {gen['claim']}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="experiments (with their ablations) or X@ABLATION")
    ap.add_argument("--out", type=Path, default=Path("results/reproduce"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    ap.add_argument("--render", action="store_true", help="only re-render the tables")
    ap.add_argument(
        "--recheck", action="store_true", help="the claims on the results already in --out"
    )
    args = ap.parse_args(argv)
    if args.render:
        record = load_record()
    else:
        from ail.config import ConfigError

        try:
            labels = runs_of(args.runs)
        except (ConfigError, KeyError) as err:
            print(f"reproduce: {err}", file=sys.stderr)
            return 2
        old = {r["label"]: r for r in load_record()["runs"]} if RECORD.exists() else {}
        for label in labels:
            prev = old.get(label, {})
            rec = run_one(label, args.out, args.jobs, play=not args.recheck)
            if args.recheck and prev:  # the run's own time and date stay
                rec |= {k: prev[k] for k in ("seconds", "date") if k in prev}
            old[label] = rec
            marks = ", ".join("holds" if c["holds"] else "DOES NOT HOLD" for c in rec["claims"])
            print(f"== {label}: {rec['seconds']} s — {marks}", flush=True)
            for c in claims_of(rec):
                print("  ", c.line())
        order = runs_of([])
        record = {
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}",
            "runs": [old[k] for k in order if k in old] + [old[k] for k in old if k not in order],
        }
        RECORD.parent.mkdir(parents=True, exist_ok=True)
        RECORD.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    write_tables(record)
    bad = failed(record)
    print(f"\n{len(bad)} claim(s) do not hold" + "".join(f"\n  - {b}" for b in bad))
    return 1 if bad else 0
