"""The paper's claims, checked against a results folder: numbers, not pictures.

Each figure's claim (docs/DESIGN.md §2, "Results the paper reports") becomes one or more
``Claim`` records computed from ``games.csv`` / ``metrics.csv`` / ``states.csv``: what
was measured (mean with a 95 % confidence interval over seeds where it applies), the
decision rule and whose it is (the paper's number, or a threshold of ours), and whether
the claim holds. Each experiment's claims live beside its ``experiment.toml``, in its
folder's ``claims.py`` (``ail/experiments/<name>/claims.py``: ``claims(res) ->
list[Claim]``), and are computed the same way for the paper's method and for each of
its ablations. ``scripts/reproduce.py`` runs them on the full experiments and writes the
tables of ``docs/RESULTS.md`` and the README from them.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ail.plot import Results, load_results

Number = float
ALPHA = 0.05  # every two-sample test here: one-sided, at this level (ours)


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper, as measured here."""

    figure: str
    text: str
    holds: bool
    numbers: dict[str, Number] = field(default_factory=dict)
    detail: str = ""
    #: what was measured, for a reader (the table's "measured" column)
    measured: str = ""
    #: the decision rule, and whose threshold it is ("ours" unless the paper gives it)
    rule: str = ""

    def line(self) -> str:
        mark = "holds" if self.holds else "DOES NOT HOLD"
        nums = ", ".join(f"{k}={v:.4g}" for k, v in self.numbers.items())
        tail = f" — {self.detail}" if self.detail else ""
        return f"[{self.figure}] {mark}: {self.text} ({nums}){tail}"


def check(results_dir: Path) -> list[Claim]:
    """Every claim this results folder can speak to: its experiment's own ``claims.py``
    (``ail/experiments/<name>/``), found by the experiment's name; none for another."""
    return claims_of(load_results(results_dir))


def claims_of(res: Results) -> list[Claim]:
    """The claims of ``res``'s experiment (by its name) on ``res``; none for another."""
    try:
        module = importlib.import_module(f"ail.experiments.{res.name}.claims")
    except ModuleNotFoundError:
        return []
    claims: Callable[[Results], list[Claim]] = module.claims
    return claims(res)


def from_paper(experiment: str) -> bool:
    """Whether ``experiment``'s claims are the paper's: its ``claims.py`` says otherwise with
    ``FROM_PAPER = False`` (``market``: issue 10's claims on a market the paper only
    proposes), so that a tally of "the paper's claims" counts the paper's alone."""
    try:
        module = importlib.import_module(f"ail.experiments.{experiment}.claims")
    except ModuleNotFoundError:
        return False
    return bool(getattr(module, "FROM_PAPER", True))


def claim_p(numbers: dict[str, Number]) -> float | None:
    """The p-value a claim's verdict rests on: its ``p``; for a claim of several tested
    conjuncts (``p_...``, all of which must hold: an intersection-union test) the largest;
    None for a claim decided without a test (a share, a count, a ratio's interval)."""
    if "p" in numbers:
        return float(numbers["p"])
    parts = [float(v) for k, v in numbers.items() if k.startswith("p_")]
    return max(parts) if parts else None


