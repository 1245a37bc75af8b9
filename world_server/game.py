"""The world's game loop: authoritative, lockstep, transport-agnostic.

Only the world moves agents and samples τ, with its own seeded generator. It hands
agents states (never actions), brokers every offer, records contracts only from a
mentor's own answer, attests demonstrations, books every reward and side payment in the
ledger and settles contracts. It talks to agents only through an ``AgentHub``
(``world_server.ports``), so ``ail sim`` and ``ail run`` run this very loop.

A game has four phases, each in one fixed order whatever the transport:

1. **Negotiation**, in rounds. Every agent hears the GameStart and an observer answers
   with its offers; the world checks each offer against its own state (the observer's
   and the mentor's states, the cell, the price, the probe number), answers the invalid
   ones ``invalid`` itself, and proposes the valid ones to their mentors — all of a
   round's offers to one mentor together, observers in seat order, each observer's
   offers in its own order. A mentor answers each one (Alg. 2); the world records a
   contract only from an acceptance that answers exactly the offer it forwarded (over
   the wire: signed by that mentor, for this run and game), then hands every observer
   the answers to its offers, to which it may reply with further offers (probes of Alg.
   1). An offer whose price its observer's balance cannot cover, less what it has
   promised in the game (its contracts and its offers of the round), is ``invalid``.
   A mentor accepts at most one offer per game (a reference mentor takes the best of a
   round for itself); if it accepts more, the world keeps the first in this order and
   answers the others ``busy``, as it does every offer of a later round.
2. **Steps**, lockstep, until every agent is at a terminal state or ``max_steps``.
3. **Game end**: histories to everyone; observers pay (or cheat).
4. **Settlement** of every contract.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mdp.model import BoolArray, FloatArray, IntArray, SparseMDP
from protocol.messages import (
    MAX_CONTRACT_ID,
    MAX_ID_TAIL,
    MAX_OFFERS_PER_GAME,
    Answer,
    Answers,
    Attestation,
    BadMessage,
    Contract,
    Event,
    GameEnd,
    GameEndReply,
    GameStart,
    Kind,
    Offer,
    OfferReply,
    Proposals,
    Reason,
    Settled,
    Settlement,
    StepRequest,
    Transfer,
    TransferReceipt,
)
from protocol.negotiation import Event as NegotiationEvent
from protocol.negotiation import Negotiation, State, overpays
from world_server.ledger import BALANCE_TOL, Ledger, TransferRefusedError
from world_server.ports import AgentHub

EventSink = Callable[[int, Event], None]
# MAX_OFFERS_PER_GAME: past it an observer's offers are dropped unanswered, which ends its
# negotiation for the game (so a flood cannot keep the world in phase 1)
ID_CHARS = "A-Z a-z 0-9 _ . : -"  # of a contract id after its observer's name and colon
_ID_CHAR = "[A-Za-z0-9_.:-]"  # ID_CHARS, as a regex class
_ID_TAIL = re.compile(rf"{_ID_CHAR}{{1,{MAX_ID_TAIL}}}")
_ID = re.compile(rf"[A-Za-z0-9_.-]+:{_ID_CHAR}{{1,{MAX_ID_TAIL}}}")  # any observer's id


def _loggable_id(cid: str) -> str:
    """A contract id as it may be written into events: as sent if it has an id's form
    (§8.5), else escaped to printable ASCII (a refused transfer's id is the sender's
    text: C1 controls or a bidi override would reach a terminal through events.jsonl,
    whose JSON escapes only C0), within the id's bound."""
    return cid if _ID.fullmatch(cid) else ascii(cid)[1:-1][:MAX_CONTRACT_ID]


MAX_REPORTS = 64
"""Metrics, and maps, one GameEndReply may report (the reference observer: 16 and 7)."""
REPORT_NAME = re.compile(rf"{_ID_CHAR}{{1,64}}")
"""A metric's or a map's name: a column of ``metrics.csv`` / ``states.csv``."""
MAX_REASON = 1000  # characters of a BadMessage's reason
_FLOOD = f"more than {MAX_OFFERS_PER_GAME} offers this game: the rest dropped"

