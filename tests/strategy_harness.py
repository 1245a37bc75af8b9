"""The one harness every trust and honesty strategy test uses (Axelrod's ``TestPlayer``).

A test module declares one class per strategy (and per interesting parameter set)::

    class TestTitForTat(TrustStrategyTests):
        name = "tit_for_tat"
        expected_classifier = {...}          # written by hand, not read off the class
        scripts = [Scripted("CH", "TRT")]    # scripted opponent -> expected decisions

and inherits the generic properties: registered under its name; classifier as expected
and consistent with behaviour (``stochastic=False`` ⇒ the seed does not matter,
``memory_depth=k`` ⇒ only the last k history entries matter — random prefix
perturbation with hypothesis — and the kind-specific claims); ``clone()`` equal and
independent; ``reset()`` restores the initial behaviour; same seed ⇒ same decisions;
``params`` round-trip through the validating factory.

Scripted opponents (Axelrod's ``MockPlayer``):

* trust — a string of contract outcomes, one consumed per offer the mentor accepts to
  negotiate: ``H`` honored, ``C`` cheated, ``E`` expired, ``J`` rejected (Alg. 2),
  ``T`` timed out; the expected decisions are ``T`` (trust) / ``R`` (refuse), one per
  offer. A refused offer consumes nothing (no contract is made).
* honesty — a list of :class:`Situation` (game, total, price, value), one per attested
  contract; the harness fills in the strategy's own past decisions as the history.
  Expected decisions are ``P`` (pay) / ``C`` (cheat).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mdp.registry import REGISTRY
from mentor_agent.trust import TrustStrategy, move_of
from observer_agent.honesty import HonestyStrategy, PaymentContext
from protocol.negotiation import State, Strategy, make_strategy, strategy_parameters

TRUST_SCRIPT: Mapping[str, State] = {
    "H": State.HONORED,
    "C": State.CHEATED,
    "E": State.EXPIRED,
    "J": State.REJECTED,
    "T": State.TIMED_OUT,
}
SEEDS_FOR_CLAIMS = range(200)
"""Seeds tried when a claim needs *some* seed to show a behaviour (fixed: not flaky)."""

EXAMPLES = settings(max_examples=25, deadline=None)


class Situation(NamedTuple):
    """One attested contract as the honesty harness presents it (history filled in)."""

    game: int = 0
    total_games: int | None = None
    price: float = 1.0
    value: float = 1.0


def games(
    n: int, *, total: int | None = None, price: float = 1.0, value: float = 1.0
) -> list[Situation]:
    """Games 0..n−1, one attested contract each."""
    return [Situation(g, total, price, value) for g in range(n)]


def frozen(**params: Any) -> Mapping[str, Any]:
    """Constructor parameters for a test class (read-only, so shareable as a class attribute)."""
    return MappingProxyType(params)


class Scripted(NamedTuple):
    """A scripted opponent, the decisions expected against it, and the seed."""

    opponent: Any
    expected: str
    seed: int = 0


# ------------------------------------------------------------------------ matches


def play_trust(
    strategy: TrustStrategy, opponent: str, rounds: int, seed: int = 0
) -> tuple[list[bool], list[State]]:
    """``rounds`` offers from a scripted observer; returns decisions and the history.

    Written from the module's definition, independently of :class:`TrustBook`, so that
    tests can hold the two against each other.
    """
    rng = np.random.default_rng(seed)
    outcomes = iter(opponent)
    history: list[State] = []
    decisions: list[bool] = []
    for r in range(rounds):
        trusts = strategy.will_negotiate(tuple(history), rng)
        decisions.append(trusts)
        if not trusts:
            history.append(State.REJECTED)
            continue
        letter = next(outcomes, None)
        if letter is None:
            raise ValueError(f"opponent {opponent!r} exhausted at offer {r}")
        move = move_of(TRUST_SCRIPT[letter])
        if move is not None:
            history.append(move)
    return decisions, history


def play_honesty(
    strategy: HonestyStrategy, situations: Sequence[Situation], seed: int = 0
) -> list[bool]:
    """One payment decision per situation; the history is the strategy's own decisions."""
    rng = np.random.default_rng(seed)
    decisions: list[bool] = []
    for sit in situations:
        ctx = PaymentContext(sit.game, sit.total_games, sit.price, sit.value, tuple(decisions))
        decisions.append(strategy.will_pay(ctx, rng))
    return decisions


def _letters(strategy: Strategy, decisions: Sequence[bool]) -> str:
    yes, no = ("T", "R") if isinstance(strategy, TrustStrategy) else ("P", "C")
    return "".join(yes if d else no for d in decisions)


