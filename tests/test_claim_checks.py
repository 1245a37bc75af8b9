"""Every claim check, fed results built by hand: it holds where the claim is true and
fails where it is false (issue 12.2: a check that cannot fail proves nothing).

The results are synthetic rows (``GameRow``, ``MetricRow``, ``StateRow``) with known
means and spreads, so what each check must say follows from the construction, not from
the code under test.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pytest

from ail.claims import Claim, claims_of, interval, welch_greater
from ail.config import load_experiment
from ail.plot import MetricRow, Results, StateRow
from ail.results import GameRow
from mdp.domain import Domain, load_domain
from protocol.messages import Kind

SEEDS = range(1, 9)


def row(condition: str, seed: int, game: int, agent: str, *, net: float, cum: float,
        kind: Kind = Kind.OBSERVER, accepted: int = 0, paid: float = 0.0,
        end_state: int = 0, terminal: bool = True) -> GameRow:  # fmt: skip
    return GameRow(
        condition=condition, seed=seed, game=game, agent=agent, kind=kind, role=agent,
        steps=10, env_return=net + paid, paid=paid, received=0.0, net=net, offers=accepted,
        accepted=accepted, honored=accepted, cheated=0, demonstrated=accepted,
        start_state=0, end_state=end_state, terminal=terminal, noops=0, cum_net=cum,
        balance=1000.0 + cum,
    )  # fmt: skip


Fn = Callable[[int, int], object]


def series(condition: str, agent: str, per_game: Callable[[int, int], float], games: int,
           kind: Kind = Kind.OBSERVER, **kw: Fn) -> list[GameRow]:  # fmt: skip
    """Rows for every seed: net = per_game(seed, game), running sums, other columns by kw."""
    out = []
    for s in SEEDS:
        cum = 0.0
        for g in range(games):
            net = per_game(s, g)
            cum += net
            extra = {k: f(s, g) for k, f in kw.items()}
            out.append(row(condition, s, g, agent, net=net, cum=cum, kind=kind, **extra))  # type: ignore[arg-type]
    return out


def results(name: str, games: Iterable[GameRow], *, metrics: Iterable[MetricRow] = (),
            states: Iterable[StateRow] = (), domain: Domain | None = None) -> Results:  # fmt: skip
    return Results(
        path=Path("/nonexistent"), name=name, config={}, games=tuple(games),
        experiment=load_experiment(name), metrics=tuple(metrics), states=tuple(states),
        domain=domain,
    )  # fmt: skip


def by_text(claims: list[Claim], start: str) -> Claim:
    (c,) = [c for c in claims if c.text.startswith(start)]
    return c


def noise(seed: int, game: int) -> float:
    """A deterministic, zero-mean wobble per (seed, game)."""
    return float(np.sin(7.3 * seed + 1.1 * game)) * 0.05


# -- the statistics themselves, against hand values ------------------------------------


def test_interval_and_welch_against_hand_values() -> None:
    iv = interval([1.0, 2.0, 3.0])  # mean 2, s.d. 1, t(0.975, 2) = 4.302653
    assert iv.mean == 2.0 and iv.half == pytest.approx(4.302653 / 3**0.5, rel=1e-6)
    # Welch: a = (1, 2, 3), b = (0, 0.5, 1): t = 1.5 / sqrt(1/3 + 0.25/3) = 2.3238, df = 2.94
    assert welch_greater([1, 2, 3], [0, 0.5, 1]) == pytest.approx(0.0522, abs=5e-4)
    assert welch_greater([0, 0.5, 1], [1, 2, 3]) == pytest.approx(1 - 0.0522, abs=5e-4)


# -- fig2b ---------------------------------------------------------------------------


def _terminals(d: Domain) -> dict[str, int]:
    """'high'/'low' -> the observer state of maze12's two terminal cells."""
    rewards = {s.symbol: s.reward for s in d.legend if s.kind == "terminal" and s.reward}
    hi, lo = max(rewards, key=lambda k: rewards[k]), min(rewards, key=lambda k: rewards[k])
    out = {}
    for key, sym in (("high", hi), ("low", lo)):
        (r, c) = next((r, c) for r, line in enumerate(d.grid) for c, ch in enumerate(line)
                      if ch == sym)  # fmt: skip
        out[key] = d.state_of("observer", (r, c))
    return out