_ANSWER_EVENTS = {True: NegotiationEvent.ACCEPT, False: NegotiationEvent.REJECT}


class WorldDomain(Protocol):
    """What the world needs of a domain (``mdp.domain.Domain`` provides it)."""

    @property
    def max_steps(self) -> int: ...

    def mdp(self, role: str) -> SparseMDP: ...

    def starts(self, role: str) -> tuple[IntArray, FloatArray]: ...

    def project(self, role: str, s: int) -> int: ...

    def lift(self, role: str, s: int, next_cell: int) -> int: ...


def start_states(domain: WorldDomain, role: str, start_role: str) -> tuple[IntArray, FloatArray]:
    """The start distribution of ``role`` when it starts from ``start_role``'s cells."""
    states, probs = domain.starts(start_role or role)
    if start_role and start_role != role:
        cells = [domain.project(start_role, int(s)) for s in states]
        states = np.array([domain.lift(role, c, c) for c in cells], dtype=np.int64)
    return np.asarray(states, dtype=np.int64), np.asarray(probs, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Seat:
    """An agent in the world: its name, its domain role and what it does."""

    name: str
    role: str  # the domain's role (rewards, expertise, state space)
    kind: Kind
    start_role: str = ""  # whose start cells it starts from (default: its role's)
    target: str = "start"  # its offers buy a visit of: "start" its own state, "goal" any
    # what the world enforces of its settings, whoever wrote the agent (PROTOCOL §4.2)
    offers: bool = True  # observer.offers: false, every offer of it is invalid
    ask_only: tuple[str, ...] = ()  # observer.ask_only: the mentors it may offer to
    responds: bool = True  # mentor.responds: false, it must answer ignores_offers


@dataclass(slots=True)
class _RoleDynamics:
    """One role's true MDP, precomputed for fast sampling."""

    mdp: SparseMDP
    cum: FloatArray  # per-row cumulative probabilities, aligned with T.data
    start_states: IntArray
    start_probs: FloatArray
    cell_of: IntArray

    @classmethod
    def build(cls, domain: WorldDomain, role: str, start_role: str) -> _RoleDynamics:
        m = domain.mdp(role)
        T = m.T
        # per-row cumulative sums in one pass: global cumsum minus each row's offset
        total = np.cumsum(T.data, dtype=np.float64)
        lengths = np.diff(T.indptr)
        offsets = np.concatenate(([0.0], total))[T.indptr[:-1]]
        cum = total - np.repeat(offsets, lengths)
        states, probs = start_states(domain, role, start_role)
        cell_of = np.array([domain.project(role, s) for s in range(m.n_states)], dtype=np.int64)
        return cls(m, cum, states, probs, cell_of)

    @property
    def terminal(self) -> BoolArray:
        return self.mdp.terminal

    def sample_start(self, rng: np.random.Generator) -> int:
        if self.start_states.size == 1:
            return int(self.start_states[0])
        return int(rng.choice(self.start_states, p=self.start_probs))

    def sample_next(self, s: int, a: int, rng: np.random.Generator) -> int:
        T = self.mdp.T
        r = a * T.shape[1] + s
        lo, hi = int(T.indptr[r]), int(T.indptr[r + 1])
        u = rng.random() * self.cum[hi - 1]
        k = min(int(np.searchsorted(self.cum[lo:hi], u, side="right")), hi - lo - 1)
        return int(T.indices[lo + k])


@dataclass(slots=True)
class AgentGame:
    """One agent's record of one game (a row of ``games.csv``)."""

    agent: str
    kind: Kind
    role: str
    start_state: int
    end_state: int = -1
    steps: int = 0
    env_return: float = 0.0
    terminal: bool = False
    paid: float = 0.0
    received: float = 0.0
    offers: int = 0
    accepted: int = 0
    honored: int = 0
    cheated: int = 0
    demonstrated: int = 0
    noops: int = 0
    balance: float = 0.0
    metrics: dict[str, float] = field(default_factory=dict)
    maps: dict[str, tuple[float, ...]] = field(default_factory=dict)

    @property
    def net(self) -> float:
        return self.env_return - self.paid + self.received


@dataclass(slots=True)
class WorldStats:
    """Counters of everything the world refused or repaired."""

    noops: int = 0
    bad_offers: int = 0
    bad_replies: int = 0
    bad_reports: int = 0  # metrics or maps of a GameEndReply left out of the results
    refused_transfers: int = 0
    # contracts settled cheated whose payer did send the payment, refused only because its
    # balance could not cover it (an observer that promised more than it had: §8.8)
    insolvent: int = 0
    # acceptances beyond a mentor's one visit a game, answered busy by the world (§8.5)
    overaccepted: int = 0


@dataclass(slots=True)
class _Round:
    """What one game's negotiation has seen so far (the world's own record)."""

    game: int
    states: Mapping[str, int]
    ids: set[str] = field(default_factory=set)  # contract ids used
    made: dict[tuple[str, str], int] = field(default_factory=dict)  # (observer, mentor) -> n
    received: dict[str, int] = field(default_factory=dict)  # offers per observer, any
    busy: set[str] = field(default_factory=set)  # mentors that accepted this game
    contracts: list[Contract] = field(default_factory=list)
    in_round: dict[str, float] = field(default_factory=dict)  # observer -> prices forwarded

    def note(self, o: Offer) -> None:
        """A forwarded offer."""
        self.ids.add(o.contract_id)
        self.made[o.observer, o.mentor] = self.made.get((o.observer, o.mentor), 0) + 1
        self.in_round[o.observer] = self.in_round.get(o.observer, 0.0) + o.price

    def promised(self, observer: str) -> float:
        """What ``observer`` may owe for this game: its contracts' prices and those of
        its offers still in this round (any of them may be accepted)."""
        owed = math.fsum(c.price for c in self.contracts if c.observer == observer)
        return owed + self.in_round.get(observer, 0.0)


@dataclass(slots=True)
class GameState:
    """The game in progress: where everyone is, what was agreed, what is due."""

    game: int
    record: bool
    states: dict[str, int]
    rec: dict[str, AgentGame]
    contracts: tuple[Contract, ...]
    t: int = 0  # steps taken
    histories: dict[str, list[int]] = field(default_factory=dict)
    returns: dict[str, float] = field(default_factory=dict)  # discounted, from t = 0
    attested: dict[str, int] = field(default_factory=dict)  # contract id -> step
    active: list[str] = field(default_factory=list)  # not yet at a terminal state
    settlement: Settlement | None = None


@dataclass(frozen=True, slots=True)
class StepOutcome:
    """What one step did, for the agents that moved in it (an environment's step)."""

    states: dict[str, int]  # every agent's state after the step
    rewards: dict[str, float]  # R(s') of each agent that moved (undiscounted)
    terminated: dict[str, bool]  # it reached a terminal state
    truncated: dict[str, bool]  # max_steps reached first
    attested: tuple[Contract, ...]  # contracts whose mentor reached the cell in this step


class World:
    """The authoritative game loop over one hub of agents."""

    def __init__(
        self,
        domain: WorldDomain,
        seats: Sequence[Seat],
        hub: AgentHub,
        rng: np.random.Generator,
        *,
        run_id: str,
        gamma: float,
        max_steps: int | None = None,
        ledger: Ledger,
        endowment: float,  # the experiment's (ExperimentConfig.endowment): no default here
        on_event: EventSink | None = None,
    ) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        names = [s.name for s in seats]
        if len(set(names)) != len(names):
            raise ValueError(f"agent names must be unique, got {names}")
        self.seats = tuple(seats)
        self.hub = hub
        self.rng = rng
        self.run_id = run_id
        self.gamma = gamma
        self.max_steps = domain.max_steps if max_steps is None else max_steps
        self.ledger = ledger
        self.on_event = on_event
        self.stats = WorldStats()
        # every contract of the current game, as the negotiation state machine tracks it
        self.negotiations: dict[str, Negotiation] = {}
        self._dyn = {
            (s.role, s.start_role): _RoleDynamics.build(domain, s.role, s.start_role) for s in seats
        }
        self._seat = {s.name: s for s in seats}
        self._game: GameState | None = None
        for s in seats:
            if endowment:
                ledger.endow(s.name, endowment)

    def dynamics(self, agent: str) -> _RoleDynamics:
        seat = self._seat[agent]
        return self._dyn[seat.role, seat.start_role]

    def _emit(self, game: int, event: Event) -> None:
        if isinstance(event, BadMessage) and len(event.reason) > MAX_REASON:
            event = BadMessage(event.agent, event.what, event.reason[: MAX_REASON - 3] + "...")
        if self.on_event is not None:
            self.on_event(game, event)

    # -- one game ------------------------------------------------------------------

    def play(self, game: int, *, record: bool = False) -> list[AgentGame]:
        """Play one game to its end and settle it; return one record per agent.

        ``record`` asks the agents for per-state maps after the game (fig3). This is
        :meth:`start_game`, :meth:`step` with the hub's actions until the game is over,
        and :meth:`finish_game`: an environment (``ail.env``) drives the same three.
        """
        self.start_game(game, record=record)
        while (request := self.step_request()) is not None:
            self.step(self.hub.step(request))
        return self.finish_game()

    @property
    def current(self) -> GameState:
        if self._game is None:
            raise RuntimeError("no game in progress: call start_game first")
        return self._game

    def start_game(self, game: int, *, record: bool = False) -> dict[str, int]:
        """Phase 1: sample every start state, negotiate (the hub's agents make and answer
        offers), attest contracts already due at t = 0; every agent's state."""
        states = {s.name: self.dynamics(s.name).sample_start(self.rng) for s in self.seats}
        rec = {s.name: AgentGame(s.name, s.kind, s.role, states[s.name]) for s in self.seats}
        self.negotiations = {}
        contracts = self._negotiate(game, states, rec)
        g = self._game = GameState(game, record, states, rec, contracts)
        g.histories = {a: [s] for a, s in states.items()}
        g.returns = {a: float(self.dynamics(a).mdp.R[s]) for a, s in states.items()}
        self._attest(game, 0, states, contracts, g.attested)
        g.active = [a for a in states if not self.dynamics(a).terminal[states[a]]]
        return dict(states)

    def step_request(self) -> StepRequest | None:
        """The next step's request to the agents, or None once the game is over (every
        agent at a terminal state, or ``max_steps`` steps taken)."""
        g = self.current
        if not g.active or g.t >= self.max_steps:
            return None
        return StepRequest(self.run_id, g.game, g.t, dict(g.states), tuple(g.active))

    def step(self, actions: Mapping[str, int]) -> StepOutcome:
        """Phase 2, one lockstep step: every active agent moves by its action (a missing
        or invalid one is a no-op: it stays), sampled with the world's generator in seat
        order; contracts whose mentor reached the cell are attested."""
        g = self.current
        if self.step_request() is None:
            raise RuntimeError("the game is over: call finish_game")
        moved = list(g.active)
        rewards: dict[str, float] = {}
        discount = self.gamma ** (g.t + 1)
        for a in moved:
            dyn = self.dynamics(a)
            act = actions.get(a)
            if isinstance(act, int | np.integer) and 0 <= act < dyn.mdp.n_actions:
                nxt = dyn.sample_next(g.states[a], int(act), self.rng)
            else:  # a missing or invalid action is a no-op: the agent stays
                nxt = g.states[a]
                g.rec[a].noops += 1
                self.stats.noops += 1
            g.states[a] = nxt
            g.histories[a].append(nxt)
            rewards[a] = float(dyn.mdp.R[nxt])
            g.returns[a] += discount * rewards[a]
        before = set(g.attested)
        g.t += 1
        self._attest(g.game, g.t, g.states, g.contracts, g.attested)
        g.active = [a for a in g.active if not self.dynamics(a).terminal[g.states[a]]]
        terminated = {a: bool(self.dynamics(a).terminal[g.states[a]]) for a in moved}
        truncated = {a: not terminated[a] and g.t >= self.max_steps for a in moved}
        attested = tuple(c for c in g.contracts if c.contract_id in set(g.attested) - before)
        return StepOutcome(dict(g.states), rewards, terminated, truncated, attested)

    def finish_game(self) -> list[AgentGame]:
        """Phases 3 and 4: book the returns, hand out histories and collect payments
        (GameEnd), settle every contract; one record per agent, in seat order."""
        g = self.current
        game, rec, states = g.game, g.rec, g.states
        for a, r in rec.items():
            r.end_state = states[a]
            r.steps = len(g.histories[a]) - 1
            r.env_return = g.returns[a]
            r.terminal = bool(self.dynamics(a).terminal[states[a]])
            self.ledger.reward(a, g.returns[a], game)
        end = GameEnd(
            self.run_id,
            game,
            {a: tuple(h) for a, h in g.histories.items()},
            dict(g.returns),
            g.contracts,
            tuple(Attestation(cid, t) for cid, t in g.attested.items()),
            g.record,
        )
        replies = self.hub.game_end(end)
        for a, reply in replies.items():
            if a in rec:
                rec[a].metrics, rec[a].maps = self._reports(game, a, reply, g.record)
        settlement = self._settle(game, g.contracts, g.attested, replies, rec)
        self.hub.settlement(settlement)
        for a, r in rec.items():
            r.balance = self.ledger.balance(a)
        g.settlement = settlement
        self._game = None
        return [rec[s.name] for s in self.seats]

    # -- negotiation ---------------------------------------------------------------

    def _negotiate(
        self, game: int, states: Mapping[str, int], rec: Mapping[str, AgentGame]
    ) -> tuple[Contract, ...]:
        """Phase 1 (module docstring): rounds of offers, proposals and answers."""
        first = self.hub.game_start(GameStart(self.run_id, game, dict(states)))
        book = _Round(game, states)
        pending = {s.name: first.get(s.name, ()) for s in self.seats if s.kind.observes}
        for s in self.seats:  # a pure mentor's offers: refused, said, never forwarded
            if not s.kind.observes and first.get(s.name):
                self.stats.bad_offers += 1
                self._emit(game, BadMessage(s.name, "offer", f"{len(first[s.name])} offer(s) "
                                            "from a pure mentor, which makes none"))  # fmt: skip
        while any(pending.values()):
            book.in_round.clear()  # last round's refused offers are owed nothing
            # each observer's answers in the order of its offers: one slot per offer,
            # the world's own (invalid) filled now, the forwarded ones from their mentors
            slots: dict[str, list[OfferReply | None]] = {
                obs: [] for obs, offers in pending.items() if offers
            }
            proposals: dict[str, list[Offer]] = {}
            places: dict[str, list[tuple[str, int]]] = {}  # mentor -> (observer, slot)
            capped: set[str] = set()  # past MAX_OFFERS_PER_GAME: not asked again this game
            for observer, offers in pending.items():
                for o in offers:
                    book.received[observer] = book.received.get(observer, 0) + 1
                    if book.received[observer] > MAX_OFFERS_PER_GAME:  # dropped, unanswered
                        capped.add(observer)
                        if book.received[observer] == MAX_OFFERS_PER_GAME + 1:
                            self.stats.bad_offers += 1
                            self._emit(game, BadMessage(observer, "offer", _FLOOD))
                        continue
                    problem = self._offer_problem(observer, o, book)
                    if problem:
                        self.stats.bad_offers += 1
                        self._emit(game, BadMessage(observer, "offer", problem))
                        slots[observer].append(OfferReply(o, False, Reason.INVALID))
                        continue
                    book.note(o)
                    self._emit(game, o)
                    rec[o.observer].offers += 1
                    rec[o.mentor].offers += 1
                    proposals.setdefault(o.mentor, []).append(o)
                    places.setdefault(o.mentor, []).append((observer, len(slots[observer])))
                    slots[observer].append(None)
            got = self.hub.propose(
                {m: Proposals(self.run_id, game, tuple(offers)) for m, offers in proposals.items()}
            )
            for mentor, forwarded in proposals.items():
                checked = self._check_replies(game, mentor, forwarded, got.get(mentor), book)
                for reply, (observer, i) in zip(checked, places[mentor], strict=True):
                    self._record(game, reply, book, rec)
                    slots[observer][i] = reply
            answers = {obs: tuple(r for r in rs if r is not None) for obs, rs in slots.items()}
            again = self.hub.answer(
                {obs: Answers(self.run_id, game, a) for obs, a in answers.items() if a}
            )
            pending = {obs: again.get(obs, ()) for obs, a in answers.items()
                       if a and obs not in capped}  # fmt: skip
        return tuple(book.contracts)

    def _record(
        self, game: int, reply: OfferReply, book: _Round, rec: Mapping[str, AgentGame]
    ) -> None:
        """A checked answer: the event, the state machine, and the contract if accepted."""
        o = reply.offer
        self._emit(game, Answer(o.contract_id, reply.accepted, reply.reason))
        negotiation = Negotiation.open(Contract.of(o))
        if reply.reason is Reason.TIMEOUT:
            negotiation.handle(NegotiationEvent.TIMEOUT)
        else:
            negotiation.handle(_ANSWER_EVENTS[reply.accepted], reason=str(reply.reason))
        if reply.accepted:
            book.busy.add(o.mentor)
            rec[o.observer].accepted += 1
            rec[o.mentor].accepted += 1
            self.negotiations[o.contract_id] = negotiation
            book.contracts.append(negotiation.contract)
            self._emit(game, negotiation.contract)

    def _offer_problem(self, sender: str, o: Offer, book: _Round) -> str:
        """Why an observer's offer is not forwarded ('' if it is)."""
        game, states = book.game, book.states
        if o.observer != sender:
            return f"offer.observer is {o.observer!r}, expected the sender {sender!r}"
        cid, prefix = o.contract_id, f"{sender}:"  # its own ids: none to squat, no forged log
        if not (cid.startswith(prefix) and _ID_TAIL.fullmatch(cid, len(prefix))):
            return (f"offer.contract_id is {cid[:250]!r}, expected '{prefix}' then "
                    f"1-{MAX_ID_TAIL} of {ID_CHARS}")  # fmt: skip
        mentor = self._seat.get(o.mentor)
        if mentor is None or o.mentor == sender or not mentor.kind.mentors:
            return f"offer.mentor {o.mentor!r} is not another agent that mentors"
        seat = self._seat[sender]
        if not seat.offers:
            return "the observer's observer.offers is false: it makes no offers"
        if seat.ask_only and o.mentor not in seat.ask_only:
            return f"offer.mentor {o.mentor!r} is not in observer.ask_only {list(seat.ask_only)}"
        if o.game != game:
            return f"offer.game is {o.game}, expected {game}"
        if o.contract_id in book.ids:
            return f"duplicate contract_id {o.contract_id!r}"
        n_states = self.dynamics(sender).mdp.n_states
        if not 0 <= o.s < n_states:
            return f"offer.s is {o.s!r}, expected a state of the observer in [0, {n_states})"
        if self._seat[sender].target == "start" and o.s != states[sender]:
            return f"offer.s is {o.s}, expected the observer's state {states[sender]}"
        if o.s_m != states[o.mentor]:
            return f"offer.s_m is {o.s_m}, expected the mentor's state {states[o.mentor]}"
        if o.cell != int(self.dynamics(sender).cell_of[o.s]):
            return f"offer.cell is {o.cell}, expected the cell of s"
        if not (np.isfinite(o.price) and o.price > 0):
            return f"offer.price must be a finite number > 0, got {o.price!r}"
        # a promise the observer cannot keep would take the mentor from an honest offer
        # (a mentor takes the best one) and leave it unpaid: the broker checks its credit
        balance, promised = self.ledger.balance(sender), book.promised(sender)
        if o.price > balance - promised + BALANCE_TOL:
            return (f"offer.price {o.price:.6g} is more than {sender} can pay: its balance "
                    f"{balance:.6g} less {promised:.6g} promised this game")  # fmt: skip
        expected_probe = book.made.get((sender, o.mentor), 0)
        if o.probe != expected_probe:
            return f"offer.probe is {o.probe}, expected {expected_probe} (offers so far)"
        return ""

    def _check_replies(
        self,
        game: int,
        mentor: str,
        offers: Sequence[Offer],
        replies: Sequence[OfferReply] | None,
        book: _Round,
    ) -> list[OfferReply]:
        """The mentor's answers, position by position; one that does not answer exactly the
        offer forwarded (or none at all) is a timeout; a second acceptance in one game is
        ``busy`` (a mentor sells one visit per game, whatever it answers)."""
        out: list[OfferReply] = []
        given = list(replies or ())
        if replies is not None and len(given) != len(offers):
            self._bad_reply(game, mentor, f"{len(given)} answers to {len(offers)} offers")
        for i, o in enumerate(offers):
            r = given[i] if i < len(given) else None
            problem = ""
            if r is not None:
                if r.offer != o:
                    problem = f"answer {i} is for other terms than the offer {o.contract_id!r}"
                elif r.accepted != (r.reason is Reason.ACCEPTED):
                    problem = f"answer {i}: accepted={r.accepted} with reason {r.reason}"
                elif r.reason is Reason.TIMEOUT:
                    problem = f"answer {i}: only the world answers {r.reason}"
                elif not self._seat[mentor].responds and r.reason is not Reason.IGNORES_OFFERS:
                    problem = (f"answer {i}: {r.reason} from a mentor whose mentor.responds "
                               f"is false (it answers {Reason.IGNORES_OFFERS})")  # fmt: skip
                if problem:
                    self._bad_reply(game, mentor, problem)
            if r is None or problem:
                r = OfferReply(o, False, Reason.TIMEOUT)
            elif r.accepted and (mentor in book.busy or any(x.accepted for x in out)):
                r = OfferReply(o, False, Reason.BUSY)
                self.stats.overaccepted += 1
            out.append(r)
        return out

    def _reports(
        self, game: int, agent: str, reply: GameEndReply, record: bool
    ) -> tuple[dict[str, float], dict[str, tuple[float, ...]]]:
        """What of ``agent``'s reply goes into the results: its metrics, and its maps when
        the game is recorded, each kept only if well formed (names a column can hold, at
        most :data:`MAX_REPORTS`, a map one value per state of the agent); one agent's
        reports decide nothing of another's, and cannot grow the results without bound."""
        metrics, maps = dict(reply.metrics), dict(reply.maps)
        if not self._well_named(game, agent, "metrics", metrics):
            metrics = {}
        if maps and not record:
            self._bad_report(game, agent, "maps", "maps of a game GameEnd.record did not ask for")
            maps = {}
        n_states = self.dynamics(agent).mdp.n_states
        if not self._well_named(game, agent, "maps", maps):
            maps = {}
        elif short := sorted(k for k, v in maps.items() if len(v) != n_states):
            self._bad_report(game, agent, "maps", f"maps {short[:5]} do not hold one value "
                             f"per state ({n_states})")  # fmt: skip
            maps = {}
        return metrics, maps

    def _well_named(self, game: int, agent: str, what: str, table: Mapping[str, object]) -> bool:
        """At most :data:`MAX_REPORTS` entries, each a :data:`REPORT_NAME` (else said)."""
        if len(table) > MAX_REPORTS:
            self._bad_report(game, agent, what, f"at most {MAX_REPORTS} {what}, got {len(table)}")
            return False
        bad = next((k for k in table if not REPORT_NAME.fullmatch(k)), None)
        if bad is None:
            return True
        self._bad_report(game, agent, what, f"{what} names are 1-64 of {ID_CHARS}, "
                         f"got {bad[:64]!r}")  # fmt: skip
        return False

    def _bad_report(self, game: int, agent: str, what: str, problem: str) -> None:
        self.stats.bad_reports += 1
        self._emit(game, BadMessage(agent, what, problem))

    def _bad_reply(self, game: int, mentor: str, problem: str) -> None:
        self.stats.bad_replies += 1
        self._emit(game, BadMessage(mentor, "replies", problem))

    # -- attestation and settlement ------------------------------------------------

    def _attest(
        self,
        game: int,
        t: int,
        states: Mapping[str, int],
        contracts: Sequence[Contract],
        attested: dict[str, int],
    ) -> None:
        for c in contracts:
            if c.contract_id in attested:
                continue
            if int(self.dynamics(c.mentor).cell_of[states[c.mentor]]) == c.cell:
                attested[c.contract_id] = t
                self.negotiations[c.contract_id].handle(NegotiationEvent.ATTEST, t=t)
                self._emit(game, Attestation(c.contract_id, t))

    def _settle(
        self,
        game: int,
        contracts: Sequence[Contract],
        attested: Mapping[str, int],
        replies: Mapping[str, GameEndReply],
        rec: Mapping[str, AgentGame],
    ) -> Settlement:
        by_id = {c.contract_id: c for c in contracts}
        paid = dict.fromkeys(by_id, 0.0)
        receipts: list[TransferReceipt] = []
        short: set[str] = set()  # contracts a payment was refused for lack of balance
        for seat in self.seats:
            reply = replies.get(seat.name)
            for tr in reply.transfers if reply else ():
                c = by_id.get(tr.contract_id)
                try:
                    self._check_transfer(seat.name, tr, c, attested, paid)
                    assert c is not None  # _check_transfer refuses an unknown contract
                    self.ledger.transfer(tr.payer, tr.payee, float(tr.amount), game, c.contract_id)
                except TransferRefusedError as err:
                    # named after its sender: a transfer in another's name says nothing
                    # of that agent (it signed nothing), so no receipt may name it
                    receipt = TransferReceipt(
                        _loggable_id(tr.contract_id), seat.name, False, err.reason
                    )
                    receipts.append(receipt)
                    self.stats.refused_transfers += 1
                    if err.reason == "insufficient_balance":
                        short.add(tr.contract_id)
                    self._emit(game, receipt)
                    continue
                receipts.append(TransferReceipt(c.contract_id, tr.payer, True))
                paid[c.contract_id] += float(tr.amount)
                rec[c.observer].paid += float(tr.amount)
                rec[c.mentor].received += float(tr.amount)
                self._emit(game, tr)
        settled = []
        for c in contracts:
            negotiation = self.negotiations[c.contract_id]
            if c.contract_id in attested:  # due: PAY if paid in full, else SETTLE_UNPAID
                state = negotiation.settle(paid[c.contract_id])
                rec[c.mentor].demonstrated += 1
            else:
                state = negotiation.handle(NegotiationEvent.EXPIRE)
            if state is State.HONORED:
                rec[c.observer].honored += 1
                rec[c.mentor].honored += 1
            elif state is State.CHEATED:
                rec[c.observer].cheated += 1
                rec[c.mentor].cheated += 1
                self.stats.insolvent += c.contract_id in short
            verdict = Settled(c, state, paid[c.contract_id])
            settled.append(verdict)
            self._emit(game, verdict)
        return Settlement(self.run_id, game, tuple(settled), tuple(receipts))

    @staticmethod
    def _check_transfer(
        sender: str,
        tr: Transfer,
        c: Contract | None,
        attested: Mapping[str, int],
        paid: Mapping[str, float],
    ) -> None:
        """Refuse (TransferRefusedError) a transfer the contract does not call for."""
        if tr.payer != sender:
            raise TransferRefusedError("not_payer", "a transfer must come from its payer")
        if c is None:
            raise TransferRefusedError("unknown_contract", f"{tr.contract_id!r}")
        if (tr.payer, tr.payee) != (c.observer, c.mentor):
            raise TransferRefusedError("wrong_parties", "payer/payee differ from the contract")
        if c.contract_id not in attested:
            raise TransferRefusedError("not_due", "the mentor never passed the cell")
        if overpays(paid[c.contract_id] + tr.amount, c.price):
            raise TransferRefusedError("overpayment", f"price is {c.price:.6g}")
