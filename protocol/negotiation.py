"""The negotiation of ONE side-payment contract, as a state machine held in data.

As in h11's ``_state.py``, everything that affects the state machine lives in this file:
the states, the events, the transition table :data:`TRANSITIONS`, and the only guard (how
much was paid decides between PAY and SETTLE_UNPAID, :func:`paid_in_full`). An event the
table does not list for the current state raises :class:`IllegalTransitionError` (a
:class:`~protocol.errors.LocalProtocolError`) and leaves the state and the history
untouched (the world feeds it only answers it checked; one that fed a peer's message in
would re-raise it with ``err.as_remote()``).

The machine (docs/DESIGN.md §2, "Offer", "Acceptance", "Demonstration", "Honor or cheat")::

    DRAFT --OFFER--> OFFERED --ACCEPT--> ACCEPTED --ATTEST--> ATTESTED --PAY----------> HONORED
                        |                   |                     '----SETTLE_UNPAID--> CHEATED
                        |--REJECT--> REJECTED   '--EXPIRE--> EXPIRED
                        '--TIMEOUT-> TIMED_OUT

============  ===============  ===========  =================================================
state         event            next state   meaning
============  ===============  ===========  =================================================
DRAFT         OFFER            OFFERED      the observer sends price p for a visit of s (Alg. 1)
OFFERED       ACCEPT           ACCEPTED     the mentor's two-phase plan reaches s (Alg. 2)
OFFERED       REJECT           REJECTED     Alg. 2 says no, or the trust strategy declines
                                            outright (``reason=distrust``)
OFFERED       TIMEOUT          TIMED_OUT    no answer by the deadline: a rejection by timeout
                                            (e.g. a mentor that died mid-negotiation)
ACCEPTED      ATTEST           ATTESTED     the world attests the mentor passed s: payment due
ACCEPTED      EXPIRE           EXPIRED      the game ended before the mentor reached s:
                                            nothing is owed
ATTESTED      PAY              HONORED      the ledger moved at least the price (``paid=``)
ATTESTED      SETTLE_UNPAID    CHEATED      settlement came with less than the price paid
============  ===============  ===========  =================================================

REJECTED, TIMED_OUT, EXPIRED, HONORED and CHEATED are terminal. Only HONORED and CHEATED
are *settled* contracts, the ones a mentor's trust strategy counts (mentor_agent.trust).

The second half of the file is the small base shared by the two parties' strategies for
the machine's two choice points — the mentor's trust (ACCEPT/REJECT-for-distrust at
OFFERED, :mod:`mentor_agent.trust`) and the observer's honesty (PAY/SETTLE_UNPAID at
ATTESTED, :mod:`observer_agent.honesty`) — and the validating factory
:func:`make_strategy`.
"""

from __future__ import annotations

import abc
import inspect
from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Final, NamedTuple, Self, TypeVar

from mdp.registry import REGISTRY, PluginError
from protocol.errors import (
    InvalidValueError,
    LocalProtocolError,
    check_real,
)

if TYPE_CHECKING:  # messages import State from here; a contract is only read here
    from protocol.messages import Contract

__all__ = [
    "ACCEPTED_STATES",
    "PAY_TOL",
    "SETTLED_STATES",
    "TERMINAL_STATES",
    "TRANSITIONS",
    "Event",
    "HistoryEntry",
    "IllegalTransitionError",
    "Negotiation",
    "Scalar",
    "State",
    "Strategy",
    "make_strategy",
    "overpays",
    "paid_in_full",
    "settlement_event",
    "strategy_parameters",
]


class State(StrEnum):
    """Where one contract stands; the values are the names used on the wire and in logs."""

    DRAFT = "draft"
    OFFERED = "offered"
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    TIMED_OUT = "timed_out"
    ATTESTED = "attested"
    EXPIRED = "expired"
    HONORED = "honored"
    CHEATED = "cheated"