# truth -> (the paid observer's end, the control's end)
ENDS = {"ends_swapped": ("low", "high"), "paid_ends_low": ("low", "low"),
        "control_ends_high": ("high", "high")}  # fmt: skip


@pytest.mark.parametrize("truth", ["true", "paid_no_better", *ENDS])
def test_fig2b_checks(truth: str) -> None:
    d = load_domain("maze12")
    t = _terminals(d)
    paid_gain = 0.0 if truth == "paid_no_better" else 0.3
    paid_end, ctrl_end = (t[k] for k in ENDS.get(truth, ("high", "low")))
    games = series("side_payments", "observer", lambda s, g: -0.02 + paid_gain + noise(s, g), 100,
                   end_state=lambda s, g: paid_end)  # fmt: skip
    games += series("control", "observer", lambda s, g: -0.02 + noise(s + 50, g), 100,
                    end_state=lambda s, g: ctrl_end)  # fmt: skip
    cs = claims_of(results("fig2b", games, domain=d))
    beats, ends = by_text(cs, "with side payments"), by_text(cs, "in the last 50 games")
    assert beats.holds == (truth != "paid_no_better"), beats.line()
    assert ends.holds == (truth not in ENDS), ends.line()


def test_fig2b_end_states_need_the_50_games_they_are_about() -> None:
    """30 games cannot show where the last 50 end (a new user's ``ail claims`` said it
    held on 30): the claim does not hold, and says why."""
    d = load_domain("maze12")
    t = _terminals(d)
    games = series("side_payments", "observer", lambda s, g: 0.3 + noise(s, g), 30,
                   end_state=lambda s, g: t["high"])  # fmt: skip
    games += series("control", "observer", lambda s, g: noise(s + 50, g), 30,
                    end_state=lambda s, g: t["low"])  # fmt: skip
    ends = by_text(claims_of(results("fig2b", games, domain=d)), "in the last 50 games")
    assert not ends.holds and "the run has 30 games" in ends.detail


# -- fig2c ---------------------------------------------------------------------------


# truth -> per condition (price paid per game, reward it buys per game); the middle δ of
# four is 0.9 (the check takes conds[len // 2])
FIG2C = {
    "true": {"delta_0.9": (0.1, 0.0), "delta_0.99": (2.0, 0.0)},
    "low_delta_buys": {"delta_0.1": (0.1, 0.0), "delta_0.9": (0.1, 0.0),
                       "delta_0.99": (2.0, 0.0)},
    "high_delta_pays_off": {"delta_0.9": (0.1, 0.0)},  # 0.99 buys nothing: both conjuncts fail
    # it gains more than it pays (above buying nothing) though below the middle δ's net
    "high_delta_gains_more": {"delta_0.9": (0.1, 1.0), "delta_0.99": (2.0, 2.5)},
    # it pays more than it gains, but the middle δ pays more still: not below the middle's
    "middle_pays_more": {"delta_0.9": (3.0, 0.0), "delta_0.99": (2.0, 0.0)},
}  # fmt: skip


@pytest.mark.parametrize("truth", list(FIG2C))
def test_fig2c_checks(truth: str) -> None:
    games: list[GameRow] = []
    for cond in ("delta_0.1", "delta_0.5", "delta_0.9", "delta_0.99"):
        pay, gain = FIG2C[truth].get(cond, (0.0, 0.0))
        bought = 1 if pay > 0 else 0
        games += series(cond, "observer",
                        lambda s, g, p=pay, r=gain: -0.05 - p + r + noise(s, g), 50,
                        accepted=lambda s, g, b=bought: b, paid=lambda s, g, p=pay: p)  # fmt: skip
    cs = claims_of(results("fig2c", games))
    assert by_text(cs, "at the lowest").holds == (truth != "low_delta_buys")
    assert by_text(cs, "at the highest").holds == (truth in ("true", "low_delta_buys"))


