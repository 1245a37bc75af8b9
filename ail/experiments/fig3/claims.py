"""Fig. 3's claims: the frontier effect of VOD, concentrated relevance, and regret that
rises along the mentor's path.

Per seed, after the last recorded game: the mentor's *path* is the states demonstrated
more than three times, the *frontier* the states demonstrated one to three times (rarely
seen, so their VOD still carries the spread of few samples, not the prior's value: a
never-demonstrated state would make the comparison "data against prior"). Along the path
(cells ordered by their distance from the observer's start, walking on path cells only)
the regret's Spearman rank correlation with the distance is taken. Each claim is a one-
sided test over seeds of the per-seed statistic.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy import stats

from ail.claims import Claim, interval, one_sample_greater, significant
from ail.plot import Results, StateRow

RARE = (1, 3)  # the frontier: demonstrated 1 to 3 times


def _distances(path: set[tuple[int, int]], start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Steps from the path cell nearest ``start`` to every path cell it reaches on path."""
    first = min(path, key=lambda c: (abs(c[0] - start[0]) + abs(c[1] - start[1]), c))
    dist = {first: 0}
    todo = deque([first])
    while todo:
        r, c = todo.popleft()
        for nxt in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if nxt in path and nxt not in dist:
                dist[nxt] = dist[(r, c)] + 1
                todo.append(nxt)
    return dist


def _start_cell(res: Results) -> tuple[int, int]:
    d = res.domain
    if d is None:
        return (0, 0)
    states, _ = d.starts("observer") if "observer" in d.roles else d.starts(d.roles[0])
    r, c = (int(x) for x in d.cells[int(states[0]) % d.n_cells])
    return (r, c)


def _per_seed(rows: list[StateRow], start: tuple[int, int]) -> dict[str, float]:
    cells = {(r.row, r.col): r for r in rows if r.aux == 0}
    demos = {k: r.values["demos"] for k, r in cells.items()}
    path = {k for k, n in demos.items() if n > RARE[1]}
    rare = {k for k, n in demos.items() if RARE[0] <= n <= RARE[1]}
    out = {"path_states": float(len(path)), "rare_states": float(len(rare))}
    out["vod_path"] = float(np.mean([cells[k].values["vod"] for k in path])) if path else math.nan
    out["vod_rare"] = float(np.mean([cells[k].values["vod"] for k in rare])) if rare else math.nan
    rel = np.sort([r.values["relevance"] for r in rows])[::-1]
    k = max(1, round(0.05 * rel.size))
    out["top5pct_share"] = float(rel[:k].sum() / rel.sum()) if rel.sum() > 0 else 0.0
    # the share the top k would hold were relevance spread evenly over the states where it
    # is not 0: how much of the concentration is only that most states have none
    support = int(np.count_nonzero(rel > 0))
    out["support"], out["states"] = float(support), float(rel.size)
    out["even_share"] = min(1.0, k / support) if support else 0.0
    dist = _distances(path, start) if path else {}
    if len(dist) >= 3:
        keys = sorted(dist)
        rho = stats.spearmanr([dist[k] for k in keys], [cells[k].values["regret"] for k in keys])
        out["regret_rho"] = float(rho.statistic)
    else:
        out["regret_rho"] = math.nan
    return out


def claims(res: Results) -> list[Claim]:
    last = max(r.game for r in res.states)
    start = _start_cell(res)
    seeds = sorted({r.seed for r in res.states})
    per = [_per_seed([r for r in res.states if r.seed == s and r.game == last], start)
           for s in seeds]  # fmt: skip
    gap = [x["vod_rare"] - x["vod_path"] for x in per]
    p_gap = one_sample_greater([g for g in gap if math.isfinite(g)])
    share = interval([x["top5pct_share"] for x in per])
    even, support = interval([x["even_share"] for x in per]), interval([x["support"] for x in per])
    # concentrated beyond the states where relevance is 0: relevance spread evenly over
    # its support would give the top 5 % a large share too (a flat map on 20 of 95 states)
    excess = [x["top5pct_share"] - x["even_share"] for x in per]
    p_excess = one_sample_greater(excess)
    rho = interval([x["regret_rho"] for x in per])
    p_rho = one_sample_greater([x["regret_rho"] for x in per if math.isfinite(x["regret_rho"])])
    vp, vr = interval([x["vod_path"] for x in per]), interval([x["vod_rare"] for x in per])
    games = last + 1
    return [
        Claim("fig3", f"after {games} demonstrations the mean VOD on the mentor's path is below "
              "the mean VOD of the rarely demonstrated states beside it",
              vp.mean < vr.mean and significant(p_gap),
              {"vod_path": vp.mean, "vod_rare": vr.mean, "p": p_gap, "seeds": float(len(per))},
              measured=f"VOD on the path (> {RARE[1]} demonstrations) {vp.text('.3g')} vs "
              f"{vr.text('.3g')} on states demonstrated {RARE[0]}-{RARE[1]} times (p = "
              f"{p_gap:.2g}, {len(per)} seeds)",
              rule="per-seed gap > 0, one-sided t-test p < 0.05 over seeds (ours)"),
        Claim("fig3", "relevance is concentrated: the top 5 % of states hold far more than 5 % "
              "of it", share.mean > 0.15 and significant(p_excess),
              {"top5pct_share": share.mean, "even_share": even.mean, "support": support.mean,
               "p": p_excess},
              measured=f"the top 5 % of states hold **{share.text('.1%')}** of the relevance; "
              f"it is not 0 on {support.mean:.0f} of {per[0]['states']:.0f} states, and spread "
              f"evenly over those the top 5 % would hold {even.mean:.1%} (per-seed excess "
              f"over that p = {p_excess:.2g})",
              rule="mean share > 15 %, 3x the uniform 5 %, and above the share of relevance "
              "spread evenly over the states where it is not 0: per-seed excess > 0, "
              "one-sided t-test p < 0.05 over seeds (ours)"),
        Claim("fig3", "policy regret rises along the mentor's path, away from the observer's "
              "start", significant(p_rho) and rho.mean > 0,
              {"regret_rho": rho.mean, "p": p_rho},
              measured=f"Spearman ρ of the regret with the distance along the path "
              f"{rho.text('.2f')} (p = {p_rho:.2g})",
              rule="per-seed ρ > 0, one-sided t-test p < 0.05 over seeds (ours; the paper "
              "shows the map)"),
    ]  # fmt: skip
