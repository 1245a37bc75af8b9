"""Fig. 2(c)'s claims: δ-sensitivity of policy-regret pricing."""

from __future__ import annotations

import math

from ail.claims import (
    WELCH,
    Claim,
    interval,
    per_seed_final,
    per_seed_total,
    significant,
    welch_greater,
)
from ail.plot import Results, observer_of, settings_of


def _delta(res: Results, cond: str) -> float:
    settings = settings_of(res, cond, observer_of(res.games))
    return math.nan if settings is None else settings.observer.delta


def claims(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    conds = sorted({r.condition for r in res.games}, key=lambda c: _delta(res, c))
    final = per_seed_final(res, obs)
    paid = per_seed_total(res, obs, "paid")
    accepted = per_seed_total(res, obs, "accepted")
    lo, mid, hi = conds[0], conds[len(conds) // 2], conds[-1]
    net = {c: interval(final[c]) for c in conds}
    pay = {c: interval(paid[c]) for c in conds}
    acc = {c: interval(accepted[c]) for c in conds}
    gain_hi = net[hi].mean + pay[hi].mean - net[lo].mean  # reward gained over buying nothing
    p = welch_greater(final[mid], final[hi])
    nums = {f"net[d={_delta(res, c):g}]": net[c].mean for c in conds}
    nums |= {f"paid[d={_delta(res, c):g}]": pay[c].mean for c in conds}
    table = "; ".join(
        f"δ = {_delta(res, c):g}: {acc[c].mean:.3g} accepted, paid {pay[c].mean:.3g}, "
        f"net {net[c].text('.3g')}"
        for c in conds
    )
    return [
        Claim("fig2c", "at the lowest δ no offer is accepted", max(accepted[lo]) == 0,
              {"accepted_lowest": acc[lo].mean, "delta": _delta(res, lo)},
              measured=f"δ = {_delta(res, lo):g}: {sum(accepted[lo]):.0f} offers accepted in "
              f"{acc[lo].n} seeds", rule="none in any seed (the paper: none bought)"),
        Claim("fig2c", "at the highest δ the payments exceed the gain, so its net is below the "
              "middle δ's", pay[hi].mean > gain_hi and significant(p),
              {**nums, "gain_highest": gain_hi, "p": p},
              measured=f"{table} (net at the middle δ above the highest's: p = {p:.2g})",
              rule=f"mean paid > mean gain, and {WELCH}"),
    ]  # fmt: skip