class Event(StrEnum):
    """What can happen to a contract."""

    OFFER = "offer"
    ACCEPT = "accept"
    REJECT = "reject"
    TIMEOUT = "timeout"
    ATTEST = "attest"
    EXPIRE = "expire"
    PAY = "pay"
    SETTLE_UNPAID = "settle_unpaid"


def _frozen(table: dict[State, dict[Event, State]]) -> Mapping[State, Mapping[Event, State]]:
    return MappingProxyType({s: MappingProxyType(dict(t)) for s, t in table.items()})


TRANSITIONS: Final[Mapping[State, Mapping[Event, State]]] = _frozen(
    {
        State.DRAFT: {Event.OFFER: State.OFFERED},
        State.OFFERED: {
            Event.ACCEPT: State.ACCEPTED,
            Event.REJECT: State.REJECTED,
            Event.TIMEOUT: State.TIMED_OUT,
        },
        State.ACCEPTED: {Event.ATTEST: State.ATTESTED, Event.EXPIRE: State.EXPIRED},
        State.ATTESTED: {Event.PAY: State.HONORED, Event.SETTLE_UNPAID: State.CHEATED},
        State.REJECTED: {},
        State.TIMED_OUT: {},
        State.EXPIRED: {},
        State.HONORED: {},
        State.CHEATED: {},
    }
)
"""state -> {event -> next state}; a missing (state, event) pair is illegal."""

TERMINAL_STATES: Final = frozenset(s for s, out in TRANSITIONS.items() if not out)
SETTLED_STATES: Final = frozenset({State.HONORED, State.CHEATED})


def _reachable(start: State) -> frozenset[State]:
    seen, todo = {start}, [start]
    while todo:
        for nxt in TRANSITIONS[todo.pop()].values():
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return frozenset(seen)


ACCEPTED_STATES: Final = _reachable(State.ACCEPTED)
"""States in which the mentor has accepted (ACCEPTED and everything after it)."""

Scalar = str | int | float | bool
"""A strategy parameter's value (``trust_params``, ``honesty_params``: a TOML scalar)."""

PAY_TOL: Final = 1e-9
"""Relative slack for float sums in the ledger: paying ``price·(1 − 1e-10)`` is paying in
full. Relative, so that a contract of any price needs a payment: with an absolute 1e-9,
a price of 1e-10 (or a subnormal one) was settled as honoured with nothing paid, and an
observer collected a mentor's trust for free (attacker review, session 13)."""


def paid_in_full(paid: float, price: float, tol: float = PAY_TOL) -> bool:
    """Whether ``paid`` settles a contract of ``price`` (> 0): ``paid ≥ price·(1 − tol)``."""
    return paid >= price * (1.0 - tol)


def overpays(paid: float, price: float, tol: float = PAY_TOL) -> bool:
    """Whether ``paid`` is more than a contract of ``price`` is owed: ``> price·(1 + tol)``."""
    return paid > price * (1.0 + tol)


def settlement_event(paid: float, price: float) -> Event:
    """The event a settlement with ``paid`` moved on the ledger is: PAY or SETTLE_UNPAID."""
    return Event.PAY if paid_in_full(paid, price) else Event.SETTLE_UNPAID


class IllegalTransitionError(LocalProtocolError):
    """``event`` is not in :data:`TRANSITIONS` for ``state``; nothing was changed."""

    def __init__(self, contract_id: str, state: State, event: Event) -> None:
        allowed = sorted(TRANSITIONS[state])
        self.contract_id, self.state, self.event = contract_id, state, event
        super().__init__(
            f"contract {contract_id!r}: illegal event in state {state.name}",
            field="event",
            expected=(
                "one of " + ", ".join(e.name for e in allowed)
                if allowed
                else "nothing (the state is terminal)"
            ),
            got=event.name,
        )


class HistoryEntry(NamedTuple):
    """One handled event with the detail it came with (step, reason, paid, ...)."""

    event: Event
    detail: Mapping[str, object]


