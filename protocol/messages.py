"""Messages between the world and the agents, as frozen dataclasses.

The same objects travel through both transports: the in-process port hands them to the
brains directly (``ail sim``), the Zenoh port encodes them with msgpack (``ail run``).
They carry only what the receiver may know: states, never actions; the public model of
the domain, never τ to an observer. Agent-to-agent negotiation messages (``Offer``,
``OfferReply``) are here too, since an observer and a mentor speak them directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from mdp.model import BoolArray, FloatArray, IntArray, Transitions
from protocol.errors import (
    InvalidValueError,
    LocalProtocolError,
    check_int,
    check_name,
    check_real,
)


class Reason(StrEnum):
    """Why a mentor answered an offer as it did (OfferReply.reason)."""

    ACCEPTED = "accepted"
    PRICE_TOO_LOW = "price_too_low"  # the re-planned policy does not visit s often enough
    DISTRUST = "distrust"  # the trust strategy declines this observer
    BUSY = "busy"  # already demonstrating for someone this game
    IGNORES_OFFERS = "ignores_offers"  # a control mentor
    TIMEOUT = "timeout"  # no answer before the deadline (set by the asker)
    INVALID = "invalid"  # the offer failed validation


class Outcome(StrEnum):
    """How a contract ended, as the world's ledger settles it."""

    HONORED = "honored"
    CHEATED = "cheated"
    EXPIRED = "expired"  # the mentor never passed s: nothing was owed


