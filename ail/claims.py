"""The paper's claims, checked against a results folder: numbers, not pictures.

Each figure's claim (DESIGN.md §2, "Results the paper reports") becomes one or more
``Claim`` records computed from ``games.csv`` / ``metrics.csv`` / ``states.csv``: what
was measured (mean ± s.d. over seeds where it applies), whether the claim holds, and
how. The tests run these on shortened experiments; ``scripts/reproduce.py`` on the full
ones, printing every number for ``docs/RESULTS.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ail.plot import (
    Results,
    combined_final,
    end_state_shares,
    final_cumulative,
    load_results,
    mean_net_per_game,
    metric_by_demos,
    observer_of,
    run_totals,
    settings_of,
)

Number = float


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper, as measured here."""

    figure: str
    text: str
    holds: bool
    numbers: dict[str, Number] = field(default_factory=dict)
    detail: str = ""

    def line(self) -> str:
        mark = "holds" if self.holds else "DOES NOT HOLD"
        nums = ", ".join(f"{k}={v:.4g}" for k, v in self.numbers.items())
        tail = f" — {self.detail}" if self.detail else ""
        return f"[{self.figure}] {mark}: {self.text} ({nums}){tail}"


def _terminal_kind(res: Results, state: int | None) -> str:
    """'high' / 'low' for maze12's two terminals by reward, '' otherwise."""
    d = res.domain
    if d is None or state is None:
        return ""
    r, c = (int(x) for x in d.cells[state % d.n_cells])
    sym = d.grid[r][c]
    rewards = {
        s.symbol: s.reward for s in d.legend if s.kind == "terminal" and s.reward is not None
    }
    if sym not in rewards or len(rewards) < 2:
        return ""
    return "high" if rewards[sym] == max(rewards.values()) else "low"