# -- fig2d ---------------------------------------------------------------------------


def _fig2d_metrics(vod: Callable[[int], float], regret: Callable[[int], float]) -> list[MetricRow]:
    out = []
    for s in SEEDS:
        for g in range(30):  # one demonstration per game: n = g
            wob = noise(s, g)
            for metric, value in (("demos_at_start", float(g)), ("vod_exact", vod(g) * (1 + wob)),
                                  ("regret", regret(g) + wob)):  # fmt: skip
                out.append(MetricRow("demonstrations", s, g, "observer", metric, value))
    return out


@pytest.mark.parametrize(
    "truth", ["true", "vod_slow", "regret_only_falls", "regret_starts_high", "regret_flat"]
)
def test_fig2d_checks(truth: str) -> None:
    def vod(n: int) -> float:
        return 10 / (1 + 0.02 * n) if truth == "vod_slow" else 10 / (1 + n) ** 2

    def regret(n: int) -> float:
        if truth == "regret_only_falls":
            return 10 * np.exp(-n / 5)
        if truth == "regret_flat":  # no trend at all: the wobble's own peak must not pass
            return 5.0
        base = 8.0 if truth == "regret_starts_high" else 0.0
        return base + 10 * n / 4 if n <= 4 else base + 10 * np.exp(-(n - 4) / 6)

    games = series("demonstrations", "observer", lambda s, g: 0.0, 30)
    cs = claims_of(results("fig2d", games, metrics=_fig2d_metrics(vod, regret)))
    assert by_text(cs, "Bayesian VOD after 20").holds == (truth != "vod_slow")
    assert by_text(cs, "policy regret rises").holds == (
        truth not in ("regret_only_falls", "regret_flat")
    )
    assert by_text(cs, "policy regret starts near 0").holds == (
        truth not in ("regret_starts_high", "regret_only_falls", "regret_flat")
    )


def test_fig2d_leaves_out_a_demonstration_count_that_is_no_number() -> None:
    """An agent's ``demos_at_start`` of inf raised OverflowError in the claim (as in
    ``ail plot``, a code review); that game is no point on the curve, and the claims stand."""
    import dataclasses

    metrics = _fig2d_metrics(lambda n: 10 / (1 + n) ** 2, lambda n: 0.0)
    metrics = [dataclasses.replace(m, value=math.inf)
               if (m.seed, m.game, m.metric) == (1, 5, "demos_at_start") else m
               for m in metrics]  # fmt: skip
    games = series("demonstrations", "observer", lambda s, g: 0.0, 30)
    cs = claims_of(results("fig2d", games, metrics=metrics))
    assert by_text(cs, "Bayesian VOD after 20").holds


