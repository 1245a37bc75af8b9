"""Fig. 4's claims: side payments raise the machine shop's combined reward, by about the
paper's ratio (~1.56: 'approximately 56 % higher')."""

from __future__ import annotations

import math

import numpy as np

from ail.claims import WELCH, Claim, interval, significant, welch_greater
from ail.plot import Results, combined_finals

PAPER_RATIO = 1.56
TOLERANCE = 0.2  # ours: within ±20 % of the paper's ratio


def ratio_interval(a: list[float], b: list[float], n_boot: int = 10_000) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of mean(a)/mean(b), seeds resampled per arm
    (a fixed generator: the same folder always gives the same interval)."""
    rng = np.random.default_rng(0)
    x, y = np.asarray(a, float), np.asarray(b, float)
    mx = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
    my = y[rng.integers(0, y.size, (n_boot, y.size))].mean(axis=1)
    ok = my > 0
    if not ok.any():
        return (math.nan, math.nan)
    lo, hi = np.percentile(mx[ok] / my[ok], [2.5, 97.5])
    return float(lo), float(hi)


def claims(res: Results) -> list[Claim]:
    with_p, without = (
        combined_finals(res.games, "side_payments"),
        combined_finals(res.games, "control"),
    )
    iw, io = interval(with_p), interval(without)
    ratio = iw.mean / io.mean if io.mean > 0 else math.inf
    lo, hi = ratio_interval(with_p, without) if io.mean > 0 else (math.nan, math.nan)
    p = welch_greater(with_p, without)
    band = (PAPER_RATIO * (1 - TOLERANCE), PAPER_RATIO * (1 + TOLERANCE))
    nums = {"with": iw.mean, "with_ci": iw.half, "without": io.mean, "without_ci": io.half,
            "ratio": ratio, "ratio_low": lo, "ratio_high": hi, "p": p}  # fmt: skip
    measured = (
        f"combined final net **{iw.text('.0f')}** with vs **{io.text('.0f')}** without side "
        f"payments ({iw.n} seeds): **{ratio:.2f}×** (95 % CI {lo:.2f}-{hi:.2f})"
    )
    return [
        Claim("fig4", "side payments raise the combined reward", significant(p), nums,
              measured=f"{measured}, p = {p:.2g}", rule=WELCH),
        Claim("fig4", "by about the paper's ratio: ~1.56x after 1000 games",
              io.mean > 0 and band[0] <= ratio <= band[1], nums,
              measured=measured, rule=f"ratio in [{band[0]:.2f}, {band[1]:.2f}]: the paper's "
              f"1.56 ± {TOLERANCE:.0%} (the tolerance is ours)"),
    ]  # fmt: skip