class Negotiation:
    """One contract's state machine: ``handle(event, **detail) -> State``.

    Pure: no clock, no I/O. Deadlines are the caller's (the world raises TIMEOUT,
    EXPIRE and settlement); detail is recorded verbatim in :attr:`history`, except that
    PAY and SETTLE_UNPAID take ``paid`` (the amount the ledger moved for this contract),
    which must agree with the event (:func:`paid_in_full`).
    """

    def __init__(self, contract: Contract) -> None:
        self.contract: Final = contract
        self._state = State.DRAFT
        self._history: list[HistoryEntry] = []
        self._paid: float | None = None

    @classmethod
    def open(cls, contract: Contract, **detail: object) -> Negotiation:
        """A negotiation that has already handled OFFER (both sides start this way)."""
        negotiation = cls(contract)
        negotiation.handle(Event.OFFER, **detail)
        return negotiation

    # -- the machine ---------------------------------------------------------------

    def handle(self, event: Event, **detail: object) -> State:
        """Apply ``event``; raise (changing nothing) if the table or the detail forbid it."""
        if not isinstance(event, Event):
            raise LocalProtocolError(
                f"contract {self.contract_id!r}: not an event",
                field="event",
                expected="an Event",
                got=event,
            )
        nxt = TRANSITIONS[self._state].get(event)
        if nxt is None:
            raise IllegalTransitionError(self.contract_id, self._state, event)
        paid = self._check_payment(event, detail) if event in _PAYMENT_EVENTS else None
        self._history.append(HistoryEntry(event, MappingProxyType(dict(detail))))
        if paid is not None:
            self._paid = paid
        self._state = nxt
        return nxt

    def settle(self, paid: float, **detail: object) -> State:
        """Settle an ATTESTED contract from what the ledger moved: PAY or SETTLE_UNPAID."""
        paid = self._paid_value(paid)
        return self.handle(settlement_event(paid, self.price), paid=paid, **detail)

    def _paid_value(self, value: object) -> float:
        try:
            return check_real("Negotiation", "paid", value, minimum=0.0)
        except InvalidValueError as err:
            raise LocalProtocolError(
                f"contract {self.contract_id!r}: bad payment",
                field="paid",
                expected=err.expected,
                got=value,
            ) from None

    def _check_payment(self, event: Event, detail: Mapping[str, object]) -> float:
        if event is Event.PAY and "paid" not in detail:
            raise LocalProtocolError(
                f"contract {self.contract_id!r}: PAY needs the amount",
                field="paid",
                expected="paid=<amount moved on the ledger>",
            )
        paid = self._paid_value(detail.get("paid", 0.0))
        full = paid_in_full(paid, self.price)
        if (event is Event.PAY) != full:
            need = (
                f">= {self.price} (the price) for PAY; a short payment is SETTLE_UNPAID"
                if event is Event.PAY
                else f"< {self.price} (the price) for SETTLE_UNPAID; a full payment is PAY"
            )
            raise LocalProtocolError(
                f"contract {self.contract_id!r}: payment disagrees with {event.name}",
                field="paid",
                expected=need,
                got=paid,
            )
        return paid

    # -- read-only views -----------------------------------------------------------

    @property
    def state(self) -> State:
        return self._state

    @property
    def history(self) -> tuple[HistoryEntry, ...]:
        return tuple(self._history)

    @property
    def paid(self) -> float | None:
        """The amount settled (PAY / SETTLE_UNPAID), ``None`` before settlement."""
        return self._paid

    @property
    def contract_id(self) -> str:
        return self.contract.contract_id

    @property
    def observer(self) -> str:
        return self.contract.observer

    @property
    def mentor(self) -> str:
        return self.contract.mentor

    @property
    def game(self) -> int:
        return self.contract.game

    @property
    def s(self) -> int:
        return self.contract.s

    @property
    def s_m(self) -> int:
        return self.contract.s_m

    @property
    def price(self) -> float:
        return self.contract.price

    @property
    def accepted(self) -> bool:
        """The mentor accepted (whatever happened after): ``games.csv`` ``accepted``."""
        return self._state in ACCEPTED_STATES

    @property
    def honored(self) -> bool:
        return self._state is State.HONORED

    @property
    def cheated(self) -> bool:
        return self._state is State.CHEATED

    @property
    def settled(self) -> bool:
        """HONORED or CHEATED: the outcomes a trust strategy counts."""
        return self._state in SETTLED_STATES

    @property
    def done(self) -> bool:
        """In a terminal state: no event is legal any more."""
        return self._state in TERMINAL_STATES

    def __repr__(self) -> str:
        return f"Negotiation({self.contract!r}, state={self._state.name})"