# -- fig3 ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "truth", ["true", "no_frontier_effect", "relevance_flat", "relevance_flat_on_support",
              "regret_falls"]
)  # fmt: skip
def test_fig3_checks(truth: str) -> None:
    d = load_domain("maze16")
    start_state = int(d.starts("observer")[0][0])
    r0, c0 = (int(x) for x in d.cells[start_state % d.n_cells])
    rows, cols = d.shape
    states = []
    for s in SEEDS:
        # a path along the start's row (10 demonstrations each), one rarely seen row above
        for r in range(rows):
            for c in range(cols):
                on_path = r == r0 and c >= c0
                rare = r == r0 - 1 and c >= c0
                demos = 10.0 if on_path else 2.0 if rare else 0.0
                vod = 1.0 if on_path else 5.0 if rare else 9.0
                if truth == "no_frontier_effect" and rare:
                    vod = 1.0 + noise(s, c)
                dist = c - c0
                regret = (
                    (dist if truth != "regret_falls" else -dist) + noise(s, c) if on_path else 0.0
                )
                relevance = (
                    (100.0 if on_path and dist < 3 else 0.1) if truth != "relevance_flat" else 1.0
                )
                if truth == "relevance_flat_on_support":  # 1 on the path and the row above,
                    relevance = 1.0 if on_path or rare else 0.0  # 0 elsewhere: top 5 % > 15 %
                states.append(StateRow("demonstrations", s, 19, "observer", r, c, 0,
                                       {"demos": demos, "vod": vod, "regret": regret,
                                        "relevance": relevance}))  # fmt: skip
    games = series("demonstrations", "observer", lambda s, g: 0.0, 20)
    cs = claims_of(results("fig3", games, states=states, domain=d))
    assert by_text(cs, "after 20 demonstrations").holds == (truth != "no_frontier_effect")
    concentrated = by_text(cs, "relevance is concentrated")
    assert concentrated.holds == (truth not in ("relevance_flat", "relevance_flat_on_support"))
    if truth == "relevance_flat_on_support":  # what the old rule (share > 15 %) let pass
        assert concentrated.numbers["top5pct_share"] > 0.15
    assert by_text(cs, "policy regret rises along").holds == (truth != "regret_falls")


# -- fig4 ----------------------------------------------------------------------------


@pytest.mark.parametrize("ratio", [1.0, 1.56, 2.2])
def test_fig4_checks(ratio: float) -> None:
    games: list[GameRow] = []
    for cond, scale in (("side_payments", ratio), ("control", 1.0)):
        for agent in ("alpha", "beta"):
            games += series(cond, agent, lambda s, g, k=scale: k * (1.0 + noise(s, g)), 100,
                            kind=Kind.BOTH)  # fmt: skip
    cs = claims_of(results("fig4", games))
    assert by_text(cs, "side payments raise").holds == (ratio > 1.0)
    assert by_text(cs, "by about the paper's ratio").holds == (ratio == 1.56)


# -- flags ---------------------------------------------------------------------------

PD = {"T": 0.25, "R": 0.2, "S": -0.05}


# each payoff matrix breaks exactly one of the four inequalities (P = 0 throughout):
# T = R, R = P, S = P, and 2R < T + S with T > R > P > S kept
BROKEN = {"T_equals_R": dict(PD, T=0.2), "R_is_zero": dict(PD, R=0.0),
          "S_is_zero": dict(PD, S=0.0),
          "2R_below_T_plus_S": {"T": 0.35, "R": 0.1, "S": -0.1}}  # fmt: skip


@pytest.mark.parametrize("truth", ["true", *BROKEN, "honest_behind"])
def test_flags_checks(truth: str) -> None:
    pay = BROKEN.get(truth, PD)
    base = -0.3
    net = {  # (condition) -> (black's, white's) mean net per game
        "both_watch": (base, base),
        "both_demonstrate": (base + pay["R"], base + pay["R"]),
        "black_demonstrates": (base + pay["S"], base + pay["T"]),
        "white_demonstrates": (base + pay["T"], base + pay["S"]),
        "side_payments": (-0.1, -0.1),
        "cheater_vs_grim": (0.0 if truth == "honest_behind" else -0.25, -0.2),
    }
    games: list[GameRow] = []
    for cond, (b, w) in net.items():
        games += series(cond, "black", lambda s, g, m=b: m + noise(s, g), 60, kind=Kind.BOTH)
        games += series(cond, "white", lambda s, g, m=w: m + noise(s + 9, g), 60, kind=Kind.BOTH)
    cs = claims_of(results("flags", games))
    assert by_text(cs, "the one-shot payoffs").holds == (truth not in BROKEN)
    assert by_text(cs, "iterated").holds == (truth != "honest_behind")


# -- market --------------------------------------------------------------------------

