"""The mentor's trust: whether to negotiate with an observer, given how it paid before.

The paper: "very simple, deterministic strategies (such as refusing to interact in the
future) discourage cheating on iterative Prisoner's Dilemma problems (Axelrod 2006)".
A trust strategy is asked, for every offer from an observer, :meth:`~TrustStrategy.
will_negotiate` ``(history, rng) -> bool``; ``False`` declines outright (the contract is
REJECTED with ``reason=DISTRUST``) before Alg. 2 is even consulted.

**The history** with one observer is a sequence of negotiation states
(:class:`protocol.negotiation.State`, the one vocabulary of contract outcomes), oldest first:

* ``HONORED`` / ``CHEATED`` — the outcome of a *settled* contract (the observer's move);
* ``REJECTED`` — an offer this strategy declined for distrust (the mentor's own move, as
  Axelrod's history holds both players' moves).

Contracts that end EXPIRED (the mentor never reached s: nothing was owed), REJECTED by
Alg. 2 or TIMED_OUT leave no mark: they are neither cooperation nor defection
(:func:`move_of`). A refused offer produces no contract, so without the REJECTED marks a
tit-for-tat could never tell a punishment already served from one still due; with
them, TFT is "refuse exactly one offer after each cheat". :class:`TrustBook` keeps one
history per observer and appends the marks.

Decision table (refuse the offer iff ...; ``h`` is the history, ``h[-1]`` the latest):

=======================  ======================================================  ======  ==========
name                     refuses iff                                             memory  stochastic
=======================  ======================================================  ======  ==========
always_trust             never                                                   0       no
grim_trigger             CHEATED occurs anywhere in ``h``                        inf     no
tit_for_tat              ``h[-1]`` is CHEATED (one refusal per cheat)            1       no
suspicious_tit_for_tat   ``h`` is empty (a stranger), or ``h[-1]`` is CHEATED    1       no
tit_for_two_tats         ``h[-2:]`` is CHEATED, CHEATED (a refusal breaks        2       no
                         the run, so one refusal per two consecutive cheats)
forgiving_tit_for_tat g  ``h[-1]`` is CHEATED and a uniform draw u ≥ g, i.e.     1       iff 0<g<1
                         after a cheat it still trusts with probability g
                         (generous TFT; one draw per offer that follows a cheat)
forgetful_grudger k      the latest non-REJECTED move is CHEATED and fewer than   k       no
                         k REJECTED follow it: k refusals per cheat, then forget
                         (Axelrod's ForgetfulGrudger; k = 1 is tit_for_tat)
=======================  ======================================================  ======  ==========

Classifier keys: ``memory_depth`` (the decision depends only on ``h[-memory_depth:]``),
``stochastic`` (uses the rng), ``retaliates`` (refuses some offer after cheating),
``forgives`` (trusts again after a cheat, given enough refusals served). The shared test
harness checks each claim against behaviour.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import ClassVar, TypedDict, cast

import numpy as np

from mdp.registry import REGISTRY
from protocol.errors import (
    LocalProtocolError,
    check_int,
    check_name,
    check_probability,
)
from protocol.negotiation import (
    BASES,
    TERMINAL_STATES,
    AxelrodPlay,
    State,
    Strategy,
    axelrod_class,
    make_strategy,
)

__all__ = [
    "AlwaysTrust",
    "ForgetfulGrudger",
    "ForgivingTitForTat",
    "GrimTrigger",
    "SuspiciousTitForTat",
    "TitForTat",
    "TitForTwoTats",
    "TrustBook",
    "TrustClassifier",
    "TrustStrategy",
    "make",
    "move_of",
]

KIND = "trust"


def move_of(state: State) -> State | None:
    """The mark a finished contract leaves: HONORED / CHEATED, or none (see module doc)."""
    if state not in TERMINAL_STATES:
        raise LocalProtocolError(
            "only a finished contract has an outcome",
            field="state",
            expected="a terminal state ("
            + ", ".join(sorted(s.name for s in TERMINAL_STATES))
            + ")",
            got=state,
        )
    return state if state in (State.HONORED, State.CHEATED) else None


class TrustClassifier(TypedDict):
    memory_depth: float
    stochastic: bool
    retaliates: bool
    forgives: bool


class TrustStrategy(Strategy):
    """Decides per offer whether to negotiate with an observer at all."""

    kind: ClassVar[str] = KIND
    CLASSIFIER: ClassVar[TrustClassifier]

    @property
    def classifier(self) -> TrustClassifier:
        return self.CLASSIFIER.copy()

    @abc.abstractmethod
    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        """``False`` declines the offer outright (reason ``DISTRUST``)."""


def _punishment_due(history: Sequence[State], k: int) -> bool:
    """The latest non-REJECTED move is CHEATED and fewer than ``k`` refusals follow it."""
    for served, move in enumerate(reversed(history)):
        if served >= k:
            return False
        if move is not State.REJECTED:
            return move is State.CHEATED
    return False


BASES[KIND] = TrustStrategy


@REGISTRY.register(KIND, "always_trust")
class AlwaysTrust(TrustStrategy):
    """Always negotiates: the control, and the sucker of the iterated game."""

    name = "always_trust"
    CLASSIFIER = TrustClassifier(memory_depth=0, stochastic=False, retaliates=False, forgives=True)

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return True


@REGISTRY.register(KIND, "grim_trigger")
class GrimTrigger(TrustStrategy):
    """Never negotiates again with an observer that cheated once."""

    name = "grim_trigger"
    CLASSIFIER = TrustClassifier(
        memory_depth=math.inf, stochastic=False, retaliates=True, forgives=False
    )

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return State.CHEATED not in history


@REGISTRY.register(KIND, "tit_for_tat")
class TitForTat(TrustStrategy):
    """Refuses exactly one offer after each cheat, then trusts again."""

    name = "tit_for_tat"
    CLASSIFIER = TrustClassifier(memory_depth=1, stochastic=False, retaliates=True, forgives=True)

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return not _punishment_due(history, 1)


@REGISTRY.register(KIND, "suspicious_tit_for_tat")
class SuspiciousTitForTat(TrustStrategy):
    """Refuses a stranger's first offer, then plays tit-for-tat."""

    name = "suspicious_tit_for_tat"
    CLASSIFIER = TrustClassifier(memory_depth=1, stochastic=False, retaliates=True, forgives=True)

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return bool(history) and not _punishment_due(history, 1)


