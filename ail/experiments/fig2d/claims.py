"""Fig. 2(d)'s claims: Bayesian VOD drops with demonstrations; regret rises, then decays."""

from __future__ import annotations

import math

import numpy as np

from ail.claims import Claim
from ail.plot import Results, metric_by_demos, observer_of


def claims(res: Results) -> list[Claim]:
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
