"""Fig. 2(b)'s claims: the paid observer beats the control and ends at the high reward."""

from __future__ import annotations

import math

from ail.claims import Claim
from ail.plot import Results, end_state_shares, final_cumulative, observer_of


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
