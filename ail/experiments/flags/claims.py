"""Fig. 1(b)'s claims: the flags world's one-shot and iterated Prisoner's Dilemma.

The one-shot payoffs are measured per seed (each seed plays every pairing): an agent's
mean net reward per game under a pairing, relative to both watching (P = 0), averaged
over black's and white's side of the symmetric matrix. The ordering T > R > P > S and
2R > T + S holds when each of its four inequalities holds across seeds (one-sided
t-tests on the per-seed differences): "S < P" must be told apart from noise, not read off
a mean.
"""

from __future__ import annotations

import numpy as np

from ail.claims import (
    ALPHA,
    WELCH,
    Claim,
    interval,
    one_sample_greater,
    per_seed_final,
    significant,
    welch_greater,
)
from ail.plot import Results, per_seed_series

PAYOFF_CONDITIONS = ("both_demonstrate", "black_demonstrates", "white_demonstrates", "both_watch")


def _net_per_game(res: Results, cond: str, agent: str) -> dict[int, float]:
    return {
        seed: float(np.nanmean(s))
        for seed, s in per_seed_series(res.games, cond, agent, "net").items()
    }


def payoffs(res: Results) -> dict[str, list[float]]:
    """T, R, S per seed (P = 0), from black's and white's side averaged."""
    per = {(c, a): _net_per_game(res, c, a) for c in PAYOFF_CONDITIONS for a in ("black", "white")}
    seeds = sorted(set.intersection(*(set(v) for v in per.values())))

    def pay(cond: str, agent: str, seed: int) -> float:
        return per[(cond, agent)][seed] - per[("both_watch", agent)][seed]

    # (black's condition, white's condition) for each payoff, from each one's own side
    sides = {"R": ("both_demonstrate", "both_demonstrate"),
             "T": ("white_demonstrates", "black_demonstrates"),
             "S": ("black_demonstrates", "white_demonstrates")}  # fmt: skip
    return {
        k: [(pay(b, "black", s) + pay(w, "white", s)) / 2 for s in seeds]
        for k, (b, w) in sides.items()
    }


def claims(res: Results) -> list[Claim]:
    out: list[Claim] = []
    conds = {r.condition for r in res.games}
    if set(PAYOFF_CONDITIONS) <= conds:
        pay = payoffs(res)
        T, R, S = (np.asarray(pay[k]) for k in ("T", "R", "S"))
        ps = {"p_T>R": one_sample_greater(list(T - R)), "p_R>P": one_sample_greater(list(R)),
              "p_P>S": one_sample_greater(list(-S)),
              "p_2R>T+S": one_sample_greater(list(2 * R - T - S))}  # fmt: skip
        it, ir, is_ = interval(list(T)), interval(list(R)), interval(list(S))
        weakest = max(ps, key=lambda k: ps[k])
        out.append(Claim("flags", "the one-shot payoffs form a Prisoner's Dilemma: T > R > P > S "
                         "and 2R > T + S", all(significant(p) for p in ps.values()),
                         {"T": it.mean, "R": ir.mean, "P": 0.0, "S": is_.mean, **ps},
                         measured=f"per game, relative to both watching (P = 0), {it.n} seeds: "
                         f"T = **{it.text('.3f')}**, R = **{ir.text('.3f')}**, S = "
                         f"**{is_.text('.3f')}**; weakest inequality {weakest[2:]} (p = "
                         f"{ps[weakest]:.2g})",
                         rule=f"each of the four inequalities one-sided t-test p < {ALPHA} over "
                         "seeds (ours; the paper states the ordering)"))  # fmt: skip
    if {"side_payments", "cheater_vs_grim"} <= conds:
        final = per_seed_final(res, "black")
        honest, cheat = final["side_payments"], final["cheater_vs_grim"]
        p = welch_greater(honest, cheat)
        ih, ic = interval(honest), interval(cheat)
        out.append(Claim("flags", "iterated: an honest observer facing a grim-trigger mentor ends "
                         "ahead of an always-cheating one", significant(p),
                         {"honest": ih.mean, "always_cheat": ic.mean, "p": p},
                         measured=f"black's final cumulative net after "
                         f"{max(r.game for r in res.games) + 1} games: honest **{ih.text('.1f')}**"
                         f" vs always cheating **{ic.text('.1f')}** (p = {p:.2g})",
                         rule=WELCH))  # fmt: skip
    return out