@REGISTRY.register(KIND, "tit_for_two_tats")
class TitForTwoTats(TrustStrategy):
    """Refuses one offer only after two consecutive cheats."""

    name = "tit_for_two_tats"
    CLASSIFIER = TrustClassifier(memory_depth=2, stochastic=False, retaliates=True, forgives=True)

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return list(history[-2:]) != [State.CHEATED, State.CHEATED]


@REGISTRY.register(KIND, "forgiving_tit_for_tat")
class ForgivingTitForTat(TrustStrategy):
    """Tit-for-tat that, after a cheat, still trusts with probability ``g`` (generous TFT)."""

    name = "forgiving_tit_for_tat"
    CLASSIFIER = TrustClassifier(memory_depth=1, stochastic=True, retaliates=True, forgives=True)

    def __init__(self, *, g: float = 0.1) -> None:
        self.g = check_probability(self.name, "g", g)

    @property
    def classifier(self) -> TrustClassifier:
        c = self.CLASSIFIER.copy()
        c["stochastic"] = 0.0 < self.g < 1.0
        c["retaliates"] = self.g < 1.0
        return c

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        if not _punishment_due(history, 1):
            return True
        return bool(rng.random() < self.g)


@REGISTRY.register(KIND, "forgetful_grudger")
class ForgetfulGrudger(TrustStrategy):
    """Refuses ``k`` offers after each cheat, then forgets it."""

    name = "forgetful_grudger"
    CLASSIFIER = TrustClassifier(memory_depth=3, stochastic=False, retaliates=True, forgives=True)

    def __init__(self, *, k: int = 3) -> None:
        self.k = check_int(self.name, "k", k, minimum=1)

    @property
    def classifier(self) -> TrustClassifier:
        c = self.CLASSIFIER.copy()
        c["memory_depth"] = self.k
        return c

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return not _punishment_due(history, self.k)


