"""Fig. 1(b)'s claims: the flags world's one-shot and iterated Prisoner's Dilemma."""

from __future__ import annotations

from ail.claims import Claim
from ail.plot import Results, final_cumulative, mean_net_per_game

PAYOFF_CONDITIONS = {
    "both_demonstrate": "R",
    "black_demonstrates": "S_T",
    "white_demonstrates": "T_S",
    "both_watch": "P",
}


def claims(res: Results) -> list[Claim]:
    out: list[Claim] = []
    per = mean_net_per_game(res.games)
    if set(PAYOFF_CONDITIONS) <= set(per):
        base = {a: per["both_watch"][a][0] for a in ("black", "white")}

        def pay(cond: str, agent: str) -> float:
            return per[cond][agent][0] - base[agent]

        # from black's side: T = watch while white demonstrates, S = demonstrate alone
        R = (pay("both_demonstrate", "black") + pay("both_demonstrate", "white")) / 2
        T = (pay("white_demonstrates", "black") + pay("black_demonstrates", "white")) / 2
        S = (pay("black_demonstrates", "black") + pay("white_demonstrates", "white")) / 2
        P = 0.0
        out.append(Claim("flags", "the one-shot payoffs form a Prisoner's Dilemma: T > R > P > S "
                         "and 2R > T + S", T > R > P > S and 2 * R > T + S,
                         {"T": T, "R": R, "P": P, "S": S}))  # fmt: skip
    if {"side_payments", "cheater_vs_grim"} <= set(per):
        final = final_cumulative(res.games, "black")
        honest, cheat = final["side_payments"][0], final["cheater_vs_grim"][0]
        out.append(Claim("flags", "iterated: an honest observer facing a grim-trigger mentor ends "
                         "ahead of an always-cheating one", honest > cheat,
                         {"honest": honest, "always_cheat": cheat}))  # fmt: skip
    return out
