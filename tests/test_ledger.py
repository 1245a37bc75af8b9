"""The world's ledger: double entry, refusals leave it unchanged, a file survives a crash."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from world_server.ledger import WORLD, Entry, Ledger, TransferRefusedError, entry_json, replay


def test_rewards_and_payments_balance_by_hand() -> None:
    led = Ledger(["obs", "men"])
    led.endow("obs", 10.0)
    led.reward("obs", -2.5, game=0)  # a bad game: the observer owes the world 2.5
    led.reward("men", 4.0, game=0)
    led.transfer("obs", "men", 3.0, game=0, contract_id="c0")
    assert led.balance("obs") == pytest.approx(10.0 - 2.5 - 3.0)
    assert led.balance("men") == pytest.approx(4.0 + 3.0)
    assert led.balance(WORLD) == pytest.approx(-10.0 + 2.5 - 4.0)
    assert led.total() == pytest.approx(0.0, abs=1e-12)
    kinds = [e.kind for e in led.entries]
    assert kinds == ["endowment", "reward", "reward", "side_payment"]
    # a negative reward is booked as a positive amount flowing to the world
    assert (led.entries[1].payer, led.entries[1].payee, led.entries[1].amount) == (
        "obs",
        WORLD,
        2.5,
    )


@pytest.mark.parametrize(
    ("payer", "payee", "amount", "reason"),
    [
        ("ghost", "men", 1.0, "unknown_payer"),
        ("obs", "ghost", 1.0, "unknown_payee"),
        ("obs", "obs", 1.0, "self_transfer"),
        ("obs", "men", -1.0, "bad_amount"),
        ("obs", "men", 0.0, "bad_amount"),
        ("obs", "men", math.nan, "bad_amount"),
        ("obs", "men", math.inf, "bad_amount"),
        ("obs", "men", 5.01, "insufficient_balance"),
        (WORLD, "men", 1.0, "unknown_payer"),
    ],
)
def test_refused_transfers_change_nothing(
    payer: str, payee: str, amount: float, reason: str
) -> None:
    led = Ledger(["obs", "men"])
    led.endow("obs", 5.0)
    before = (led.balances, led.entries)
    with pytest.raises(TransferRefusedError) as err:
        led.transfer(payer, payee, amount, game=0, contract_id="c")
    assert err.value.reason == reason
    assert (led.balances, led.entries) == before


def test_reserved_and_duplicate_accounts_rejected() -> None:
    with pytest.raises(ValueError, match="reserved or duplicated"):
        Ledger([WORLD])
    with pytest.raises(ValueError, match="reserved or duplicated"):
        Ledger(["a", "a"])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["reward", "transfer"]),
            st.sampled_from(["a", "b", "c"]),
            st.sampled_from(["a", "b", "c"]),
            st.floats(-50, 50, allow_nan=False),
        ),
        max_size=40,
    )
)
def test_total_is_always_zero(ops: list[tuple[str, str, str, float]]) -> None:
    led = Ledger(["a", "b", "c"])
    for acct in "abc":
        led.endow(acct, 20.0)
    for kind, x, y, amount in ops:
        if kind == "reward":
            led.reward(x, amount, game=0)
        else:
            with contextlib.suppress(TransferRefusedError):
                led.transfer(x, y, amount, game=0, contract_id="c")
        assert abs(led.total()) < 1e-9


def test_sink_file_replays_to_the_same_balances(tmp_path: Path) -> None:
    path = tmp_path / "ledger.jsonl"
    with path.open("w") as f:

        def sink(e: Entry) -> None:
            f.write(entry_json(e, condition="c", seed=1) + "\n")
            f.flush()

        led = Ledger(["obs", "men"], sink=sink)
        led.endow("obs", 7.0)
        led.reward("men", 1.25, game=3)
        led.transfer("obs", "men", 2.0, game=3, contract_id="x")
    # the file alone (as after a crash) gives back every balance
    assert replay(path, condition="c", seed=1) == pytest.approx(led.balances)
    assert replay(path, condition="other") == {}
