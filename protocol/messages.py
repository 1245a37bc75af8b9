"""Every message of the protocol (docs/PROTOCOL.md §4), as msgspec Structs: the schema is the type.

Each message is a frozen ``msgspec.Struct`` with ``forbid_unknown_fields`` and a tag (its
class name, in the body's ``type`` field), so msgspec's decoder validates a peer's bytes as
it parses them and names the failing path. Constraints that the type alone cannot say
are ``Annotated`` metadata (:data:`NonNegInt`, :data:`Finite`, :data:`Money`); numpy
arrays and CSR matrices (the public model) travel as documented maps and are checked by
the codec's hooks (``protocol.codec``).

Messages carry only what the receiver may know: states, never actions; the public model,
never τ to an observer. Everything an agent signs carries the run and the game it belongs
to (``run_id``, ``game``), so no signed message replays into another run or game.
Construction in Python does not validate (msgspec validates on decode), except a
PublicModel's arrays against each other; the world and the agents only build messages
from values they computed or already validated.
"""

from __future__ import annotations

import sys
from enum import StrEnum
from typing import Annotated, Any, Final

import msgspec
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from protocol import keys
from protocol.errors import field_error
from protocol.negotiation import State

__all__ = [
    "MAX_CONTRACT_ID",
    "MAX_ID_TAIL",
    "MAX_OFFERS_PER_GAME",
    "MESSAGES",
    "Ack",
    "Action",
    "Answer",
    "Answers",
    "Attestation",
    "BadMessage",
    "Batch",
    "BatchItem",
    "BatchReply",
    "Contract",
    "ContractId",
    "Event",
    "Finite",
    "GameEnd",
    "GameEndReply",
    "GameStart",
    "JoinRequest",
    "Joined",
    "Kind",
    "Message",
    "Money",
    "Name",
    "NonNegInt",
    "Offer",
    "OfferReply",
    "Offers",
    "Proposals",
    "PublicModel",
    "Reason",
    "Replies",
    "RunStart",
    "Settled",
    "Settlement",
    "Shutdown",
    "StepRequest",
    "Transfer",
    "TransferReceipt",
    "Welcome",
    "WorldEvent",
]

_MAX: Final = sys.float_info.max
NonNegInt = Annotated[int, msgspec.Meta(ge=0)]
"""Games, steps, states, cells, probes: ints >= 0 (a bool is never an int on the wire)."""
Seed = Annotated[int, msgspec.Meta(ge=0)]  # a uint64 (msgpack carries up to 2**64 - 1)
Finite = Annotated[float, msgspec.Meta(ge=-_MAX, le=_MAX)]
"""A float that is neither NaN nor ±inf (the bounds reject both; an int is accepted)."""
Money = Annotated[float, msgspec.Meta(ge=0.0, le=_MAX)]
"""A finite amount >= 0."""
MAX_OFFERS_PER_GAME: Final = 64
"""Offers an observer may send in one game, valid or not (the world drops the rest); so
no payer has more contracts in a game, and no ``GameEndReply`` carries more transfers."""
MAX_ID_TAIL: Final = 200
"""A contract id is its observer's name, ``:`` and 1 to this many characters (the world
checks which, docs/PROTOCOL.md §8.5)."""
MAX_CONTRACT_ID: Final = keys.MAX_NAME_LENGTH + 1 + MAX_ID_TAIL
Name = Annotated[str, msgspec.Meta(max_length=keys.MAX_NAME_LENGTH)]
"""An agent's name where an agent writes one: no longer than a seat's name can be (what
the world echoes into its events and settlements stays bounded)."""
ContractId = Annotated[str, msgspec.Meta(max_length=MAX_CONTRACT_ID)]
"""A contract id (its form is checked by the world); bounded, like :data:`Name`."""
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
Transitions = sp.csr_array


class Kind(StrEnum):
    """What an agent is: an observer learns and buys, a mentor sells, both does both."""

    OBSERVER = "observer"
    MENTOR = "mentor"
    BOTH = "both"

    @property
    def observes(self) -> bool:
        return self is not Kind.MENTOR

    @property
    def mentors(self) -> bool:
        return self is not Kind.OBSERVER

    def hosts(self, kind: Kind) -> bool:
        """A process started as ``self`` can host an agent of ``kind`` (an observer or a
        mentor process can host a both-agent)."""
        return self is kind or kind is Kind.BOTH


