"""The world's game loop: authoritative, lockstep, transport-agnostic.

Only the world moves agents and samples τ, with its own seeded generator. It hands
agents states (never actions), records contracts, attests demonstrations, books every
reward and side payment in the ledger and settles contracts. It talks to agents only
through an ``AgentHub`` (``world_server.ports``), so ``ail sim`` and ``ail run`` run this
very loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from mdp.model import BoolArray, FloatArray, IntArray, SparseMDP
from protocol.errors import LocalProtocolError
from protocol.messages import (
    Attestation,
    Contract,
    GameEnd,
    GameEndReply,
    GameReady,
    GameStart,
    Offer,
    OfferReply,
    Outcome,
    Reason,
    Settled,
    Settlement,
    StepRequest,
    TransferReceipt,
)
from protocol.negotiation import PAY_TOL, Event, Negotiation
from world_server.ledger import Ledger, TransferRefusedError
from world_server.ports import AgentHub

EventSink = Callable[[dict[str, Any]], None]


def _answer_event(reply: OfferReply) -> Event:
    """The negotiation event of a mentor's answer (a timeout is its own event)."""
    if reply.accepted:
        return Event.ACCEPT
    return Event.TIMEOUT if reply.reason is Reason.TIMEOUT else Event.REJECT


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
    kind: str  # "observer" | "mentor" | "both"
    start_role: str = ""  # whose start cells it starts from (default: its role's)
    target: str = "start"  # its offers buy a visit of: "start" its own state, "goal" any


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
    kind: str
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
    bad_reports: int = 0
    refused_transfers: int = 0
    counts: dict[str, int] = field(default_factory=dict)