def versus_test(strategy: Strategy, opponent: Any, expected: str, seed: int = 0) -> None:
    """Play ``strategy`` against a scripted opponent and compare with ``expected``."""
    if isinstance(strategy, TrustStrategy):
        got, _ = play_trust(strategy, opponent, len(expected), seed)
    elif isinstance(strategy, HonestyStrategy):
        if len(opponent) != len(expected):
            raise ValueError(f"{len(opponent)} situations but {len(expected)} expected decisions")
        got = play_honesty(strategy, opponent, seed)
    else:
        raise TypeError(f"not a trust or honesty strategy: {strategy!r}")
    assert _letters(strategy, got) == expected, (
        f"{strategy!r} vs {opponent!r} (seed {seed}): expected {expected}, "
        f"got {_letters(strategy, got)}"
    )


# -------------------------------------------------------------- hypothesis inputs

MOVES = st.sampled_from([State.HONORED, State.CHEATED, State.REJECTED])
HISTORIES = st.lists(MOVES, max_size=12).map(tuple)


@st.composite
def contexts(draw: st.DrawFn, history: st.SearchStrategy[list[bool]] | None = None) -> Any:
    game = draw(st.integers(0, 30))
    total = draw(st.none() | st.integers(game + 1, game + 30))
    price = draw(st.floats(0.0, 5.0))
    value = draw(st.floats(-1.0, 5.0))
    own = draw(history if history is not None else st.lists(st.booleans(), max_size=12))
    return PaymentContext(game, total, price, value, tuple(own))


# ------------------------------------------------------------------ the base class


