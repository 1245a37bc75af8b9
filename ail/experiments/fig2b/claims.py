"""Fig. 2(b)'s claims: the paid observer beats the control and ends at the high reward."""

from __future__ import annotations

from ail.claims import (
    WELCH,
    Claim,
    interval,
    per_seed_final,
    per_seed_total,
    significant,
    welch_greater,
)
from ail.plot import LAST_GAMES, Results, end_state_shares, observer_of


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


def claims(res: Results) -> list[Claim]:
    obs = observer_of(res.games)
    final = per_seed_final(res, obs)
    paid, ctrl = final["side_payments"], final["control"]
    p = welch_greater(paid, ctrl)
    ip, ic = interval(paid), interval(ctrl)
    bought = interval(per_seed_total(res, obs, "accepted")["side_payments"])
    spent = interval(per_seed_total(res, obs, "paid")["side_payments"])
    out = [
        Claim("fig2b", "with side payments (payments subtracted) the observer's final cumulative "
              "net reward exceeds the control's", significant(p),
              {"side_payments": ip.mean, "side_payments_ci": ip.half, "control": ic.mean,
               "control_ci": ic.half, "p": p, "bought": bought.mean, "paid": spent.mean},
              measured=f"final cumulative net after {res.games[-1].game + 1} games, {ip.n} seeds: "
              f"**{ip.text('.1f')}** with side payments vs **{ic.text('.1f')}** control "
              f"(p = {p:.2g}); {bought.text('.2g')} demonstrations bought per seed, paid "
              f"{spent.text('.2f')}", rule=WELCH),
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
    played = res.games[-1].game + 1 if res.games else 0
    short = played < LAST_GAMES  # the claim is about the last 50 of a run: none in a shorter
    out.append(Claim("fig2b", "in the last 50 games the paid observer mostly ends at the high "
                     "reward, the control at the low one", high > 0.5 and low > 0.5 and not short,
                     {"paid_at_high": high, "control_at_low": low},
                     detail=f"the run has {played} games, fewer than the {LAST_GAMES} the claim "
                     "is about" if short else "",
                     measured=f"paid observer at the high terminal in **{high:.0%}** of the last "
                     f"50 games, control at the low one in **{low:.0%}**",
                     rule="both shares > 50 % (ours; the paper shows the end states)"))  # fmt: skip
    return out
