"""Fig. 2(c)'s claims: δ-sensitivity of policy-regret pricing."""

from __future__ import annotations

import math

from ail.claims import Claim
from ail.plot import Results, final_cumulative, observer_of, run_totals, settings_of


def _delta(res: Results, cond: str) -> float:
    settings = settings_of(res, cond, observer_of(res.games))
    return math.nan if settings is None else settings.observer.delta


def claims(res: Results) -> list[Claim]:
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
