"""Fig. 3's claims: the frontier effect of VOD and concentrated relevance."""

from __future__ import annotations

import numpy as np

from ail.claims import Claim
from ail.plot import Results


def claims(res: Results) -> list[Claim]:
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
