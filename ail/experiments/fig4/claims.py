"""Fig. 4's claims: side payments raise the machine shop's combined reward."""

from __future__ import annotations

import math

from ail.claims import Claim
from ail.plot import Results, combined_final


def claims(res: Results) -> list[Claim]:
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