_PAYMENT_EVENTS: Final = frozenset({Event.PAY, Event.SETTLE_UNPAID})


# ====================================================================== strategies
# The base shared by mentor_agent.trust and observer_agent.honesty (Axelrod style: a
# name, a classifier, one decision method over the history, reset(), clone()).


def strategy_parameters(cls: type[Strategy]) -> tuple[str, ...]:
    """The constructor's parameters; each must be keyword-only with a default."""
    if cls.__init__ is object.__init__:
        return ()
    names = []
    for p in inspect.signature(cls.__init__).parameters.values():
        if p.name == "self":
            continue
        if p.kind is not inspect.Parameter.KEYWORD_ONLY or p.default is inspect.Parameter.empty:
            raise TypeError(
                f"{cls.__name__}: parameter {p.name!r} must be keyword-only with a default"
            )
        names.append(p.name)
    return tuple(names)


class Strategy(abc.ABC):
    """A named decision rule with metadata; subclasses add the one decision method.

    Every constructor parameter is stored as an attribute of the same name, so that
    :attr:`params` and :meth:`clone` need nothing per class. The built-in strategies
    are pure functions of the history they are given (the history lives with the caller,
    e.g. :class:`mentor_agent.trust.TrustBook`), so :meth:`reset` has nothing to forget;
    a strategy with internal state overrides it.
    """

    kind: ClassVar[str]
    name: ClassVar[str]

    @property
    @abc.abstractmethod
    def classifier(self) -> Mapping[str, Any]:
        """``memory_depth`` (int or ``inf``), ``stochastic`` (bool) and kind-specific keys."""

    @property
    def params(self) -> dict[str, Any]:
        return {p: getattr(self, p) for p in strategy_parameters(type(self))}

    def reset(self) -> None:
        """Forget what a match taught the strategy (nothing, for a pure strategy)."""
        return None

    def clone(self) -> Self:
        """A fresh, independent strategy with the same parameters (Axelrod's ``clone``)."""
        return type(self)(**self.params)

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and vars(other) == vars(self)

    __hash__ = None  # type: ignore[assignment]  # mutable objects compared by value

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"


BASES: dict[str, type] = {}
"""Each kind's base class (``trust``: ``TrustStrategy``), registered by the kind's module."""


def make_strategy(kind: str, name: str, **params: object) -> Strategy:
    """The registered ``kind`` strategy ``name`` built from ``params``, validated.

    An unknown name raises :class:`mdp.registry.UnknownNameError` (listing the known
    ones); an unknown parameter or a bad value raises :class:`InvalidValueError` naming the
    strategy, the parameter, what was expected and what was got.
    """
    cls = REGISTRY.get(kind, name)
    base = BASES.get(kind, Strategy)
    if not (isinstance(cls, type) and issubclass(cls, Strategy) and issubclass(cls, base)):
        what = f"the class {cls.__qualname__}" if isinstance(cls, type) else type(cls).__name__
        raise TypeError(f"{kind} {name!r} is {what}, not a subclass of "
                        f"{base.__module__}.{base.__qualname__}")  # fmt: skip
    allowed = strategy_parameters(cls)
    for key, value in params.items():
        if key not in allowed:
            expected = (
                f"a parameter of {name} ({', '.join(allowed)})"
                if allowed
                else f"no parameter ({name} takes none)"
            )
            raise InvalidValueError(name, key, expected, value)
    return cls(**params)


# ------------------------------------------------------------- axelrod's players