class Reason(StrEnum):
    """Why an offer was answered as it was (``OfferReply.reason``)."""

    ACCEPTED = "accepted"
    PRICE_TOO_LOW = "price_too_low"  # the re-planned policy does not visit s often enough
    DISTRUST = "distrust"  # the mentor's trust strategy declines this observer
    BUSY = "busy"  # the mentor already accepted another offer this game
    IGNORES_OFFERS = "ignores_offers"  # a control mentor (setting responds = false)
    TIMEOUT = "timeout"  # no valid answer in time (set by the world, never by a mentor)
    INVALID = "invalid"  # the offer broke a rule (the world's checks, or the mentor's own)


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag=True, tag_field="type"):
    """Base of every wire message: frozen, no unknown fields, tagged by its class name."""


# ------------------------------------------------------------------- join and run


class JoinRequest(Message, frozen=True, omit_defaults=True):
    """Agent → world, the query on its own ``world/join/<name>`` key: seat me."""

    agent: str
    kind: Kind  # what this process can host
    #: an agent host's batch key (docs/PROTOCOL.md §2, §8.11): ``agent/<batch>/batch``
    #: serves this agent's control requests together with its other agents'; the name of
    #: one agent of the host (that agent's own join names itself). "" (the default):
    #: every request goes to this agent's own control key
    batch: str = ""


class Joined(Message, frozen=True):
    """World → agent, the reply to its join: seated, and the key it signs with.

    A query's reply reaches only the querier, so the secret never crosses a key that
    another process could read (docs/PROTOCOL.md §6).
    """

    agent: str
    secret: bytes