# truth -> per-game net of ask_all, ask_best, pay_none; ask_all's payment; m1's, m2's income
MARKET = {
    "true": (1.0, 0.5, 0.2, 0.5, 0.4, 0.3),
    "best_ahead": (1.0, 1.2, 0.2, 0.5, 0.4, 0.3),
    "none_ahead": (1.0, 0.5, 1.2, 0.5, 0.4, 0.3),
    "learning_fails": (-0.3, -0.6, 0.2, 0.5, 0.4, 0.3),
    "m2_earns_most": (1.0, 0.5, 0.2, 0.5, 0.4, 0.5),
}


@pytest.mark.parametrize("truth", list(MARKET))
def test_market_checks(truth: str) -> None:
    import msgspec

    all_, best, none, paid, m1, m2 = MARKET[truth]
    games: list[GameRow] = []
    for cond, net, pay in (
        ("ask_all", all_, paid),
        ("ask_best", best, 0.2),
        ("pay_none", none, 0.0),
    ):
        for o in ("o1", "o2"):
            games += series(cond, o, lambda s, g, m=net: m + noise(s, g), 50,
                            paid=lambda s, g, p=pay: p)  # fmt: skip
        for m, income in (("m1", m1), ("m2", m2), ("m3", 0.2), ("m4", 0.1)):
            rows = series(cond, m, lambda s, g: 0.1, 50, kind=Kind.MENTOR)
            games += [msgspec.structs.replace(r, received=income + noise(r.seed, r.game))
                      for r in rows]  # fmt: skip
    cs = claims_of(results("market", games))
    # what each check must say, from the construction (noise is zero-mean, ±0.05)
    assert by_text(cs, "an observer that may ask every").holds == (all_ > best)
    assert by_text(cs, "... and ahead of one that pays").holds == (all_ > none)
    assert by_text(cs, "what the payments buy").holds == (all_ + paid > none)
    assert by_text(cs, "the mentor whose expertise").holds == (m1 > m2)


@pytest.mark.parametrize("who", ["m2", "m3"])
def test_a_nan_in_the_data_fails_a_claim_wherever_it_is(who: str) -> None:
    """One NaN in another mentor's earnings: the claim held or failed by where the NaN
    stood (Python's max keeps or drops it by its position; a researcher's review); and
    a NaN among the seeds of an interval is no interval, not one seed fewer."""
    import math

    import msgspec

    games: list[GameRow] = []
    for cond in ("ask_all", "ask_best", "pay_none"):
        for o in ("o1", "o2"):
            games += series(cond, o, lambda s, g: 1.0 + noise(s, g), 20)
        for m, income in (("m1", 0.5), ("m2", 0.3), ("m3", 0.2), ("m4", 0.1)):
            rows = series(cond, m, lambda s, g: 0.1, 20, kind=Kind.MENTOR)
            games += [msgspec.structs.replace(
                r, received=math.nan if (m, cond, r.seed, r.game) == (who, "ask_all", 1, 0)
                else income + noise(r.seed, r.game)) for r in rows]  # fmt: skip
    assert not by_text(claims_of(results("market", games)), "the mentor whose expertise").holds
    assert math.isnan(interval([1.0, math.nan, 3.0]).mean)
    assert math.isnan(interval([1.0, math.inf, 3.0]).mean)


def test_the_generated_domains_claim_needs_a_sign_test_not_a_majority() -> None:
    """11 of 20 is a majority and no evidence of "most" (P(X >= 11) = 431910 / 2^20 for a
    fair coin); 15 of 20 is (21700 / 2^20). The exact tails by hand, with math.comb."""
    from math import comb

    from ail.claims import generated_verdict

    def tail(k: int, n: int) -> float:
        return sum(comb(n, i) for i in range(k, n + 1)) / 2**n

    assert tail(11, 20) == 431910 / 2**20 and tail(15, 20) == 21700 / 2**20
    for wins, holds in ((11, False), (14, False), (15, True), (20, True), (10, False)):
        verdict, p = generated_verdict(wins, 20)
        assert verdict is holds and p == pytest.approx(tail(wins, 20), rel=1e-9)
