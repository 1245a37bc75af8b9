"""Fig. 2(d)'s claims: Bayesian VOD drops with demonstrations; regret rises, then decays.

Every series is taken per seed against the number of demonstrations seen from the start
state (the estimate after exactly n of them); the trend test fits, per seed, a least-
squares slope of the regret on n before and after the peak of the mean curve and asks
that the slopes be positive, then negative, across seeds (one-sided t-tests).
"""

from __future__ import annotations

import math

import numpy as np

from ail.claims import Claim, interval, one_sample_greater, significant
from ail.plot import Results, by_demos, observer_of


def _slope(xs: list[int], ys: list[float]) -> float:
    if len(xs) < 2:
        return math.nan
    return float(np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)[0])


def claims(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    cond = res.games[0].condition
    vod = by_demos(res.metrics, obs, "vod_exact", cond)[0]
    regret = by_demos(res.metrics, obs, "regret", cond)[0]
    v1 = interval([d[1] for d in vod.values() if 1 in d])
    v20 = interval([d[20] for d in vod.values() if 20 in d])
    ratio = v20.mean / v1.mean if v1.mean else math.nan
    xs = sorted({x for d in regret.values() for x in d})
    mean = [float(np.mean([d[x] for d in regret.values() if x in d])) for x in xs]
    ipeak = int(np.argmax(mean))
    peak_x = xs[ipeak]
    rise = [_slope([x for x in d if x <= peak_x], [d[x] for x in d if x <= peak_x])
            for d in regret.values()]  # fmt: skip
    decay = [-_slope([x for x in d if x >= peak_x], [d[x] for x in d if x >= peak_x])
             for d in regret.values()]  # fmt: skip
    p_rise = one_sample_greater([s for s in rise if math.isfinite(s)])
    p_decay = one_sample_greater([s for s in decay if math.isfinite(s)])
    start = interval([d[xs[0]] for d in regret.values() if xs[0] in d])
    end = interval([d[xs[-1]] for d in regret.values() if xs[-1] in d])
    peak = mean[ipeak]
    return [
        Claim("fig2d", "Bayesian VOD after 20 demonstrations is below 10 % of its value after one",
              v20.mean < 0.1 * v1.mean, {"vod_1": v1.mean, "vod_20": v20.mean, "ratio": ratio},
              measured=f"VOD after 1 demonstration {v1.text('.3g')}, after 20: {v20.text('.3g')} "
              f"(**{ratio:.1%}**)", rule="ratio < 10 % (ours; the paper: 'drops off quickly')"),
        Claim("fig2d", "policy regret rises before it decays", ipeak > 0 and significant(p_rise)
              and significant(p_decay),
              {"regret_start": start.mean, "regret_peak": peak, "peak_at_demos": float(peak_x),
               "regret_end": end.mean, "p_rise": p_rise, "p_decay": p_decay},
              measured=f"regret {start.text('.3g')} at {xs[0]} demonstrations, peak {peak:.3g} "
              f"at {peak_x}, {end.text('.3g')} at {xs[-1]}; per-seed slopes before the peak "
              f"> 0 (p = {p_rise:.2g}), after it < 0 (p = {p_decay:.2g})",
              rule="both slopes one-sided t-test p < 0.05 over seeds (ours)"),
        Claim("fig2d", "policy regret starts near 0", abs(start.mean) < 0.2 * peak,
              {"regret_start": start.mean, "regret_peak": peak},
              "Eq. 3 at the first game is (μ0 - V_o(s))/(1 - δ): with the paper's μ0 = 0 it "
              "is -V_o(s)/(1 - δ), > 0 wherever steps cost (the naive observer's value is "
              "negative); 0 by construction under ng_mu0 = 'observer'",
              measured=f"regret at the first game {start.text('.3g')}, peak {peak:.3g}",
              rule="|start| < 20 % of the peak (ours; the paper: 'near 0')"),
    ]  # fmt: skip
