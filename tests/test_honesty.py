"""Observer honesty strategies: scripted matches derived by hand, plus the shared harness."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from strategy_harness import (
    HonestyStrategyTests,
    Scripted,
    Situation,
    frozen,
    games,
    play_honesty,
    untested_strategies,
)

from mdp.registry import REGISTRY, UnknownNameError
from observer_agent.honesty import (
    CheatEvery,
    CheatWithProbability,
    Honest,
    PaymentContext,
    make,
)
from protocol.errors import InvalidValueError


def classifier(
    depth: float, stochastic: bool, cheats: bool, horizon: bool, value: bool
) -> dict[str, Any]:
    return {
        "memory_depth": depth,
        "stochastic": stochastic,
        "cheats": cheats,
        "uses_horizon": horizon,
        "uses_value": value,
    }


def values(*vs: float, price: float = 0.5) -> list[Situation]:
    """One game per value of the relationship, horizon unknown."""
    return [Situation(g, None, price, v) for g, v in enumerate(vs)]


# ------------------------------------------------------------------ one class each


class TestHonest(HonestyStrategyTests):
    name = "honest"
    expected_classifier = classifier(0, False, False, False, False)
    scripts = (
        Scripted(games(4), "PPPP"),
        Scripted([*values(0.0, -1.0), Situation(2, 3, 9.0, 0.0)], "PPP"),
    )


class TestAlwaysCheat(HonestyStrategyTests):
    name = "always_cheat"
    expected_classifier = classifier(0, False, True, False, False)
    scripts = (Scripted(games(4), "CCCC"), Scripted(values(5.0, 0.0), "CC"))


class TestCheatWithProbability(HonestyStrategyTests):
    """q = 0.5; seed 0 draws 0.637 0.270 0.041 0.017 0.813 0.913; cheat iff u < q."""

    name = "cheat_with_probability"
    expected_classifier = classifier(0, True, True, False, False)
    scripts = (Scripted(games(6), "PCCCPP", seed=0),)


class TestCheatWithProbabilityLow(HonestyStrategyTests):
    """q = 0.2; seed 1 draws .512 .950 .144 .949 .312 .423 .828 .409 .550 .028."""

    name = "cheat_with_probability"
    params = frozen(q=0.2)
    expected_classifier = classifier(0, True, True, False, False)
    scripts = (Scripted(games(10), "PPCPPPPPPC", seed=1),)


class TestCheatWithProbabilityZero(HonestyStrategyTests):
    name = "cheat_with_probability"
    params = frozen(q=0.0)
    expected_classifier = classifier(0, False, False, False, False)
    scripts = (Scripted(games(4), "PPPP"),)


class TestCheatWithProbabilityOne(HonestyStrategyTests):
    name = "cheat_with_probability"
    params = frozen(q=1.0)
    expected_classifier = classifier(0, False, True, False, False)
    scripts = (Scripted(games(4), "CCCC"),)


class TestCheatOnLastGame(HonestyStrategyTests):
    name = "cheat_on_last_game"
    expected_classifier = classifier(0, False, True, True, False)
    scripts = (
        Scripted(games(5, total=5), "PPPPC"),
        # an unknown horizon has no last game
        Scripted(games(3), "PPP"),
        # only the game index matters, not how many contracts came before
        Scripted([Situation(9, 10), Situation(3, 10)], "CP"),
    )


class TestCheatOnLastTwoGames(HonestyStrategyTests):
    name = "cheat_on_last_game"
    params = frozen(n=2)
    expected_classifier = classifier(0, False, True, True, False)
    scripts = (Scripted(games(5, total=5), "PPPCC"), Scripted(games(2), "PP"))


class TestCheatWhenVodLow(HonestyStrategyTests):
    """threshold = 0.1: cheat iff value < 0.1 (0.1 itself still pays)."""

    name = "cheat_when_vod_low"
    expected_classifier = classifier(0, False, True, False, True)
    scripts = (Scripted(values(1.0, 0.5, 0.1, 0.09, 0.0, 0.2), "PPPCCP"),)


class TestCheatWhenVodBelowHalf(HonestyStrategyTests):
    name = "cheat_when_vod_low"
    params = frozen(threshold=0.5)
    expected_classifier = classifier(0, False, True, False, True)
    scripts = (Scripted(values(1.0, 0.5, 0.49, 2.0, -0.3), "PPCPC"),)


class TestCheatEvery(HonestyStrategyTests):
    """k = 3: pay, pay, cheat, repeat."""

    name = "cheat_every"
    expected_classifier = classifier(2, False, True, False, False)
    scripts = (Scripted(games(7), "PPCPPCP"),)


class TestCheatEveryOther(HonestyStrategyTests):
    name = "cheat_every"
    params = frozen(k=2)
    expected_classifier = classifier(1, False, True, False, False)
    scripts = (Scripted(games(5), "PCPCP"),)


class TestCheatEveryTime(HonestyStrategyTests):
    name = "cheat_every"
    params = frozen(k=1)
    expected_classifier = classifier(0, False, True, False, False)
    scripts = (Scripted(games(3), "CCC"),)


def test_every_registered_honesty_strategy_has_a_test_class() -> None:
    assert untested_strategies("honesty", globals()) == set()


# ------------------------------------------------------------------ behaviour


def test_cheat_with_probability_cheats_at_rate_q() -> None:
    n, q = 4000, 0.3
    strategy, ctx = CheatWithProbability(q=q), PaymentContext(0, None, 1.0, 1.0)
    cheats = sum(not strategy.will_pay(ctx, np.random.default_rng(s)) for s in range(n))
    assert abs(cheats - n * q) < 4 * math.sqrt(n * q * (1 - q))


@pytest.mark.parametrize("seed", range(10))
def test_cheat_with_probability_draws_once_per_payment(seed: int) -> None:
    q = 0.35
    draws = np.random.default_rng(seed).random(15)
    assert play_honesty(CheatWithProbability(q=q), games(15), seed) == list(draws >= q)


def test_cheat_every_reads_its_own_history() -> None:
    rng = np.random.default_rng(0)
    strategy = CheatEvery(k=3)
    assert strategy.will_pay(PaymentContext(5, None, 1.0, 1.0, (True, False)), rng)
    assert not strategy.will_pay(PaymentContext(5, None, 1.0, 1.0, (False, True, True)), rng)


# ------------------------------------------------------------------ the context


@pytest.mark.parametrize(
    ("terms", "field"),
    [
        ({"game": -1}, "game"),
        ({"game": 1.0}, "game"),
        ({"game": 3, "total_games": 3}, "total_games"),
        ({"total_games": True}, "total_games"),
        ({"price": -0.1}, "price"),
        ({"price": math.nan}, "price"),
        ({"value": math.inf}, "value"),
        ({"value": "high"}, "value"),
        ({"history": "PPC"}, "history"),
        ({"history": 5}, "history"),
        ({"history": (True, 1)}, "history[1]"),
    ],
)
def test_payment_context_validation_names_the_field(terms: dict[str, Any], field: str) -> None:
    full: dict[str, Any] = {"game": 0, "total_games": None, "price": 1.0, "value": 0.5}
    full.update(terms)
    with pytest.raises(InvalidValueError) as info:
        PaymentContext(**full)
    assert (info.value.owner, info.value.field) == ("PaymentContext", field)


def test_payment_context_normalises() -> None:
    ctx = PaymentContext(np.int64(2), 5, 1, -0.5, [True, np.bool_(False)])  # type: ignore[arg-type]
    assert (type(ctx.game), type(ctx.price), ctx.history) == (int, float, (True, False))
    assert PaymentContext(4, 5, 0.0, 0.0).total_games == 5


# ------------------------------------------------------------------ the factory


def test_make_builds_registered_strategies() -> None:
    assert make("cheat_with_probability", q=0.2) == CheatWithProbability(q=0.2)
    assert make("honest") == Honest()
    assert REGISTRY.get("honesty", "cheat_every") is CheatEvery


@pytest.mark.parametrize(
    ("name", "params", "field", "expected"),
    [
        ("cheat_with_probability", {"q": -0.5}, "q", "a finite number >= 0.0 and <= 1.0"),
        ("cheat_with_probability", {"g": 0.5}, "g", "a parameter of cheat_with_probability (q)"),
        ("cheat_on_last_game", {"n": 0}, "n", "an int >= 1"),
        ("cheat_when_vod_low", {"threshold": math.nan}, "threshold", "a finite number"),
        ("cheat_every", {"k": "3"}, "k", "an int >= 1"),
        ("honest", {"q": 0.0}, "q", "no parameter (honest takes none)"),
    ],
)
def test_make_rejects_bad_parameters_precisely(
    name: str, params: dict[str, Any], field: str, expected: str
) -> None:
    with pytest.raises(InvalidValueError) as info:
        make(name, **params)
    err = info.value
    assert (err.owner, err.field, err.expected) == (name, field, expected)
    assert err.got is params[field]


def test_make_rejects_unknown_names_listing_the_known() -> None:
    with pytest.raises(UnknownNameError) as info:
        make("grim_trigger")  # a trust strategy, not an honesty one
    assert "honest" in info.value.known
