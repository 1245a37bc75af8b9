"""The world's bank: a double-entry ledger of every reward and side payment.

Every entry moves an amount from one account to another, so the sum of all balances is
zero (the ``world`` account is the environment: it pays rewards and receives penalties):
every entry is exact, the balances are floats, so their sum is zero up to rounding
(|total| of the order of 1e-16 times the largest amounts moved). Only the payer can move
its own money, and the world checks every transfer against the contract it settles.
Entries are appended to a JSON-lines file as they are made (through a sink the results
writer flushes per game), so a crashed run keeps its ledger.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from protocol.keys import WORLD  # the world's account is the world's reserved name

BALANCE_TOL = 1e-12  # a payment may exceed the balance by this much (float rounding)


class TransferRefusedError(ValueError):
    """A transfer the ledger will not make; ``reason`` is a stable code for the wire."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, slots=True)
class Entry:
    """One movement of ``amount`` from ``payer`` to ``payee``."""

    seq: int
    game: int
    kind: str  # "endowment" | "reward" | "side_payment"
    payer: str
    payee: str
    amount: float
    contract_id: str = ""


class Ledger:
    """Balances plus the append-only list of entries that produced them."""

    def __init__(
        self, accounts: Iterable[str], *, sink: Callable[[Entry], None] | None = None
    ) -> None:
        self._balances: dict[str, float] = {WORLD: 0.0}
        for a in accounts:
            if a == WORLD or a in self._balances:
                raise ValueError(f"account name {a!r} is reserved or duplicated")
            self._balances[a] = 0.0
        self._entries: list[Entry] = []
        self._sink = sink

    # -- reading -------------------------------------------------------------------

    def balance(self, account: str) -> float:
        return self._balances[account]

    @property
    def balances(self) -> dict[str, float]:
        return dict(self._balances)

    @property
    def entries(self) -> tuple[Entry, ...]:
        return tuple(self._entries)

    def __iter__(self) -> Iterator[Entry]:
        return iter(self._entries)

    def total(self) -> float:
        """Sum of all balances: zero up to rounding, by construction."""
        return math.fsum(self._balances.values())

    # -- writing -------------------------------------------------------------------

    def _post(self, game: int, kind: str, payer: str, payee: str, amount: float, cid: str) -> Entry:
        entry = Entry(len(self._entries), game, kind, payer, payee, float(amount), cid)
        self._balances[payer] -= entry.amount
        self._balances[payee] += entry.amount
        self._entries.append(entry)
        if self._sink is not None:
            self._sink(entry)
        return entry

    def endow(self, account: str, amount: float, game: int = -1) -> Entry:
        """Credit an opening balance from the world (so small debts can be paid)."""
        self._require(account)
        return self._post(game, "endowment", WORLD, account, amount, "")

    def reward(self, account: str, amount: float, game: int) -> Entry:
        """Book an environment return; a negative return flows back to the world."""
        self._require(account)
        if not math.isfinite(amount):
            raise ValueError(f"reward for {account!r} must be finite, got {amount!r}")
        if amount >= 0:
            return self._post(game, "reward", WORLD, account, amount, "")
        return self._post(game, "reward", account, WORLD, -amount, "")

    def transfer(self, payer: str, payee: str, amount: float, game: int, contract_id: str) -> Entry:
        """Move the payer's own money to the payee; refused (unchanged) when invalid."""
        if payer not in self._balances or payer == WORLD:
            raise TransferRefusedError("unknown_payer", f"no account {payer!r}")
        if payee not in self._balances or payee == WORLD:
            raise TransferRefusedError("unknown_payee", f"no account {payee!r}")
        if payer == payee:
            raise TransferRefusedError("self_transfer", "payer and payee are the same")
        if not (isinstance(amount, float | int) and math.isfinite(amount)) or amount <= 0:
            raise TransferRefusedError("bad_amount", f"amount must be > 0, got {amount!r}")
        if amount > self._balances[payer] + BALANCE_TOL:
            raise TransferRefusedError(
                "insufficient_balance",
                f"{payer!r} holds {self._balances[payer]:.6g}, cannot pay {amount:.6g}",
            )
        return self._post(game, "side_payment", payer, payee, amount, contract_id)

    def _require(self, account: str) -> None:
        if account not in self._balances or account == WORLD:
            raise KeyError(f"no agent account {account!r}")


def entry_json(entry: Entry, **context: object) -> str:
    """One ledger line for ``ledger.jsonl`` (context: condition, seed)."""
    return json.dumps({**context, **asdict(entry)}, separators=(",", ":"))


def replay(path: Path, **match: object) -> dict[str, float]:
    """Balances recomputed from a ledger file (what survives a crash).

    ``match`` selects the lines of one run, e.g. ``condition="control", seed=1``.
    """
    balances: dict[str, float] = {}
    with path.open(encoding="utf-8") as f:
        for line in f:
            if not line.strip():
                continue
            e = json.loads(line)
            if any(e.get(k) != v for k, v in match.items()):
                continue
            balances[e["payer"]] = balances.get(e["payer"], 0.0) - e["amount"]
            balances[e["payee"]] = balances.get(e["payee"], 0.0) + e["amount"]
    return balances