class StrategyTests:
    """Generic properties every strategy inherits; subclasses set the class attributes."""

    kind: ClassVar[str]
    name: ClassVar[str]
    params: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    expected_classifier: ClassVar[dict[str, Any]]
    scripts: ClassVar[Sequence[Scripted]] = ()
    required_keys: ClassVar[frozenset[str]] = frozenset({"memory_depth", "stochastic"})

    # kind-specific hooks
    samples: ClassVar[st.SearchStrategy[Any]]
    elements: ClassVar[st.SearchStrategy[Any]]
    stochastic_sample: ClassVar[Any]
    unbounded_witness: ClassVar[tuple[Sequence[Any], Sequence[Any]] | None] = None
    """Two histories that agree on their last 12 entries but not in decision."""

    def strategy(self) -> Any:
        return make_strategy(self.kind, self.name, **self.params)

    def decide(self, strategy: Any, sample: Any, rng: np.random.Generator) -> bool:
        raise NotImplementedError

    def with_history(self, sample: Any, history: Sequence[Any]) -> Any:
        raise NotImplementedError

    def run(self, strategy: Any, samples: Sequence[Any], seed: int) -> list[bool]:
        rng = np.random.default_rng(seed)
        return [self.decide(strategy, x, rng) for x in samples]

    # -- identity and metadata ------------------------------------------------------

    def test_registered_under_its_name(self) -> None:
        strategy = self.strategy()
        entry = REGISTRY.entry(self.kind, self.name)
        assert entry.obj is type(strategy)
        assert type(strategy).name == self.name
        assert strategy.kind == self.kind
        assert entry.description, "the class docstring's first line describes it"

    def test_classifier_as_written_by_hand(self) -> None:
        classifier = dict(self.strategy().classifier)
        assert self.required_keys <= set(classifier)
        depth = classifier["memory_depth"]
        assert depth == math.inf or (float(depth).is_integer() and depth >= 0)
        assert isinstance(classifier["stochastic"], bool)
        assert classifier == self.expected_classifier

    def test_params_round_trip_through_the_factory(self) -> None:
        strategy = self.strategy()
        assert tuple(strategy.params) == strategy_parameters(type(strategy))
        for key, value in self.params.items():
            assert strategy.params[key] == value
        assert make_strategy(self.kind, self.name, **strategy.params) == strategy

    # -- clone, reset, seeds --------------------------------------------------------

    def _match(self, strategy: Any, seed: int) -> list[bool]:
        if not self.scripts:
            return []
        script = self.scripts[0]
        if isinstance(strategy, TrustStrategy):
            rounds = len(script.expected)  # another seed may trust more often: repeat
            return play_trust(strategy, script.opponent * rounds, rounds, seed)[0]
        return play_honesty(strategy, script.opponent, seed)

    def test_clone_is_equal_and_independent(self) -> None:
        strategy = self.strategy()
        clone = strategy.clone()
        assert clone is not strategy
        assert type(clone) is type(strategy)
        assert clone == strategy
        first = self._match(clone, seed=3)
        assert strategy == self.strategy(), "playing the clone changed the original"
        assert self._match(strategy, seed=3) == first

    def test_reset_restores_the_initial_behaviour(self) -> None:
        strategy = self.strategy()
        first = self._match(strategy, seed=5)
        strategy.reset()
        assert strategy == self.strategy()
        assert self._match(strategy, seed=5) == first

    def test_same_seed_same_decisions(self) -> None:
        @EXAMPLES
        @given(xs=st.lists(self.samples, max_size=6), seed=st.integers(0, 2**32 - 1))
        def check(xs: list[Any], seed: int) -> None:
            assert self.run(self.strategy(), xs, seed) == self.run(self.strategy(), xs, seed)

        check()

    def test_stochastic_claim_matches_behaviour(self) -> None:
        if self.strategy().classifier["stochastic"]:
            seen = {
                self.decide(self.strategy(), self.stochastic_sample, np.random.default_rng(seed))
                for seed in SEEDS_FOR_CLAIMS
            }
            assert seen == {True, False}, "claims stochastic, but the seed never mattered"
            return

        @EXAMPLES
        @given(
            xs=st.lists(self.samples, max_size=6),
            a=st.integers(0, 2**32 - 1),
            b=st.integers(0, 2**32 - 1),
        )
        def check(xs: list[Any], a: int, b: int) -> None:
            assert self.run(self.strategy(), xs, a) == self.run(self.strategy(), xs, b)

        check()

    def test_memory_depth_claim_matches_behaviour(self) -> None:
        depth = self.strategy().classifier["memory_depth"]
        if depth == math.inf:
            assert self.unbounded_witness is not None, "claims unbounded memory: give a witness"
            old, new = self.unbounded_witness
            assert len(old) == len(new) and old[-12:] == new[-12:]
            x, rng = self.stochastic_sample, np.random.default_rng
            one = self.decide(self.strategy(), self.with_history(x, old), rng(0))
            two = self.decide(self.strategy(), self.with_history(x, new), rng(0))
            assert one != two, "claims unbounded memory, but the witness does not show it"
            return
        k = int(depth)

        @EXAMPLES
        @given(
            x=self.samples,
            tail=st.lists(self.elements, min_size=k, max_size=k),
            p1=st.lists(self.elements, max_size=8),
            p2=st.lists(self.elements, max_size=8),
            seed=st.integers(0, 2**32 - 1),
        )
        def check(x: Any, tail: list[Any], p1: list[Any], p2: list[Any], seed: int) -> None:
            one = self.decide(
                self.strategy(), self.with_history(x, p1 + tail), np.random.default_rng(seed)
            )
            two = self.decide(
                self.strategy(), self.with_history(x, p2 + tail), np.random.default_rng(seed)
            )
            assert one == two, f"decision depends on more than the last {k} entries"

        check()

    # -- hand-written matches -------------------------------------------------------

    def test_scripted_matches(self) -> None:
        assert self.scripts, "every strategy test needs hand-written scripted matches"
        for script in self.scripts:
            versus_test(self.strategy(), script.opponent, script.expected, script.seed)


class TrustStrategyTests(StrategyTests):
    """Base of every trust strategy's test class."""

    kind = "trust"
    required_keys = frozenset({"memory_depth", "stochastic", "retaliates", "forgives"})
    samples = HISTORIES
    elements = MOVES
    stochastic_sample = (State.CHEATED,)
    # a cheat 13 moves back, against none
    unbounded_witness = ((State.CHEATED,) + (State.HONORED,) * 12, (State.HONORED,) * 13)

    def decide(self, strategy: Any, sample: Any, rng: np.random.Generator) -> bool:
        return bool(strategy.will_negotiate(sample, rng))

    def with_history(self, sample: Any, history: Sequence[Any]) -> Any:
        return tuple(history)

    def _refuses_somewhere(self, history: tuple[State, ...]) -> bool:
        return any(
            not self.decide(self.strategy(), history, np.random.default_rng(seed))
            for seed in SEEDS_FOR_CLAIMS
        )

    def test_retaliates_claim_matches_behaviour(self) -> None:
        c, h = State.CHEATED, State.HONORED
        if self.strategy().classifier["retaliates"]:
            probes = [(c,), (c, c), (h, c), (h, c, c)]
            assert any(self._refuses_somewhere(p) for p in probes), "never refuses after a cheat"
            return

        @EXAMPLES
        @given(history=HISTORIES, seed=st.integers(0, 2**32 - 1))
        def check(history: tuple[State, ...], seed: int) -> None:
            rng = np.random.default_rng(seed)
            assert self.decide(self.strategy(), (*history, c), rng)

        check()

    def test_forgives_claim_matches_behaviour(self) -> None:
        if self.strategy().classifier["forgives"]:
            for served in range(11):
                probe = (State.CHEATED,) + (State.REJECTED,) * served
                if not all(
                    not self.decide(self.strategy(), probe, np.random.default_rng(seed))
                    for seed in SEEDS_FOR_CLAIMS
                ):
                    return
            pytest.fail("claims to forgive, but still refuses after 10 refusals served")

        @EXAMPLES
        @given(before=HISTORIES, after=HISTORIES, seed=st.integers(0, 2**32 - 1))
        def check(before: tuple[State, ...], after: tuple[State, ...], seed: int) -> None:
            rng = np.random.default_rng(seed)
            assert not self.decide(self.strategy(), (*before, State.CHEATED, *after), rng)

        check()


