"""Mentor trust strategies: scripted matches derived by hand, plus the shared harness."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from strategy_harness import (
    TRUST_SCRIPT,
    Scripted,
    TrustStrategyTests,
    frozen,
    play_trust,
    untested_strategies,
)

from mdp.registry import REGISTRY, UnknownNameError
from mentor_agent.trust import (
    ForgivingTitForTat,
    GrimTrigger,
    TitForTat,
    TrustBook,
    make,
    move_of,
)
from protocol.errors import InvalidValueError, LocalProtocolError
from protocol.negotiation import State

H, C, R = State.HONORED, State.CHEATED, State.REJECTED


def classifier(depth: float, stochastic: bool, retaliates: bool, forgives: bool) -> dict[str, Any]:
    return {
        "memory_depth": depth,
        "stochastic": stochastic,
        "retaliates": retaliates,
        "forgives": forgives,
    }


# ------------------------------------------------------------------ one class each


class TestAlwaysTrust(TrustStrategyTests):
    name = "always_trust"
    expected_classifier = classifier(0, False, False, True)
    scripts = (Scripted("CCCC", "TTTT"), Scripted("HCEJT", "TTTTT"))


class TestGrimTrigger(TrustStrategyTests):
    name = "grim_trigger"
    expected_classifier = classifier(math.inf, False, True, False)
    scripts = (
        Scripted("HHC", "TTTRRRR"),
        # expired / rejected / timed-out contracts are neither cooperation nor defection
        Scripted("EJTC", "TTTTRR"),
        Scripted("HHHHH", "TTTTT"),
    )


class TestTitForTat(TrustStrategyTests):
    name = "tit_for_tat"
    expected_classifier = classifier(1, False, True, True)
    scripts = (
        # trust -> cheated, refuse once, trust -> cheated, refuse once
        Scripted("CC", "TRTR"),
        Scripted("CHC", "TRTTR"),
        # an expired contract after the refusal leaves the refusal as the last mark
        Scripted("CEH", "TRTT"),
        Scripted("EC", "TTR"),
    )


class TestSuspiciousTitForTat(TrustStrategyTests):
    name = "suspicious_tit_for_tat"
    expected_classifier = classifier(1, False, True, True)
    scripts = (
        # a stranger is refused once, then tit-for-tat
        Scripted("HC", "RTTR"),
        # an expired contract does not make the observer a stranger again
        Scripted("EE", "RTT"),
    )


class TestTitForTwoTats(TrustStrategyTests):
    name = "tit_for_two_tats"
    expected_classifier = classifier(2, False, True, True)
    scripts = (
        # C C -> refuse; the refusal breaks the run, so two more cheats are needed
        Scripted("CCCC", "TTRTTR"),
        Scripted("CHCH", "TTTT"),
        # an expired contract between two cheats leaves them consecutive
        Scripted("CEC", "TTTR"),
    )


class TestForgivingTitForTat(TrustStrategyTests):
    """g = 0.1. Seed 2 draws 0.262, 0.298, 0.814, 0.092, 0.600, ...: one per offer after C."""

    name = "forgiving_tit_for_tat"
    expected_classifier = classifier(1, True, True, True)
    # T->C, 0.262 R, T->C, 0.298 R, T->C, 0.814 R, T->C, 0.092<0.1 T->C, 0.600 R
    scripts = (Scripted("C" * 6, "TRTRTRTTR", seed=2),)


class TestForgivingTitForTatHalf(TrustStrategyTests):
    """g = 0.5. Seed 0 draws 0.637 0.270 0.041 0.017 0.813 0.913; seed 1: 0.512 0.950 0.144."""

    name = "forgiving_tit_for_tat"
    params = frozen(g=0.5)
    expected_classifier = classifier(1, True, True, True)
    scripts = (
        # T->C, .637 R, T->C, .270 T->C, .041 T->C, .017 T->C, .813 R, T->C, .913 R, T->C
        Scripted("C" * 7, "TRTTTTRTRT", seed=0),
        # T->C, .512 R, T->H, (no draw after H) T->C, .950 R, T->C, .144 T->H
        Scripted("CHCCH", "TRTTRTT", seed=1),
    )


class TestForgivingTitForTatNever(TrustStrategyTests):
    """g = 0 is plain tit-for-tat, and so deterministic."""

    name = "forgiving_tit_for_tat"
    params = frozen(g=0.0)
    expected_classifier = classifier(1, False, True, True)
    scripts = (Scripted("CC", "TRTR"), Scripted("CHC", "TRTTR"))


class TestForgivingTitForTatAlways(TrustStrategyTests):
    """g = 1 always forgives: it never retaliates."""

    name = "forgiving_tit_for_tat"
    params = frozen(g=1.0)
    expected_classifier = classifier(1, False, False, True)
    scripts = (Scripted("CCC", "TTT"),)


class TestForgetfulGrudger(TrustStrategyTests):
    name = "forgetful_grudger"
    expected_classifier = classifier(3, False, True, True)
    scripts = (
        Scripted("CH", "TRRRT"),
        Scripted("CC", "TRRRTRRR"),
        # an honored contract before the cheat does not shorten the punishment
        Scripted("HCE", "TTRRRT"),
    )


class TestForgetfulGrudgerOne(TrustStrategyTests):
    """k = 1 is tit-for-tat."""

    name = "forgetful_grudger"
    params = frozen(k=1)
    expected_classifier = classifier(1, False, True, True)
    scripts = (Scripted("CC", "TRTR"), Scripted("CHC", "TRTTR"))


def test_every_registered_trust_strategy_has_a_test_class() -> None:
    assert untested_strategies("trust", globals()) == set()


# ------------------------------------------------------------------ behaviour


def test_generous_tit_for_tat_forgives_at_rate_g() -> None:
    # After a cheat it trusts with probability g: a binomial count over 4000 seeds.
    n, g = 4000, 0.3
    strategy = ForgivingTitForTat(g=g)
    trusts = sum(strategy.will_negotiate((H, C), np.random.default_rng(s)) for s in range(n))
    assert abs(trusts - n * g) < 4 * math.sqrt(n * g * (1 - g))


@pytest.mark.parametrize("seed", range(20))
def test_generous_tit_for_tat_follows_its_draws(seed: int) -> None:
    # The documented rule, applied to raw draws: after a cheat, trust iff u < g.
    g, strategy = 0.4, ForgivingTitForTat(g=0.4)
    draws = iter(np.random.default_rng(seed).random(20))
    expected, last = [], None
    for _ in range(12):
        trust = True if last is not C else bool(next(draws) < g)
        expected.append(trust)
        last = C if trust else R
    decisions, history = play_trust(strategy, "C" * 12, 12, seed)
    assert decisions == expected
    assert history.count(R) == expected.count(False)


def test_move_of_every_state() -> None:
    assert move_of(State.HONORED) is H
    assert move_of(State.CHEATED) is C
    for state in (State.EXPIRED, State.REJECTED, State.TIMED_OUT):
        assert move_of(state) is None
    for state in (State.DRAFT, State.OFFERED, State.ACCEPTED, State.ATTESTED):
        with pytest.raises(LocalProtocolError) as info:
            move_of(state)
        assert info.value.field == "state" and info.value.got is state


# ------------------------------------------------------------------ the trust book


def test_trust_book_keeps_one_history_per_observer() -> None:
    book, rng = TrustBook(GrimTrigger()), np.random.default_rng(0)
    assert book.will_negotiate("o1", rng)
    assert book.record("o1", State.CHEATED) is C
    assert book.will_negotiate("o2", rng)
    assert book.record("o2", State.HONORED) is H
    assert not book.will_negotiate("o1", rng)
    assert not book.will_negotiate("o1", rng)
    assert book.will_negotiate("o2", rng)
    assert book.history("o1") == (C, R, R)
    assert book.history("o2") == (H,)
    assert (book.refusals("o1"), book.refusals("o2")) == (2, 0)
    assert book.observers() == ["o1", "o2"]
    assert book.history("stranger") == () and book.refusals("stranger") == 0
    book.reset()
    assert book.observers() == [] and book.will_negotiate("o1", rng)


def test_trust_book_ignores_contracts_that_were_not_settled() -> None:
    book = TrustBook(TitForTat())
    for state in (State.EXPIRED, State.REJECTED, State.TIMED_OUT):
        assert book.record("o", state) is None
    assert book.history("o") == ()
    with pytest.raises(LocalProtocolError):
        book.record("o", State.ATTESTED)
    assert book.history("o") == ()


def test_trust_book_validates_observer_ids() -> None:
    book = TrustBook(TitForTat())
    with pytest.raises(InvalidValueError, match="observer"):
        book.will_negotiate("", np.random.default_rng(0))
    with pytest.raises(TypeError):
        TrustBook("tit_for_tat")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "params", "opponent", "seed"),
    [
        ("tit_for_tat", {}, "CHCEC", 0),
        ("tit_for_two_tats", {}, "CCHCC", 0),
        ("forgiving_tit_for_tat", {"g": 0.5}, "CCCCCCCC", 7),
        ("forgetful_grudger", {"k": 2}, "CJCH", 0),
    ],
)
def test_trust_book_agrees_with_the_harness_match(
    name: str, params: dict[str, Any], opponent: str, seed: int
) -> None:
    # The harness plays from the module's definition; the book must do the same.
    rounds = 10
    expected, expected_history = play_trust(make(name, **params), opponent * 3, rounds, seed)
    book, rng, outcomes = (
        TrustBook(make(name, **params)),
        np.random.default_rng(seed),
        iter(opponent * 3),
    )
    decisions = []
    for _ in range(rounds):
        trusts = book.will_negotiate("o", rng)
        decisions.append(trusts)
        if trusts:
            book.record("o", TRUST_SCRIPT[next(outcomes)])
    assert decisions == expected
    assert list(book.history("o")) == expected_history


def test_trust_book_leaves_its_prototype_alone() -> None:
    prototype = ForgivingTitForTat(g=0.2)
    book = TrustBook(prototype)
    book.will_negotiate("o", np.random.default_rng(0))
    assert prototype == ForgivingTitForTat(g=0.2)


# ------------------------------------------------------------------ the factory


def test_make_builds_registered_strategies() -> None:
    assert make("forgiving_tit_for_tat", g=0.3) == ForgivingTitForTat(g=0.3)
    assert REGISTRY.get("trust", "grim_trigger") is GrimTrigger
    assert make("tit_for_tat") == TitForTat()


@pytest.mark.parametrize(
    ("name", "params", "field", "expected"),
    [
        ("forgiving_tit_for_tat", {"g": 1.5}, "g", "a finite number >= 0.0 and <= 1.0"),
        ("forgiving_tit_for_tat", {"g": True}, "g", "a finite number >= 0.0 and <= 1.0"),
        ("forgiving_tit_for_tat", {"q": 0.1}, "q", "a parameter of forgiving_tit_for_tat (g)"),
        ("forgetful_grudger", {"k": 0}, "k", "an int >= 1"),
        ("forgetful_grudger", {"k": 2.5}, "k", "an int >= 1"),
        ("grim_trigger", {"k": 2}, "k", "no parameter (grim_trigger takes none)"),
    ],
)
def test_make_rejects_bad_parameters_precisely(
    name: str, params: dict[str, Any], field: str, expected: str
) -> None:
    with pytest.raises(InvalidValueError) as info:
        make(name, **params)
    err = info.value
    assert (err.owner, err.field, err.expected, err.got) == (name, field, expected, params[field])


def test_make_rejects_unknown_names_listing_the_known() -> None:
    with pytest.raises(UnknownNameError) as info:
        make("honest")  # an honesty strategy, not a trust one
    assert "tit_for_tat" in info.value.known and "grim_trigger" in str(info.value)