class World:
    """The authoritative game loop over one hub of agents."""

    def __init__(
        self,
        domain: WorldDomain,
        seats: Sequence[Seat],
        hub: AgentHub,
        rng: np.random.Generator,
        *,
        gamma: float,
        max_steps: int | None = None,
        ledger: Ledger,
        endowment: float = 0.0,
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
        for s in seats:
            if endowment:
                ledger.endow(s.name, endowment)

    def dynamics(self, agent: str) -> _RoleDynamics:
        seat = self._seat[agent]
        return self._dyn[seat.role, seat.start_role]

    def _emit(self, game: int, kind: str, **fields: Any) -> None:
        self.stats.counts[kind] = self.stats.counts.get(kind, 0) + 1
        if self.on_event is not None:
            self.on_event({"game": game, "type": kind, **fields})

    # -- one game ------------------------------------------------------------------

    def play(self, game: int, *, record: bool = False) -> list[AgentGame]:
        """Play one game to its end and settle it; return one record per agent.

        ``record`` asks the agents for per-state maps after the game (fig3).
        """
        states = {s.name: self.dynamics(s.name).sample_start(self.rng) for s in self.seats}
        rec = {s.name: AgentGame(s.name, s.kind, states[s.name]) for s in self.seats}
        ready = self.hub.game_start(GameStart(game, dict(states)))
        self.negotiations = {}
        contracts = self._record_contracts(game, states, ready, rec)

        histories = {a: [s] for a, s in states.items()}
        returns = {a: float(self.dynamics(a).mdp.R[s]) for a, s in states.items()}
        attested: dict[str, int] = {}
        self._attest(game, 0, states, contracts, attested)
        active = [a for a in states if not self.dynamics(a).terminal[states[a]]]
        for t in range(self.max_steps):
            if not active:
                break
            actions = self.hub.step(StepRequest(game, t, dict(states), tuple(active), contracts))
            discount = self.gamma ** (t + 1)
            for a in active:
                dyn = self.dynamics(a)
                act = actions.get(a)
                if isinstance(act, int | np.integer) and 0 <= act < dyn.mdp.n_actions:
                    nxt = dyn.sample_next(states[a], int(act), self.rng)
                else:  # a missing or invalid action is a no-op: the agent stays
                    nxt = states[a]
                    rec[a].noops += 1
                    self.stats.noops += 1
                states[a] = nxt
                histories[a].append(nxt)
                returns[a] += discount * float(dyn.mdp.R[nxt])
            self._attest(game, t + 1, states, contracts, attested)
            active = [a for a in active if not self.dynamics(a).terminal[states[a]]]

        for a, r in rec.items():
            r.end_state = states[a]
            r.steps = len(histories[a]) - 1
            r.env_return = returns[a]
            r.terminal = bool(self.dynamics(a).terminal[states[a]])
            self.ledger.reward(a, returns[a], game)

        end = GameEnd(
            game,
            {a: tuple(h) for a, h in histories.items()},
            dict(returns),
            contracts,
            tuple(Attestation(cid, t) for cid, t in attested.items()),
            record,
        )
        replies = self.hub.game_end(end)
        for a, reply in replies.items():
            if a in rec:
                rec[a].metrics = dict(reply.metrics)
                rec[a].maps = dict(reply.maps)
        settlement = self._settle(game, contracts, attested, replies, rec)
        self.hub.settlement(settlement)
        for a, r in rec.items():
            r.balance = self.ledger.balance(a)
        return [rec[s.name] for s in self.seats]

    # -- negotiation, attestation, settlement --------------------------------------

    def _record_contracts(
        self,
        game: int,
        states: Mapping[str, int],
        ready: Mapping[str, GameReady],
        rec: Mapping[str, AgentGame],
    ) -> tuple[Contract, ...]:
        contracts: list[Contract] = []
        seen: set[str] = set()
        for seat in self.seats:
            report = ready.get(seat.name)
            if report is None:
                continue
            for n in report.negotiated:
                o, reply = n.offer, n.reply
                problem = self._offer_problem(game, seat.name, states, o, seen)
                terms: Contract | None = None
                if not problem:
                    try:
                        terms = Contract.of(o)
                    except LocalProtocolError as err:
                        problem = str(err)
                if problem or terms is None:
                    self.stats.bad_reports += 1
                    self._emit(game, "bad_report", agent=seat.name, reason=problem)
                    continue
                seen.add(o.contract_id)
                negotiation = Negotiation.open(terms)
                self._emit(
                    game,
                    "offer",
                    contract_id=o.contract_id,
                    observer=o.observer,
                    mentor=o.mentor,
                    s=o.s,
                    cell=o.cell,
                    s_m=o.s_m,
                    price=o.price,
                    probe=o.probe,
                )
                rec[o.observer].offers += 1
                rec[o.mentor].offers += 1
                kind = "accept" if reply.accepted else "reject"
                self._emit(game, kind, contract_id=o.contract_id, reason=str(reply.reason))
                negotiation.handle(_answer_event(reply), reason=str(reply.reason))
                if reply.accepted:
                    rec[o.observer].accepted += 1
                    rec[o.mentor].accepted += 1
                    self.negotiations[terms.contract_id] = negotiation
                    contracts.append(terms)
                    self._emit(
                        game,
                        "contract",
                        contract_id=terms.contract_id,
                        observer=terms.observer,
                        mentor=terms.mentor,
                        cell=terms.cell,
                        price=terms.price,
                    )
        return tuple(contracts)

    def _offer_problem(
        self, game: int, reporter: str, states: Mapping[str, int], o: Offer, seen: set[str]
    ) -> str:
        """Why a reported offer cannot be recorded ('' if it can)."""
        if o.observer != reporter:
            return f"offer.observer is {o.observer!r}, expected the reporter {reporter!r}"
        if o.mentor not in self._seat or o.mentor == reporter:
            return f"offer.mentor {o.mentor!r} is not another agent"
        if o.game != game:
            return f"offer.game is {o.game}, expected {game}"
        if o.contract_id in seen:
            return f"duplicate contract_id {o.contract_id!r}"
        n_states = self.dynamics(reporter).mdp.n_states
        if not (isinstance(o.s, int) and 0 <= o.s < n_states):
            return f"offer.s is {o.s!r}, expected a state of the observer in [0, {n_states})"
        if self._seat[reporter].target == "start" and o.s != states[reporter]:
            return f"offer.s is {o.s}, expected the observer's state {states[reporter]}"
        if o.s_m != states[o.mentor]:
            return f"offer.s_m is {o.s_m}, expected the mentor's state {states[o.mentor]}"
        if o.cell != int(self.dynamics(reporter).cell_of[o.s]):
            return f"offer.cell is {o.cell}, expected the cell of s"
        if not (isinstance(o.price, float | int) and math.isfinite(o.price) and o.price > 0):
            return f"offer.price must be a finite number > 0, got {o.price!r}"
        return ""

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
                self.negotiations[c.contract_id].handle(Event.ATTEST, t=t)
                self._emit(game, "attest", contract_id=c.contract_id, mentor=c.mentor, t=t)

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
        for seat in self.seats:
            reply = replies.get(seat.name)
            for tr in reply.transfers if reply else ():
                c = by_id.get(tr.contract_id)
                try:
                    if tr.payer != seat.name:
                        raise TransferRefusedError(
                            "not_payer", "a transfer must come from its payer"
                        )
                    if c is None:
                        raise TransferRefusedError("unknown_contract", f"{tr.contract_id!r}")
                    if (tr.payer, tr.payee) != (c.observer, c.mentor):
                        raise TransferRefusedError(
                            "wrong_parties", "payer/payee differ from the contract"
                        )
                    if c.contract_id not in attested:
                        raise TransferRefusedError("not_due", "the mentor never passed the cell")
                    if paid[c.contract_id] + tr.amount > c.price + PAY_TOL:
                        raise TransferRefusedError("overpayment", f"price is {c.price:.6g}")
                    self.ledger.transfer(tr.payer, tr.payee, float(tr.amount), game, c.contract_id)
                except TransferRefusedError as err:
                    receipts.append(TransferReceipt(tr.contract_id, tr.payer, False, err.reason))
                    self.stats.refused_transfers += 1
                    self._emit(
                        game,
                        "transfer_refused",
                        contract_id=tr.contract_id,
                        payer=tr.payer,
                        reason=err.reason,
                        detail=err.detail,
                    )
                    continue
                receipts.append(TransferReceipt(c.contract_id, tr.payer, True))
                paid[c.contract_id] += float(tr.amount)
                rec[c.observer].paid += float(tr.amount)
                rec[c.mentor].received += float(tr.amount)
                self._emit(
                    game,
                    "transfer",
                    contract_id=c.contract_id,
                    payer=tr.payer,
                    payee=tr.payee,
                    amount=float(tr.amount),
                )
        settled = []
        for c in contracts:
            negotiation = self.negotiations[c.contract_id]
            if c.contract_id in attested:  # due: PAY if paid in full, else SETTLE_UNPAID
                state = negotiation.settle(paid[c.contract_id])
                rec[c.mentor].demonstrated += 1
            else:
                state = negotiation.handle(Event.EXPIRE)
            outcome = Outcome(state.value)
            if outcome is Outcome.HONORED:
                rec[c.observer].honored += 1
                rec[c.mentor].honored += 1
            elif outcome is Outcome.CHEATED:
                rec[c.observer].cheated += 1
                rec[c.mentor].cheated += 1
            settled.append(Settled(c, outcome, paid[c.contract_id]))
            self._emit(
                game,
                "settle",
                contract_id=c.contract_id,
                outcome=str(outcome),
                paid=paid[c.contract_id],
            )
        return Settlement(game, tuple(settled), tuple(receipts))