def make(name: str, **params: object) -> TrustStrategy:
    """``make("forgiving_tit_for_tat", g=0.2)``: a validated trust strategy by name."""
    return cast("TrustStrategy", make_strategy(KIND, name, **params))  # BASES[KIND] checked it


class TrustBook:
    """The mentor's memory of every observer: one history and one strategy copy each.

    Each observer gets its own :meth:`~TrustStrategy.clone` of the prototype, as each
    Axelrod match gets a fresh player, so a strategy with internal state cannot leak
    what one observer did into the treatment of another.
    """

    def __init__(self, strategy: TrustStrategy) -> None:
        if not isinstance(strategy, TrustStrategy):
            raise TypeError(f"TrustBook needs a TrustStrategy, got {strategy!r}")
        self.strategy = strategy
        self._histories: dict[str, list[State]] = {}
        self._players: dict[str, TrustStrategy] = {}

    def _player(self, observer: str) -> TrustStrategy:
        check_name("TrustBook", "observer", observer)
        if observer not in self._players:
            self._players[observer] = self.strategy.clone()
            self._histories[observer] = []
        return self._players[observer]

    def will_negotiate(self, observer: str, rng: np.random.Generator) -> bool:
        """Ask the strategy about an offer from ``observer``; a refusal is recorded."""
        player = self._player(observer)
        history = self._histories[observer]
        yes = player.will_negotiate(tuple(history), rng)
        if not yes:
            history.append(State.REJECTED)
        return yes

    def record(self, observer: str, state: State) -> State | None:
        """Note how a contract with ``observer`` ended; only settled ones leave a mark."""
        move = move_of(state)
        self._player(observer)
        if move is not None:
            self._histories[observer].append(move)
        return move

    def history(self, observer: str) -> tuple[State, ...]:
        return tuple(self._histories.get(observer, ()))

    def refusals(self, observer: str) -> int:
        """How many offers from ``observer`` were declined for distrust."""
        return self.history(observer).count(State.REJECTED)

    def observers(self) -> list[str]:
        return sorted(self._histories)

    def reset(self) -> None:
        """Forget every observer (a new experiment condition)."""
        self._histories.clear()
        self._players.clear()


# ------------------------------------------------------------- axelrod's players


class AxelrodTrust(TrustStrategy):
    """An ``axelrod`` strategy as trust (``trust = "axelrod:TitForTat"``).

    A round per mark of the history: a settled contract is (C, the observer's move: C
    if HONORED, D if CHEATED); a refusal for distrust is (D, C). The player's next move C
    negotiates, D refuses (reason ``distrust``).
    """

    name: ClassVar[str] = "axelrod"
    axelrod_strategy: ClassVar[str] = "TitForTat"

    def __init__(self) -> None:
        self._play = AxelrodPlay(self.axelrod_strategy)

    @property
    def classifier(self) -> TrustClassifier:
        """Axelrod's memory and stochasticity; retaliation and forgiveness probed on the
        canonical histories (a cheat; a cheat then up to 10 refusals)."""
        rng = np.random.default_rng(0)
        punished = not self.will_negotiate([State.CHEATED], rng)
        forgives = any(
            self.will_negotiate([State.CHEATED, *[State.REJECTED] * k], rng) for k in range(11)
        )
        depth = self._play.classifier.get("memory_depth", math.inf)
        return TrustClassifier(memory_depth=float(depth),
                               stochastic=bool(self._play.classifier.get("stochastic")),
                               retaliates=punished, forgives=forgives)  # fmt: skip

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        own = [move is not State.REJECTED for move in history]
        other = [move is not State.CHEATED for move in history]
        return self._play.cooperates(own, other, rng)


REGISTRY.prefix(KIND, "axelrod", lambda name: axelrod_class(KIND, AxelrodTrust, name))