class PublicModel(Message, frozen=True, eq=False):
    """What an agent is told about the world (docs/DESIGN.md §3), inside its Welcome.

    States of every role are numbered ``aux * n_cells + cell`` (aux: flag bits held, 0 in
    domains without flags), so any agent's state projects to a cell by ``% n_cells``.
    Everything is public (rewards, terminals, geometry, its own start distribution) except
    ``known``: the rows of τ the agent knows a priori (a mentor's expertise; none for a
    naive observer). ``support`` is the geometry: where each (s, a) could land, without
    probabilities.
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
    shape: tuple[NonNegInt, NonNegInt]
    gamma: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
    max_steps: NonNegInt

    def __post_init__(self) -> None:
        """The arrays describe one model (S states, A actions, C cells, S = aux·C): a
        decoded model an agent could index out of range is refused at its field, not
        met as an IndexError in the brain (PROTOCOL §7: a peer's bytes never crash it)."""
        S = int(self.R.shape[0]) if self.R.ndim == 1 else 0
        C = int(self.cells.shape[0]) if self.cells.ndim == 2 else 0
        if S == 0 or self.terminal.shape != (S,):
            raise field_error("R", f"R and terminal of one length >= 1, got shapes "
                              f"{self.R.shape} and {self.terminal.shape}")  # fmt: skip
        rows, cols = self.support.shape
        if cols != S or rows == 0 or rows % S:
            raise field_error("support", f"shape (A*{S}, {S}), got {(rows, cols)}")
        if self.known.shape != (rows, cols) or self.known_rows.shape != (rows,):
            raise field_error("known", f"known {(rows, cols)} and known_rows ({rows},), got "
                              f"{self.known.shape} and {self.known_rows.shape}")  # fmt: skip
        if C == 0 or self.cells.shape[1] != 2 or S % C or self.cell_bit.shape != (C,):
            raise field_error("cells", f"cells (C, 2) and cell_bit (C,), C >= 1 dividing "
                              f"{S}, got {self.cells.shape} and {self.cell_bit.shape}")  # fmt: skip
        h, w = self.shape
        if ((self.cells < 0) | (self.cells >= np.array([h, w]))).any():
            raise field_error("cells", f"(row, col) inside the {h}x{w} grid")
        if (self.cell_bit < 0).any() or (self.cell_bit >= S // C).any():
            raise field_error("cell_bit", f"flag bits in [0, {S // C})")
        n = self.start_states.shape
        if len(n) != 1 or n[0] == 0 or self.start_probs.shape != n:
            raise field_error("start_states", f"start_states and start_probs of one length "
                              f">= 1, got {n} and {self.start_probs.shape}")  # fmt: skip
        if (self.start_states < 0).any() or (self.start_states >= S).any():
            raise field_error("start_states", f"states in [0, {S})")
        p = self.start_probs
        if not (np.isfinite(p).all() and (p >= 0).all() and abs(p.sum() - 1.0) < 1e-6):
            raise field_error("start_probs", "finite probabilities >= 0 summing to 1")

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


class Welcome(Message, frozen=True):
    """World → agent, once per (condition, seed): who it is, what it knows, how it plays.

    ``config`` is the agent's settings table (``agent.settings.AgentConfig``, every key
    documented in docs/PROTOCOL.md §4.2), validated by the agent before it plays.
    """

    run_id: str
    agent: str
    seed: Seed
    model: PublicModel
    n_games: NonNegInt
    peers: dict[str, Kind]  # every other agent: its kind
    config: dict[str, Any]


class RunStart(Message, frozen=True):
    """World → monitors (``world/game``): a (condition, seed) run begins."""

    run_id: str
    experiment: str
    condition: str
    seed: Seed
    domain: str
    map_text: str  # the domain's .map file (docs/MAPS.md): draw it without a second parser
    agents: dict[str, Kind]
    roles: dict[str, str]  # agent -> its domain role
    n_games: NonNegInt


# ------------------------------------------------------------------ negotiation


class Offer(Message, frozen=True):
    """Observer → world → mentor: a side payment for passing a cell (Alg. 1)."""

    contract_id: ContractId
    game: NonNegInt
    observer: Name
    mentor: Name
    s: NonNegInt  # the state to demonstrate, in the observer's space
    cell: NonNegInt  # the cell of s: the mentor must pass it
    s_m: NonNegInt  # the mentor's state when the offer is made
    price: Money
    probe: NonNegInt = 0  # 0 for the first offer to this mentor this game, then 1, 2, ...


class OfferReply(Message, frozen=True):
    """A mentor's answer to one offer (Alg. 2), with the offer's terms it answers.

    Inside a mentor's signed ``Replies`` these are the mentor's word; inside the world's
    ``Answers`` the world gives ``timeout`` (no valid answer in time) and ``invalid`` (an
    offer it did not forward) itself.
    """

    offer: Offer
    accepted: bool
    reason: Reason


class Offers(Message, frozen=True):
    """Agent → world, signed: its offers now (the reply to GameStart and to Answers)."""

    run_id: str
    game: NonNegInt
    agent: Name
    offers: tuple[Offer, ...] = ()


class Proposals(Message, frozen=True):
    """World → mentor: this round's offers to it, in the world's order."""

    run_id: str
    game: NonNegInt
    offers: tuple[Offer, ...]


class Replies(Message, frozen=True):
    """Mentor → world, signed: one answer per proposed offer, in the same order."""

    run_id: str
    game: NonNegInt
    agent: Name
    replies: tuple[OfferReply, ...]


class Answers(Message, frozen=True):
    """World → observer: the answers to its offers of this round, in its order."""

    run_id: str
    game: NonNegInt
    replies: tuple[OfferReply, ...]


class Contract(Message, frozen=True):
    """An accepted offer's terms, as the world records them (from a verified reply)."""

    contract_id: ContractId
    observer: Name
    mentor: Name
    game: NonNegInt
    s: NonNegInt
    s_m: NonNegInt
    price: Money
    cell: NonNegInt

    @classmethod
    def of(cls, offer: Offer) -> Contract:
        """The terms of an offer."""
        return cls(offer.contract_id, offer.observer, offer.mentor, offer.game, offer.s,
                   offer.s_m, offer.price, offer.cell)  # fmt: skip


# ------------------------------------------------------------------------ a game


class GameStart(Message, frozen=True):
    """World → every agent: a game begins; every agent's start state."""

    run_id: str
    game: NonNegInt
    states: dict[str, NonNegInt]


class StepRequest(Message, frozen=True):
    """World → everyone (published on ``world/states``): every agent's current state.

    Each agent named in ``active`` answers by publishing its signed Action.
    """

    run_id: str
    game: NonNegInt
    t: NonNegInt
    states: dict[str, NonNegInt]
    active: tuple[str, ...]


class Action(Message, frozen=True):
    """Agent → world (published on ``agent/<name>/act``), signed: its move at step t."""

    run_id: str
    game: NonNegInt
    t: NonNegInt
    agent: Name
    action: int


class Attestation(Message, frozen=True):
    """World: the mentor of a contract passed the contract's cell at step t."""

    contract_id: ContractId
    t: NonNegInt


class GameEnd(Message, frozen=True):
    """World → every agent: the game's state-only histories, returns and attestations."""

    run_id: str
    game: NonNegInt
    histories: dict[str, tuple[NonNegInt, ...]]
    returns: dict[str, Finite]
    contracts: tuple[Contract, ...] = ()
    attested: tuple[Attestation, ...] = ()
    record: bool = False  # the experiment wants per-state maps in the reply


class Transfer(Message, frozen=True):
    """A payment through the ledger; it travels inside its payer's signed GameEndReply."""

    contract_id: ContractId
    payer: Name
    payee: Name
    amount: Money


class GameEndReply(Message, frozen=True):
    """Agent → world, signed: the payments it makes now, and what it reports."""

    run_id: str
    game: NonNegInt
    agent: Name
    transfers: Annotated[tuple[Transfer, ...], msgspec.Meta(max_length=MAX_OFFERS_PER_GAME)] = ()
    metrics: dict[str, float] = {}  # e.g. VOD and regret at s (NaN or inf allowed)
    maps: dict[str, tuple[float, ...]] = {}  # per-state values (fig3; NaN or inf allowed)


class TransferReceipt(Message, frozen=True):
    """The ledger's answer to one transfer: made, or refused with a reason code."""

    contract_id: ContractId
    payer: Name
    accepted: bool
    reason: str = ""  # e.g. not_due, unknown_contract, insufficient_balance


class Settled(Message, frozen=True):
    """The ledger's verdict on one contract: HONORED, CHEATED or EXPIRED."""

    contract: Contract
    outcome: State
    paid: Money


class Settlement(Message, frozen=True):
    """World → every agent: how this game's contracts were settled."""

    run_id: str
    game: NonNegInt
    settled: tuple[Settled, ...] = ()
    receipts: tuple[TransferReceipt, ...] = ()


class BatchItem(Message, frozen=True):
    """One agent's part of a :class:`Batch` or :class:`BatchReply`: the exact bytes its own
    control query (or the reply to it) would carry; in a reply, ``error`` says that
    ``data`` is an ``Error`` envelope (what ``reply_err`` would have carried)."""

    agent: str
    data: bytes
    error: bool = False


class Batch(Message, frozen=True):
    """World → an agent host, the query on ``agent/<lead>/batch``: control requests to
    several of its agents at once (docs/PROTOCOL.md §8.11). Each item is answered as if
    it had come on that agent's own control key; the answers come back as
    :class:`BatchReply` replies on the same key."""

    items: tuple[BatchItem, ...]


class BatchReply(Message, frozen=True):
    """Host → world, a reply to a :class:`Batch`: some or all of its agents' replies, in
    the order asked (a host splits them over several replies when they are large)."""

    items: tuple[BatchItem, ...]


class Ack(Message, frozen=True):
    """A plain acknowledgement (of a Welcome, a Settlement, a Shutdown)."""

    agent: str
    note: str = ""


class Shutdown(Message, frozen=True):
    """World → every agent: the run is over; acknowledge, then close and exit 0."""

    reason: str = "done"


# ------------------------------------------------------------------ world events


class Answer(Message, frozen=True):
    """Event: how an offer was answered (by its mentor, or by the world: timeout, invalid)."""

    contract_id: ContractId
    accepted: bool
    reason: Reason


class BadMessage(Message, frozen=True):
    """Event: the world dropped something an agent sent (why, in words)."""

    agent: str
    what: str
    reason: str


Event = Offer | Answer | Contract | Attestation | Transfer | TransferReceipt | Settled | BadMessage
"""What happens in a game, as the world records it (one line of ``events.jsonl`` each)."""


class WorldEvent(Message, frozen=True):
    """World → monitors (``world/events``): one event as it happens."""

    run_id: str
    game: NonNegInt
    event: Event


MESSAGES: Final[tuple[type[Message], ...]] = (
    JoinRequest, Joined, PublicModel, Welcome, RunStart, Offer, OfferReply, Offers, Proposals,
    Replies, Answers, Contract, GameStart, StepRequest, Action, Attestation, GameEnd, Transfer,
    GameEndReply, TransferReceipt, Settled, Settlement, BatchItem, Batch, BatchReply, Ack,
    Shutdown, Answer, BadMessage, WorldEvent,
)  # fmt: skip
"""Every message type defined here (the codec adds ``Error``)."""