_SOURCE_KEYS = ("inspects_source", "manipulates_source", "manipulates_state")


class AxelrodPlay:
    """One of the ``axelrod`` package's strategies asked for its next move.

    Our histories become its C/D rounds: the player's own moves and its opponent's, one
    pair per round (the caller decides what a round is: ``mentor_agent.trust`` and
    ``observer_agent.honesty``). A fresh player replays the rounds as an ``axelrod.Match``
    plays them, asked for its move each round before the round's moves are recorded (the
    moves recorded are what happened, as axelrod's noise may differ from what it said):
    a strategy that keeps state between moves (a grudge's count, a cycle's position, a
    machine's state) builds it as in a match; recording the moves alone left it at its
    start, so that ForgetfulGrudger played tit-for-tat (an ecosystem review). A
    stochastic one is seeded from the caller's generator first, so a run stays a pure
    function of its master seed. A strategy that cannot be replayed so (it raises on a
    short history) is refused when named.
    """

    def __init__(self, strategy: str) -> None:
        try:
            import axelrod  # the optional extra "axelrod"
        except ImportError:
            raise InvalidValueError(
                "axelrod", "strategy",
                "the axelrod package (pip install 'active-imitation[axelrod]')", strategy,
            ) from None  # fmt: skip
        cls = getattr(axelrod, strategy, None)
        if not (isinstance(cls, type) and issubclass(cls, axelrod.Player)):
            raise InvalidValueError("axelrod", "strategy", "an axelrod.Player class name", strategy)
        self.classifier: dict[str, Any] = dict(cls.classifier)  # type: ignore[attr-defined]
        if any(self.classifier.get(k) for k in _SOURCE_KEYS):
            raise InvalidValueError("axelrod", "strategy", "a strategy that does not inspect or "
                                    "manipulate its opponent", strategy)  # fmt: skip
        self.strategy = strategy
        self._cls = cls
        self._holder = axelrod.Cooperator  # the opponent: only its history is read
        self._C, self._D = axelrod.Action.C, axelrod.Action.D
        import numpy as np

        try:  # a strategy that breaks on a replay breaks here, not in a game's middle
            for own, other in (([True, False, True], [False, True, True]), ([False], [False])):
                self.cooperates(own, other, np.random.default_rng(0))
        except Exception as err:  # its own bug, whatever it raises
            raise InvalidValueError(
                "axelrod", "strategy", "a strategy that can replay recorded rounds "
                f"({type(err).__name__}: {err})"[:300], strategy,
            ) from None  # fmt: skip

    def cooperates(self, own: list[bool], other: list[bool], rng: Any) -> bool:
        """Whether the player's next move is C, after rounds ``own[i]`` / ``other[i]``
        (True = C) were played."""
        if len(own) != len(other):
            raise ValueError("both players' histories must have one move per round")
        player, opponent = self._cls(), self._holder()
        if self.classifier.get("stochastic"):
            player.set_seed(int(rng.integers(2**31 - 1)))
        for mine, theirs in zip(own, other, strict=True):
            m, t = (self._C if mine else self._D), (self._C if theirs else self._D)
            player.strategy(opponent)  # as in a match: its state moves on with each round
            player.update_history(m, t)
            opponent.update_history(t, m)
        return bool(player.strategy(opponent) == self._C)


_P = TypeVar("_P")


def axelrod_class(kind: str, base: type[_P], strategy: str) -> type[_P]:
    """The ``axelrod:<strategy>`` plugin of ``kind``: a subclass of ``base`` (which plays
    ``axelrod_strategy`` through :class:`AxelrodPlay`) naming that strategy; an unknown or
    unfit strategy is a :class:`PluginError` when the name is looked up."""
    try:
        AxelrodPlay(strategy)
    except InvalidValueError as err:
        raise PluginError(kind, f"axelrod:{strategy}", str(err)) from None
    attrs = {"axelrod_strategy": strategy, "__doc__": f"axelrod's {strategy} as {kind}."}
    return type(f"Axelrod{strategy}{kind.title()}", (base,), attrs)