def fig2b(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    final = final_cumulative(res.games, obs)
    (paid, paid_sd), (ctrl, ctrl_sd) = final["side_payments"], final["control"]
    gap = paid - ctrl
    out = [
        Claim("fig2b", "the paid observer's final cumulative net reward exceeds the control's "
              "by more than 2 s.d. of the control", gap > 2 * ctrl_sd,
              {"side_payments": paid, "side_payments_sd": paid_sd, "control": ctrl,
               "control_sd": ctrl_sd, "gap_in_control_sd": gap / ctrl_sd if ctrl_sd else math.inf}),
    ]  # fmt: skip
    shares = end_state_shares(res.games, obs)
    kinds: dict[str, dict[str, float]] = {}
    for cond, by_state in shares.items():
        for state, share in by_state.items():
            k = _terminal_kind(res, state) or "other"
            kinds.setdefault(cond, {}).setdefault(k, 0.0)
            kinds[cond][k] += share
    high = kinds.get("side_payments", {}).get("high", 0.0)
    low = kinds.get("control", {}).get("low", 0.0)
    out.append(Claim("fig2b", "in the last 50 games the paid observer mostly ends at the high "
                     "reward, the control at the low one", high > 0.5 and low > 0.5,
                     {"paid_at_high": high, "control_at_low": low}))  # fmt: skip
    return out


def _delta(res: Results, cond: str) -> float:
    settings = settings_of(res, cond, observer_of(res.games))
    return math.nan if settings is None else settings.observer.delta


def fig2c(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    conds = sorted({r.condition for r in res.games}, key=lambda c: _delta(res, c))
    final = final_cumulative(res.games, obs)
    paid = run_totals(res.games, obs, "paid")
    accepted = run_totals(res.games, obs, "accepted")
    lo, mid, hi = conds[0], conds[len(conds) // 2], conds[-1]
    gain_hi = final[hi][0] + paid[hi][0] - final[lo][0]  # reward gained over buying nothing
    nums = {f"net[d={_delta(res, c):g}]": final[c][0] for c in conds}
    nums |= {f"paid[d={_delta(res, c):g}]": paid[c][0] for c in conds}
    return [
        Claim("fig2c", "at the lowest δ no offer is accepted", accepted[lo][0] == 0,
              {"accepted_lowest": accepted[lo][0], "delta": _delta(res, lo)}),
        Claim("fig2c", "at the highest δ the payments exceed the gain, so its net is below the "
              "middle δ's", paid[hi][0] > gain_hi and final[hi][0] < final[mid][0],
              {**nums, "gain_highest": gain_hi}),
    ]  # fmt: skip


def fig2d(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    cond = res.games[0].condition
    xs, vod, _ = metric_by_demos(res.metrics, obs, "vod_exact", cond)
    _, regret, _ = metric_by_demos(res.metrics, obs, "regret", cond)
    at = {int(x): i for i, x in enumerate(xs)}
    v1, v20 = vod[at[1]], vod[at[20]] if 20 in at else math.nan
    start, peak = regret[0], float(np.nanmax(regret))
    end = regret[-1]
    ipeak = int(np.nanargmax(regret))
    return [
        Claim("fig2d", "Bayesian VOD after 20 demonstrations is below 10 % of its value after one",
              v20 < 0.1 * v1, {"vod_1": v1, "vod_20": v20, "ratio": v20 / v1}),
        Claim("fig2d", "policy regret rises before it decays", peak > start and end < peak
              and ipeak > 0, {"regret_start": start, "regret_peak": peak,
                              "peak_at_demos": float(xs[ipeak]), "regret_end": end}),
        Claim("fig2d", "policy regret starts near 0", abs(start) < 0.2 * peak,
              {"regret_start": start, "regret_peak": peak},
              "Eq. 3 at the first game is (μ0 - V_o(s))/(1 - δ): 0 with fig2d's prior mean "
              "ng_mu0 = 'observer'; with the paper's μ0 = 0 it is -V_o(s)/(1 - δ) > 0 "
              "(step costs)"),
    ]  # fmt: skip


def fig3(res: Results) -> list[Claim]:
    last = max(r.game for r in res.states)
    rows = [r for r in res.states if r.game == last]
    cells = {(r.row, r.col): r for r in rows if r.aux == 0}
    path = {k for k, r in cells.items() if r.values["demos"] > 0}
    frontier = {
        (r + dr, c + dc) for r, c in path for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
    } & set(cells) - path
    vod_path = float(np.mean([cells[k].values["vod"] for k in path]))
    vod_front = float(np.mean([cells[k].values["vod"] for k in frontier]))
    rel = np.sort([r.values["relevance"] for r in rows])[::-1]
    k = max(1, round(0.05 * rel.size))
    share = float(rel[:k].sum() / rel.sum()) if rel.sum() > 0 else 0.0
    return [
        Claim("fig3", f"after {last + 1} demonstrations the mean VOD on the mentor's path is "
              "below the mean VOD on the frontier beside it", vod_path < vod_front,
              {"vod_path": vod_path, "vod_frontier": vod_front, "path_states": len(path)}),
        Claim("fig3", "relevance is concentrated: the top 5 % of states hold far more than 5 % "
              "of it", share > 0.15, {"top5pct_share": share, "states": float(rel.size)}),
    ]  # fmt: skip


def fig4(res: Results) -> list[Claim]:
    with_p, without = (
        combined_final(res.games, "side_payments"),
        combined_final(res.games, "control"),
    )
    ratio = with_p[0] / without[0] if without[0] > 0 else math.inf
    return [
        Claim("fig4", "combined reward with side payments is at least 1.3x without (paper: ~1.56x)",
              without[0] > 0 and ratio >= 1.3,
              {"with": with_p[0], "with_sd": with_p[1], "without": without[0],
               "without_sd": without[1], "ratio": ratio}),
    ]  # fmt: skip


PAYOFF_CONDITIONS = {
    "both_demonstrate": "R",
    "black_demonstrates": "S_T",
    "white_demonstrates": "T_S",
    "both_watch": "P",
}


def flags(res: Results) -> list[Claim]:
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


CHECKS: dict[str, Callable[[Results], list[Claim]]] = {
    "fig2b": fig2b, "fig2c": fig2c, "fig2d": fig2d, "fig3": fig3, "fig4": fig4, "flags": flags,
}  # fmt: skip


def check(results_dir: Path) -> list[Claim]:
    """Every claim this results folder can speak to (by its experiment's name)."""
    res = load_results(results_dir)
    fn = CHECKS.get(res.name)
    return fn(res) if fn else []


def report(claims: Sequence[Claim]) -> str:
    return "\n".join(c.line() for c in claims)