def holm(ps: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the k-th smallest of m is
    multiplied by m - k + 1 and the sequence made non-decreasing (capped at 1), so that
    rejecting where an adjusted p < α keeps the family-wise error at α. A NaN stays NaN
    and is not counted in m."""
    finite = sorted((p, i) for i, p in enumerate(ps) if math.isfinite(p))
    out = [math.nan] * len(ps)
    m, running = len(finite), 0.0
    for k, (p, i) in enumerate(finite):
        running = max(running, min(1.0, (m - k) * p))
        out[i] = running
    return out


def report(claims: Sequence[Claim]) -> str:
    return "\n".join(c.line() for c in claims)


# -- statistics over seeds (each seed one independent run) --------------------------


@dataclass(frozen=True, slots=True)
class Interval:
    """Mean of one number per seed with its 95 % confidence interval (Student's t)."""

    mean: float
    low: float
    high: float
    n: int

    @property
    def half(self) -> float:
        return (self.high - self.low) / 2

    def text(self, fmt: str = ".3g") -> str:
        if self.n < 2 or not math.isfinite(self.half):
            return f"{self.mean:{fmt}} (n = {self.n})"
        return f"{self.mean:{fmt}} ± {self.half:{fmt}}"


def interval(xs: Sequence[float]) -> Interval:
    """Mean and 95 % CI; a single value gets an infinitely wide interval. A value that is
    not a finite number makes it all NaN, so that every claim on it fails: it was left
    out, and a claim held on the seeds that remained (a researcher's review)."""
    a = np.asarray(list(xs), dtype=np.float64)
    n = int(a.size)
    if n == 0 or not np.isfinite(a).all():
        return Interval(math.nan, math.nan, math.nan, n)
    m = float(a.mean())
    if n < 2:
        return Interval(m, -math.inf, math.inf, n)
    h = float(stats.t.ppf(0.975, n - 1) * a.std(ddof=1) / math.sqrt(n))
    return Interval(m, m - h, m + h, n)


def _constant(x: np.ndarray) -> bool:
    """No spread beyond rounding: a t statistic would be noise over noise."""
    return bool(x.std() <= 1e-12 * (1.0 + abs(float(x.mean()))))


def welch_greater(a: Sequence[float], b: Sequence[float]) -> float:
    """One-sided p-value of Welch's t-test that mean(a) > mean(b). Two constant samples
    (no spread) give 0 when a's value is larger and 1 otherwise."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.size < 2 or y.size < 2:
        return math.nan
    if _constant(x) and _constant(y):
        return 0.0 if x.mean() > y.mean() else 1.0
    return float(stats.ttest_ind(x, y, equal_var=False, alternative="greater").pvalue)


def one_sample_greater(a: Sequence[float], value: float = 0.0) -> float:
    """One-sided p-value of Student's t-test that mean(a) > ``value`` (paired designs:
    ``a`` is the per-seed difference)."""
    x = np.asarray(a, dtype=np.float64)
    if x.size < 2:
        return math.nan
    if _constant(x):
        return 0.0 if x.mean() > value else 1.0
    return float(stats.ttest_1samp(x, value, alternative="greater").pvalue)


def significant(p: float) -> bool:
    return math.isfinite(p) and p < ALPHA


WELCH = f"Welch's t-test over seeds, one-sided p < {ALPHA} (ours)"


def sign_test_greater(wins: int, n: int) -> float:
    """One-sided p-value of the sign test that more than half of ``n`` paired comparisons
    favour the first arm: ``wins`` of ``n`` against a fair coin (a tie is not a win)."""
    if n < 1:
        return math.nan
    return float(stats.binomtest(wins, n, 0.5, alternative="greater").pvalue)


GENERATED_RULE = (
    "paid's mean final cumulative net above the control's on more than half of the domains, "
    f"by a one-sided sign test over the domains, p < {ALPHA} (ours)"
)


def generated_verdict(wins: int, domains: int) -> tuple[bool, float]:
    """The generated-domains claim (``scripts/generated_sweep.py``) from its counts: whether
    it holds under :data:`GENERATED_RULE`, and the sign test's p. Eleven wins of 20 is not
    evidence of "most" (p = 0.41); 15 of 20 is (p = 0.021)."""
    p = sign_test_greater(wins, domains)
    return wins > domains / 2 and significant(p), p


def per_seed_final(res: Results, agent: str, column: str = "cum_net") -> dict[str, list[float]]:
    """Per condition, ``agent``'s ``column`` after its last game, one value per seed."""
    from ail.plot import conditions_of, per_seed_series

    out: dict[str, list[float]] = {}
    for c in conditions_of(res.games):
        series = per_seed_series(res.games, c, agent, column)  # type: ignore[arg-type]
        vals = [float(s[~np.isnan(s)][-1]) for s in series.values() if np.any(~np.isnan(s))]
        if vals:
            out[c] = vals
    return out


def per_seed_total(res: Results, agent: str, column: str) -> dict[str, list[float]]:
    """Per condition, the per-seed sum of ``column`` over games (payments, acceptances)."""
    from ail.plot import conditions_of, per_seed_series

    return {
        c: [float(np.nansum(s)) for s in per_seed_series(res.games, c, agent, column).values()]  # type: ignore[arg-type]
        for c in conditions_of(res.games)
        if any(r.agent == agent and r.condition == c for r in res.games)
    }


def claims_from_file(path: Path) -> Callable[[Results], list[Claim]]:
    """The ``claims(res) -> list[Claim]`` of a user's own claims file (a ``claims.py`` like
    a shipped experiment's): loaded only when asked for by name (``ail claims --claims``),
    never from a path a results folder names, which would run its code."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"ail_user_claims_{abs(hash(path))}", path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ValueError(f"--claims {path}: no such Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # importlib's recipe: a dataclass looks its module up
    spec.loader.exec_module(module)
    fn = getattr(module, "claims", None)
    if not callable(fn):
        raise ValueError(f"--claims {path}: defines no function claims(res) -> list[Claim]")
    return fn  # type: ignore[no-any-return]


def add_claims_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``ail claims DIR [--claims FILE]``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "claims", help="check an experiment's claims on a results folder (exit 1 if one fails)"
    )
    p.add_argument("results", type=Path, metavar="DIR", help="a results folder")
    p.add_argument(
        "--claims", type=Path, default=None, metavar="FILE",
        help="your own claims file (def claims(res) -> list[Claim], as "
        "ail/experiments/*/claims.py); default: the shipped experiment's, by its name",
    )  # fmt: skip
    return p


def cmd_claims(args: argparse.Namespace) -> int:
    """Each claim's line; 0 if every claim holds, 1 if one does not, 2 if none applies."""
    from ail.plot import PlotError

    try:
        res = load_results(args.results)
    except (PlotError, ValueError) as err:
        print(f"ail claims: error: {err}", file=sys.stderr)
        return 2
    try:
        found = claims_from_file(args.claims)(res) if args.claims else claims_of(res)
    except Exception as err:  # a claims file's own bug, or data it cannot read: not exit 1,
        # which says a claim does not hold
        print(f"ail claims: error: the claims could not be computed: "
              f"{type(err).__name__}: {err}", file=sys.stderr)  # fmt: skip
        return 2
    if not found:
        print(f"ail claims: error: no claims for experiment {res.name!r}: a shipped "
              "experiment's are found by its name; give your own with --claims FILE",
              file=sys.stderr)  # fmt: skip
        return 2
    for c in found:
        print(c.line())
    return 0 if all(c.holds for c in found) else 1