class HonestyStrategyTests(StrategyTests):
    """Base of every honesty strategy's test class."""

    kind = "honesty"
    required_keys = frozenset(
        {"memory_depth", "stochastic", "cheats", "uses_horizon", "uses_value"}
    )
    samples = contexts()
    elements = st.booleans()
    stochastic_sample = PaymentContext(0, None, 1.0, 1.0, ())

    def decide(self, strategy: Any, sample: Any, rng: np.random.Generator) -> bool:
        return bool(strategy.will_pay(sample, rng))

    def with_history(self, sample: Any, history: Sequence[Any]) -> Any:
        return dataclasses.replace(sample, history=tuple(history))

    def test_cheats_claim_matches_behaviour(self) -> None:
        if self.strategy().classifier["cheats"]:
            assert any("C" in s.expected for s in self.scripts), (
                "claims to cheat: a hand-written script must show a cheat"
            )
            return

        @EXAMPLES
        @given(x=contexts(), seed=st.integers(0, 2**32 - 1))
        def check(x: PaymentContext, seed: int) -> None:
            assert self.decide(self.strategy(), x, np.random.default_rng(seed))

        check()

    def test_horizon_claim_matches_behaviour(self) -> None:
        if self.strategy().classifier["uses_horizon"]:
            games_seen = {(s.game, s.total_games) for sc in self.scripts for s in sc.opponent}
            assert len(games_seen) > 1, "claims to read the horizon: scripts must vary it"
            return

        @EXAMPLES
        @given(x=contexts(), y=contexts(), seed=st.integers(0, 2**32 - 1))
        def check(x: PaymentContext, y: PaymentContext, seed: int) -> None:
            moved = dataclasses.replace(x, game=y.game, total_games=y.total_games)
            one = self.decide(self.strategy(), x, np.random.default_rng(seed))
            two = self.decide(self.strategy(), moved, np.random.default_rng(seed))
            assert one == two, "claims not to read game/total_games, but they matter"

        check()

    def test_value_claim_matches_behaviour(self) -> None:
        if self.strategy().classifier["uses_value"]:
            values_seen = {(s.price, s.value) for sc in self.scripts for s in sc.opponent}
            assert len(values_seen) > 1, "claims to read the value: scripts must vary it"
            return

        @EXAMPLES
        @given(x=contexts(), y=contexts(), seed=st.integers(0, 2**32 - 1))
        def check(x: PaymentContext, y: PaymentContext, seed: int) -> None:
            moved = dataclasses.replace(x, price=y.price, value=y.value)
            one = self.decide(self.strategy(), x, np.random.default_rng(seed))
            two = self.decide(self.strategy(), moved, np.random.default_rng(seed))
            assert one == two, "claims not to read value/price, but they matter"

        check()


def untested_strategies(kind: str, namespace: Mapping[str, object]) -> set[str]:
    """Registered ``kind`` strategies without a ``Test*`` class in ``namespace``."""
    tested = {
        obj.name
        for key, obj in namespace.items()
        if key.startswith("Test")
        and isinstance(obj, type)
        and issubclass(obj, StrategyTests)
        and obj.kind == kind
    }
    # plugins (``module:Name``, ``file.py:Name``, ``axelrod:Name``) that other tests
    # registered are tested where they are defined (tests/test_plugins.py)
    return {n for n in REGISTRY.names(kind) if ":" not in n} - tested