@dataclass(frozen=True, eq=False, slots=True)
class PublicModel:
    """What an agent is told about the world at join (DESIGN.md §3).

    States of every role are numbered ``aux * n_cells + cell`` (aux: flag bits held, 0
    in domains without flags), so any agent's state projects to a cell by ``% n_cells``.

    Everything here is public (rewards, terminals, geometry, its own start distribution)
    except ``known``: the rows of τ the agent knows a priori (a mentor's expertise; empty
    for a naive observer). ``support`` is the public geometry: where each (s, a) could
    possibly land, without probabilities.
    """

    domain: str
    role: str
    R: FloatArray
    terminal: BoolArray
    support: Transitions
    start_states: IntArray
    start_probs: FloatArray
    known: Transitions
    known_rows: BoolArray
    cells: IntArray  # (n_cells, 2): (row, col) of every cell index
    cell_bit: IntArray  # (n_cells,): aux bits this role gains on entering each cell
    shape: tuple[int, int]
    gamma: float
    max_steps: int

    @property
    def n_states(self) -> int:
        return int(self.R.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.support.shape[0] // self.R.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    def cell_of(self, s: int) -> int:
        """The cell of any agent's state: every role numbers states ``aux*n_cells + cell``."""
        return int(s) % self.n_cells

    def lift(self, s: int, cell: int) -> int:
        """This role's state after moving from its state ``s`` into ``cell`` (flag bits
        are set deterministically), which maps a mentor's cell path into our states."""
        aux = (int(s) // self.n_cells) | int(self.cell_bit[cell])
        return aux * self.n_cells + int(cell)


@dataclass(frozen=True, slots=True)
class Welcome:
    """World → agent at join: identity, role, the public model, and the agent's seed."""

    run_id: str
    agent: str
    seed: int
    model: PublicModel
    n_games: int
    peers: dict[str, str] = field(default_factory=dict)  # every other agent: its kind
    config: str = ""  # the agent's settings as TOML (an AgentConfig table)
    secret: bytes = b""  # HMAC key: the agent signs its actions and payments with it


@dataclass(frozen=True, slots=True)
class GameStart:
    """World → all agents: a game begins; every agent's start state."""

    game: int
    states: dict[str, int]


@dataclass(frozen=True, slots=True)
class Offer:
    """Observer → mentor: a side payment for passing a cell of the observer's (Alg. 1)."""

    contract_id: str
    game: int
    observer: str
    mentor: str
    s: int  # the state to demonstrate, in the observer's space (Alg. 1: its current one)
    cell: int  # the cell of s: the mentor must pass it
    s_m: int  # the mentor's state when the offer is made
    price: float
    probe: int = 0  # 0 for the first offer of a game, then 1, 2, ...


@dataclass(frozen=True, slots=True)
class OfferReply:
    """Mentor → observer: accept or reject, with a reason (Alg. 2)."""

    contract_id: str
    accepted: bool
    reason: Reason


@dataclass(frozen=True, slots=True)
class Contract:
    """An accepted offer's terms, as the world records them and the FSM tracks them.

    The observer pays ``price`` once the mentor, then at ``s_m``, passes ``cell`` (the
    cell of ``s``, the observer's state to be demonstrated). Invalid terms raise
    ``LocalProtocolError`` naming the field (a decoder turns that into a
    ``RemoteProtocolError``).
    """

    contract_id: str
    observer: str
    mentor: str
    game: int
    s: int
    s_m: int
    price: float
    cell: int

    def __post_init__(self) -> None:
        owner = "Contract"
        try:
            for name in ("contract_id", "observer", "mentor"):
                check_name(owner, name, getattr(self, name))
            for name in ("game", "s", "s_m", "cell"):
                value = check_int(owner, name, getattr(self, name), minimum=0)
                object.__setattr__(self, name, value)
            object.__setattr__(self, "price", check_real(owner, "price", self.price, minimum=0.0))
        except InvalidValueError as err:
            raise LocalProtocolError(
                "invalid Contract", field=err.field, expected=err.expected, got=err.got
            ) from None

    @classmethod
    def of(cls, offer: Offer) -> Contract:
        """The terms of an offer."""
        return cls(offer.contract_id, offer.observer, offer.mentor, offer.game, offer.s,
                   offer.s_m, offer.price, offer.cell)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Negotiated:
    """One offer and its answer, as an observer reports it to the world."""

    offer: Offer
    reply: OfferReply


@dataclass(frozen=True, slots=True)
class GameReady:
    """Agent → world: done with this game's negotiation (observers list their offers)."""

    agent: str
    negotiated: tuple[Negotiated, ...] = ()


@dataclass(frozen=True, slots=True)
class StepRequest:
    """World → agents: everyone's current state; each active agent answers an action."""

    game: int
    t: int
    states: dict[str, int]
    active: tuple[str, ...]
    contracts: tuple[Contract, ...] = ()  # this game's recorded contracts (every step)


@dataclass(frozen=True, slots=True)
class Attestation:
    """World: the mentor of a contract passed the observer's cell at step t."""

    contract_id: str
    t: int


@dataclass(frozen=True, slots=True)
class GameEnd:
    """World → all agents: the game's state-only histories, returns and attestations."""

    game: int
    histories: dict[str, tuple[int, ...]]
    returns: dict[str, float]
    contracts: tuple[Contract, ...] = ()
    attested: tuple[Attestation, ...] = ()
    record: bool = False  # the experiment wants per-state maps after this game


@dataclass(frozen=True, slots=True)
class Transfer:
    """Agent → world: move money to another agent through the ledger."""

    contract_id: str
    payer: str
    payee: str
    amount: float


@dataclass(frozen=True, slots=True)
class GameEndReply:
    """Agent → world: the payments it makes now (an observer honoring a contract)."""

    agent: str
    transfers: tuple[Transfer, ...] = ()
    metrics: dict[str, float] = field(default_factory=dict)  # e.g. VOD and regret at s
    maps: dict[str, tuple[float, ...]] = field(default_factory=dict)  # per-state values


@dataclass(frozen=True, slots=True)
class TransferReceipt:
    """The ledger's answer to one transfer: made, or refused with a reason code."""

    contract_id: str
    payer: str
    accepted: bool
    reason: str = ""  # e.g. not_due, unknown_contract, insufficient_balance


@dataclass(frozen=True, slots=True)
class Settled:
    """The ledger's verdict on one contract."""

    contract: Contract
    outcome: Outcome
    paid: float


@dataclass(frozen=True, slots=True)
class Settlement:
    """World → all agents: how this game's contracts were settled."""

    game: int
    settled: tuple[Settled, ...] = field(default_factory=tuple)
    receipts: tuple[TransferReceipt, ...] = ()


@dataclass(frozen=True, slots=True)
class Action:
    """Agent → world: the action for one step (signed with the agent's secret)."""

    agent: str
    game: int
    t: int
    action: int


@dataclass(frozen=True, slots=True)
class JoinRequest:
    """Agent → world: announce a process for one agent name of the run."""

    agent: str
    kind: str  # "observer" | "mentor" | "both": what the process is willing to be


@dataclass(frozen=True, slots=True)
class Ack:
    """A plain acknowledgement (of a Welcome, a Settlement, a Shutdown, a JoinRequest)."""

    agent: str
    note: str = ""


@dataclass(frozen=True, slots=True)
class Shutdown:
    """World → agents: the run is over; close the session and exit."""

    reason: str = "done"


def empty_transitions(n_rows: int, n_states: int) -> Transitions:
    """An all-zero T (no known rows)."""
    import scipy.sparse as sp

    return sp.csr_array((n_rows, n_states), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class RunStart:
    """World → monitors (on ``world/game``): a (condition, seed) run begins."""

    run_id: str
    experiment: str
    condition: str
    seed: int
    domain: str
    grid: tuple[str, ...]  # the map's grid rows (symbols as in the .map file)
    agents: dict[str, str]  # name -> kind
    n_games: int


@dataclass(frozen=True, slots=True)
class WorldEvent:
    """World → monitors (on ``world/events``): one line of events.jsonl as it happens."""

    run_id: str
    game: int
    kind: str  # offer, accept, reject, contract, attest, transfer, settle, ...
    detail: str  # the event's fields as a JSON object
