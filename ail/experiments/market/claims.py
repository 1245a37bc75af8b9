"""The market's claims (issue 10's acceptance): asking every mentor beats asking only the
best one and paying nobody; the mentor whose expertise is worth most earns most.

Everything is read from the results: the observers and mentors are the agents of those
kinds, "the best mentor" is the one the ``ask_best`` condition restricts its observers
to (``observer.ask_only``), so an experiment of the same shape on another map is judged
the same way. A seed's score of a condition is its observers' combined cumulative net
reward after the last game (side payments included), as Fig. 4 scores the machine shop.
"""

from __future__ import annotations

import math

import numpy as np

from ail.claims import WELCH, Claim, interval, one_sample_greater, significant, welch_greater
from ail.plot import Results, settings_of

ALL, BEST, NONE = "ask_all", "ask_best", "pay_none"
FROM_PAPER = False  # issue 10's claims: the paper proposes a market only as future work


def _of_kind(res: Results, kind: str) -> list[str]:
    return sorted({r.agent for r in res.games if str(r.kind) == kind})


def _totals(res: Results, condition: str, column: str) -> dict[str, dict[int, float]]:
    """Per agent and seed, the sum of ``column`` over the condition's games."""
    out: dict[str, dict[int, float]] = {}
    for r in res.games:
        if r.condition == condition:
            seeds = out.setdefault(r.agent, {})
            seeds[r.seed] = seeds.get(r.seed, 0.0) + float(getattr(r, column))
    return out


def _combined(res: Results, condition: str, agents: list[str], column: str) -> list[float]:
    """Per seed, the agents' summed ``column`` over every game (one value per seed)."""
    totals = _totals(res, condition, column)
    seeds = sorted({s for a in agents for s in totals.get(a, {})})
    return [sum(totals.get(a, {}).get(s, 0.0) for a in agents) for s in seeds]


def best_mentor(res: Results, observers: list[str]) -> str:
    """The one mentor ``ask_best``'s observers may ask ("" when the folder cannot say)."""
    for o in observers:
        cfg = settings_of(res, BEST, o)
        if cfg is not None and len(cfg.observer.ask_only) == 1:
            return cfg.observer.ask_only[0]
    return ""


def claims(res: Results) -> list[Claim]:
    observers, mentors = _of_kind(res, "observer"), _of_kind(res, "mentor")
    net = {c: _combined(res, c, observers, "net") for c in (ALL, BEST, NONE)}
    env = {c: _combined(res, c, observers, "env_return") for c in (ALL, NONE)}
    iv = {c: interval(v) for c, v in net.items()}
    p_best, p_none = welch_greater(net[ALL], net[BEST]), welch_greater(net[ALL], net[NONE])
    p_env = welch_greater(env[ALL], env[NONE])
    who = ", ".join(observers)
    table = "; ".join(f"{c} **{iv[c].text('.0f')}**" for c in (ALL, BEST, NONE))
    out = [
        Claim("market", "an observer that may ask every mentor ends ahead of one that may ask "
              "only the best mentor", significant(p_best),
              {"ask_all": iv[ALL].mean, "ask_best": iv[BEST].mean, "p": p_best},
              measured=f"observers' ({who}) combined final net: {table} ({iv[ALL].n} seeds); "
              f"p = {p_best:.2g}", rule=WELCH),
        Claim("market", "... and ahead of one that pays nobody", significant(p_none),
              {"ask_all": iv[ALL].mean, "pay_none": iv[NONE].mean, "p": p_none},
              measured=f"{ALL} {iv[ALL].text('.0f')} vs {NONE} {iv[NONE].text('.0f')}; "
              f"p = {p_none:.2g}", rule=WELCH),
        Claim("market", "what the payments buy: the observers' environment return (before "
              "payments) is higher when they may ask every mentor than when they pay nobody",
              significant(p_env),
              {"ask_all": interval(env[ALL]).mean, "pay_none": interval(env[NONE]).mean,
               "p": p_env},
              measured=f"combined env. return {interval(env[ALL]).text('.0f')} vs "
              f"{interval(env[NONE]).text('.0f')}; p = {p_env:.2g}",
              rule=f"{WELCH}; a claim of ours, beside the issue's: it tells learning that "
              "fails from pricing that overpays"),
    ]  # fmt: skip
    best = best_mentor(res, observers)
    others = [m for m in mentors if m != best]
    if not best or best not in mentors or not others:
        return [
            *out,
            Claim(
                "market",
                "the mentor whose expertise is worth most earns most",
                False,
                detail="no single ask_best mentor in this folder",
            ),
        ]
    received = _totals(res, ALL, "received")
    earned = {m: received.get(m, {}) for m in mentors}
    seeds = sorted(earned[best])
    # np.max, not max: a NaN anywhere makes the margin NaN (max kept or dropped one by
    # its position, and a claim passed on a NaN: a researcher's review)
    margin = [earned[best][s] - float(np.max([earned[m].get(s, 0.0) for m in others]))
              for s in seeds]  # fmt: skip
    p = one_sample_greater(margin)
    means = {m: float(np.mean(list(e.values()))) if e else math.nan for m, e in earned.items()}
    ranked = ", ".join(f"{m} {means[m]:.0f}" for m in sorted(means, key=lambda m: -means[m]))
    out.append(
        Claim(
            "market",
            "the mentor whose expertise is worth most earns most",
            significant(p),
            {**{f"earned[{m}]": v for m, v in means.items()}, "p": p},
            measured=f"side payments received under {ALL}, mean per seed: {ranked}; "
            f"{best} minus the best other, per seed: {interval(margin).text('.0f')}, "
            f"p = {p:.2g}",
            rule=f"{best} (the ask_best mentor) earns more than every other "
            f"mentor: Student's one-sample t-test of the per-seed margin > 0, one-sided "
            f"p < 0.05 (ours)",
        )
    )
    return out
