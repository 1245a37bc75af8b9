"""The observer's honesty: whether to pay once the world attests a demonstration.

After the mentor has passed s (the contract is ATTESTED) the observer decides
:meth:`~HonestyStrategy.will_pay` ``(context, rng) -> bool``: ``True`` moves the price on
the ledger (PAY, HONORED), ``False`` lets settlement come unpaid (SETTLE_UNPAID,
CHEATED). One-shot, cheating always pays more; over many games the mentor's trust
strategy (mentor_agent.trust) makes it costly — the iterated Prisoner's Dilemma of the
paper's "Relation to the Prisoner's Dilemma".

:class:`PaymentContext` is all a strategy sees: the game index, the total number of games
(``None`` when unknown), the contract price, ``value`` — what the observer still expects
from this mentor (by default the VOD at s after the demonstration, Eq. 7) — and the
history of its own past decisions with this mentor (``True`` = paid), oldest first.

Decision table (cheat iff ...):

======================  ===========================================  ======  ==========
name                    cheats iff                                   memory  stochastic
======================  ===========================================  ======  ==========
honest                  never                                        0       no
always_cheat            always                                       0       no
cheat_with_probability  a uniform draw u < q (one draw per payment)  0       iff 0<q<1
q
cheat_on_last_game n    the total is known and game ≥ total − n      0       no
                        (n = 1: only the last game, game = total−1)
cheat_when_vod_low      value < threshold (not sticky: it pays       0       no
threshold               again if the value recovers)
cheat_every k           the last k−1 decisions were all payments:    k−1     no
                        pays k−1 contracts, cheats one, repeats
======================  ===========================================  ======  ==========

Classifier keys: ``memory_depth`` (the decision depends on the current context and only
the last ``memory_depth`` entries of ``history``), ``stochastic``, ``cheats`` (cheats in
some context), ``uses_horizon`` (reads ``game`` / ``total_games``), ``uses_value`` (reads
``value`` / ``price``). The shared test harness checks each claim against behaviour.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, TypedDict, cast

import numpy as np

from mdp.registry import REGISTRY
from protocol.errors import InvalidValueError, check_int, check_probability, check_real
from protocol.negotiation import BASES, AxelrodPlay, Strategy, axelrod_class, make_strategy

__all__ = [
    "AlwaysCheat",
    "CheatEvery",
    "CheatOnLastGame",
    "CheatWhenVodLow",
    "CheatWithProbability",
    "Honest",
    "HonestyClassifier",
    "HonestyStrategy",
    "PaymentContext",
    "make",
]

KIND = "honesty"


@dataclass(frozen=True, slots=True)
class PaymentContext:
    """What the observer knows when a payment falls due (fields validated)."""

    game: int
    total_games: int | None
    price: float
    value: float
    history: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        owner = "PaymentContext"
        game = check_int(owner, "game", self.game, minimum=0)
        object.__setattr__(self, "game", game)
        if self.total_games is not None:
            total = check_int(owner, "total_games", self.total_games, minimum=game + 1)
            object.__setattr__(self, "total_games", total)
        object.__setattr__(self, "price", check_real(owner, "price", self.price, minimum=0.0))
        object.__setattr__(self, "value", check_real(owner, "value", self.value))
        history = self.history
        if isinstance(history, str | bytes) or not isinstance(history, Sequence):
            raise InvalidValueError(owner, "history", "a sequence of bool", history)
        for i, paid in enumerate(history):
            if not isinstance(paid, bool | np.bool_):
                raise InvalidValueError(owner, f"history[{i}]", "a bool (True = paid)", paid)
        object.__setattr__(self, "history", tuple(bool(p) for p in history))


class HonestyClassifier(TypedDict):
    memory_depth: float
    stochastic: bool
    cheats: bool
    uses_horizon: bool
    uses_value: bool


class HonestyStrategy(Strategy):
    """Decides, per attested contract, whether to pay."""

    kind: ClassVar[str] = KIND
    CLASSIFIER: ClassVar[HonestyClassifier]

    @property
    def classifier(self) -> HonestyClassifier:
        return self.CLASSIFIER.copy()

    @abc.abstractmethod
    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        """``True`` pays the price in full; ``False`` cheats."""


BASES[KIND] = HonestyStrategy


@REGISTRY.register(KIND, "honest")
class Honest(HonestyStrategy):
    """Always pays."""

    name = "honest"
    CLASSIFIER = HonestyClassifier(
        memory_depth=0, stochastic=False, cheats=False, uses_horizon=False, uses_value=False
    )

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        return True


@REGISTRY.register(KIND, "always_cheat")
class AlwaysCheat(HonestyStrategy):
    """Never pays: the one-shot dominant strategy."""

    name = "always_cheat"
    CLASSIFIER = HonestyClassifier(
        memory_depth=0, stochastic=False, cheats=True, uses_horizon=False, uses_value=False
    )

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        return False


@REGISTRY.register(KIND, "cheat_with_probability")
class CheatWithProbability(HonestyStrategy):
    """Cheats on each payment independently with probability ``q``."""

    name = "cheat_with_probability"
    CLASSIFIER = HonestyClassifier(
        memory_depth=0, stochastic=True, cheats=True, uses_horizon=False, uses_value=False
    )

    def __init__(self, *, q: float = 0.5) -> None:
        self.q = check_probability(self.name, "q", q)

    @property
    def classifier(self) -> HonestyClassifier:
        c = self.CLASSIFIER.copy()
        c["stochastic"] = 0.0 < self.q < 1.0
        c["cheats"] = self.q > 0.0
        return c

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        return not bool(rng.random() < self.q)


@REGISTRY.register(KIND, "cheat_on_last_game")
class CheatOnLastGame(HonestyStrategy):
    """Pays, except in the last ``n`` games when the number of games is known."""

    name = "cheat_on_last_game"
    CLASSIFIER = HonestyClassifier(
        memory_depth=0, stochastic=False, cheats=True, uses_horizon=True, uses_value=False
    )

    def __init__(self, *, n: int = 1) -> None:
        self.n = check_int(self.name, "n", n, minimum=1)

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        total = context.total_games
        return total is None or context.game < total - self.n


@REGISTRY.register(KIND, "cheat_when_vod_low")
class CheatWhenVodLow(HonestyStrategy):
    """Cheats while the value still expected from this mentor is below ``threshold``."""

    name = "cheat_when_vod_low"
    CLASSIFIER = HonestyClassifier(
        memory_depth=0, stochastic=False, cheats=True, uses_horizon=False, uses_value=True
    )

    def __init__(self, *, threshold: float = 0.1) -> None:
        self.threshold = check_real(self.name, "threshold", threshold)

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        return context.value >= self.threshold


@REGISTRY.register(KIND, "cheat_every")
class CheatEvery(HonestyStrategy):
    """Pays ``k − 1`` contracts, cheats on the next one, and repeats."""

    name = "cheat_every"
    CLASSIFIER = HonestyClassifier(
        memory_depth=2, stochastic=False, cheats=True, uses_horizon=False, uses_value=False
    )

    def __init__(self, *, k: int = 3) -> None:
        self.k = check_int(self.name, "k", k, minimum=1)

    @property
    def classifier(self) -> HonestyClassifier:
        c = self.CLASSIFIER.copy()
        c["memory_depth"] = self.k - 1
        return c

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        history, run = context.history, self.k - 1
        if len(history) < run:
            return True
        return not all(history[len(history) - run :])


def make(name: str, **params: object) -> HonestyStrategy:
    """``make("cheat_with_probability", q=0.2)``: a validated honesty strategy by name."""
    return cast("HonestyStrategy", make_strategy(KIND, name, **params))  # BASES[KIND] checked it


# ------------------------------------------------------------- axelrod's players


class AxelrodHonesty(HonestyStrategy):
    """An ``axelrod`` strategy as honesty (``honesty = "axelrod:TitForTat"``).

    A round per payment decision with this mentor: the observer's move C if it paid, D
    if it cheated; the mentor's C (it demonstrated: a payment falls due only then). The
    player's next move C pays, D cheats.
    """

    name: ClassVar[str] = "axelrod"
    axelrod_strategy: ClassVar[str] = "TitForTat"

    def __init__(self) -> None:
        self._play = AxelrodPlay(self.axelrod_strategy)

    @property
    def classifier(self) -> HonestyClassifier:
        """Axelrod's memory and stochasticity; ``cheats`` probed over the first 20
        decisions against a mentor that always demonstrates."""
        rng = np.random.default_rng(0)
        history: list[bool] = []
        for _ in range(20):
            history.append(self._play.cooperates(history, [True] * len(history), rng))
        depth = self._play.classifier.get("memory_depth", float("inf"))
        return HonestyClassifier(memory_depth=float(depth),
                                 stochastic=bool(self._play.classifier.get("stochastic")),
                                 cheats=not all(history), uses_horizon=False,
                                 uses_value=False)  # fmt: skip

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        own = list(context.history)
        return self._play.cooperates(own, [True] * len(own), rng)


REGISTRY.prefix(KIND, "axelrod", lambda name: axelrod_class(KIND, AxelrodHonesty, name))
