"""An agent host's batch key (docs/PROTOCOL.md §8.11): one query for several agents.

- which requests the world batches, and into how many queries (hand-derived);
- how a host splits its replies, and what it answers for each item (a hosted agent's
  own reply, a refusal for a stranger, an error for bad bytes);
- over real sessions in this process: a negotiation round to a host of three agents is
  one Zenoh query and gets each agent's signed answer;
- the world's side alone: an item for an agent it did not ask, a reply on another key
  and an undecodable reply are dropped and counted; a join naming a bad batch key is
  refused;
- with the access policy on, another agent cannot serve a host's batch key.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import zenoh

from agent.brain import Brain
from agent.endpoint import AgentEndpoint
from agent.host import AgentHost, pack_replies
from agent.settings import AgentConfig
from protocol import codec, keys
from protocol.acl import WORLD, write_deployment
from protocol.codec import ITEM_FRAMING
from protocol.errors import RemoteProtocolError
from protocol.messages import (
    Ack,
    Batch,
    BatchItem,
    BatchReply,
    JoinRequest,
    Kind,
    Offer,
    OfferReply,
    Proposals,
    Reason,
    Shutdown,
    StepRequest,
)
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config
from world_server.node import WorldNode, ZenohHub, plan_queries
from world_server.wire import Deadlines, Seating

RUN = "batch-test"


# --------------------------------------------------------------- which queries


def test_a_hosts_agents_go_in_one_batch_and_the_rest_alone() -> None:
    requests = {a: b"x" * 10 for a in ("o", "m1", "m2", "m3", "z")}
    batch = {"m1": "m1", "m2": "m1", "m3": "m1", "z": "m1"}
    # z names m1's key too: whoever names a lead that names itself is sent there
    assert plan_queries(requests, batch) == [("", ("o",)), ("m1", ("m1", "m2", "m3", "z"))]


def test_no_batch_without_a_lead_that_names_itself_or_of_one_agent() -> None:
    requests = dict.fromkeys(("a", "b", "c", "d"), b"x")
    # a and b name c, which names nobody; d alone names itself
    assert plan_queries(requests, {"a": "c", "b": "c", "d": "d"}) == [
        ("", ("a",)), ("", ("b",)), ("", ("c",)), ("", ("d",))]  # fmt: skip
    # the lead need not be asked itself (proposals only to m2 and m3)
    assert plan_queries({"m2": b"x", "m3": b"x"}, {"m1": "m1", "m2": "m1", "m3": "m1"}) == [
        ("m1", ("m2", "m3"))]  # fmt: skip


def test_batches_are_split_to_fit_the_budget_in_order() -> None:
    cost = 100 + ITEM_FRAMING
    requests = {f"m{i}": b"x" * 100 for i in range(1, 6)}
    batch = dict.fromkeys(requests, "m1")
    got = plan_queries(requests, batch, budget=2 * cost)  # two items per batch
    assert got == [("m1", ("m1", "m2")), ("m1", ("m3", "m4")), ("", ("m5",))]
    big = {"m1": b"x" * 100, "m2": b"x" * 1000, "m3": b"x" * 100}
    # a request larger than the budget goes alone, the others still together
    assert plan_queries(big, dict.fromkeys(big, "m1"), budget=2 * cost) == [
        ("", ("m2",)), ("m1", ("m1", "m3"))]  # fmt: skip


def test_replies_are_packed_in_order_within_the_budget() -> None:
    items = [BatchItem(f"m{i}", bytes([i]) * 100) for i in range(5)]
    cost = 100 + ITEM_FRAMING
    packed = [codec.decode(p, BatchReply).items for p in pack_replies(items, budget=2 * cost)]
    assert [len(p) for p in packed] == [2, 2, 1]
    assert [i for p in packed for i in p] == items
    big = [BatchItem("a", b"x" * 10), BatchItem("b", b"y" * 1000), BatchItem("c", b"z")]
    packed = [codec.decode(p, BatchReply).items for p in pack_replies(big, budget=cost)]
    assert [[i.agent for i in p] for p in packed] == [["a"], ["b"], ["c"]]
    assert codec.decode(pack_replies([])[0], BatchReply).items == ()


# --------------------------------------------------------------- what a host answers


class Refuser(Brain):
    """Action 0; every offer refused, price too low (a trivial mentor)."""

    def act(self, msg: StepRequest) -> int:
        return 0

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        return tuple(OfferReply(o, False, Reason.PRICE_TOO_LOW) for o in msg.offers)


def refuser(cfg: AgentConfig) -> Brain:
    return Refuser(cfg.name)


class SlowRefuser(Refuser):
    """A Refuser that takes 0.3 s to answer: another process's queryable on its key sees
    the world's query well before its answer is back."""

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        time.sleep(0.3)
        return super().answer_offers(msg)


class FakeQuery:
    def __init__(self, data: bytes) -> None:
        self.payload = SimpleNamespace(to_bytes=lambda: data)
        self.replies: list[tuple[str, bytes]] = []
        self.errors: list[bytes] = []

    def __enter__(self) -> FakeQuery:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def reply(self, key: str, data: bytes) -> None:
        self.replies.append((key, data))

    def reply_err(self, data: bytes) -> None:
        self.errors.append(data)


def test_a_host_answers_each_item_as_its_own_control_key_would() -> None:
    endpoints = [AgentEndpoint(n, Kind.MENTOR, refuser) for n in ("m1", "m2")]
    host = AgentHost(Any, RUN, endpoints)  # type: ignore[arg-type]  # no session needed
    for node in host.nodes:
        node.seated.set()  # as after their joins
    assert [e.batch for e in endpoints] == ["m1", "m1"]
    assert codec.decode(endpoints[1].join_request(), JoinRequest).batch == "m1"
    query = FakeQuery(codec.encode(Batch((
        BatchItem("m1", codec.encode(Shutdown())),  # answered Ack bye: m1 ends
        BatchItem("m2", b"garbage"),  # m2's own error reply
        BatchItem("stranger", codec.encode(Shutdown())),  # refused: not hosted here
        BatchItem("m2", codec.encode(Shutdown()), True),  # refused: a request is no error
    ))))  # fmt: skip
    host._on_batch(query)  # type: ignore[arg-type]
    assert query.errors == []
    ((key, data),) = query.replies
    assert key == keys.batch(RUN, "m1")
    m1, m2, stranger, marked = codec.decode(data, BatchReply).items
    assert (m1.agent, m1.error, codec.decode(m1.data, Ack)) == ("m1", False, Ack("m1", "bye"))
    assert (m2.agent, m2.error, codec.decode_error(m2.data).code) == ("m2", True, "bad_message")
    why = codec.decode_error(stranger.data)
    assert (stranger.error, why.code, why.field) == (True, "refused", "b.items.agent")
    why = codec.decode_error(marked.data)
    assert (marked.agent, marked.error, why.code, why.field) == ("m2", True, "refused",
                                                                 "b.items.error")  # fmt: skip
    assert not endpoints[1].shut_down  # the marked Shutdown never reached m2
    assert host.nodes[0].stop.is_set() and not host.nodes[1].stop.is_set()
    assert endpoints[1].stats.bad_messages == 1
    bad = FakeQuery(b"\x00garbage")
    host._on_batch(bad)  # type: ignore[arg-type]
    assert bad.replies == [] and codec.decode_error(bad.errors[0]).code == "bad_message"


def test_a_brain_that_raises_ends_its_process_not_a_peer_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A plugin that raises (a bug of the agent's own): the request gets an ``internal``
    error, the agent stops and its host says which agent failed (its process exits 1, so
    the world counts it lost and the run is degraded). It was logged by Zenoh's thread
    and ignored: the run said complete, every answer a timeout."""
    endpoints = [AgentEndpoint(n, Kind.MENTOR, refuser) for n in ("m1", "m2")]
    host = AgentHost(Any, RUN, endpoints)  # type: ignore[arg-type]  # no session needed
    for node in host.nodes:
        node.seated.set()
    boom = RuntimeError("the plugin's bug")

    def control(data: bytes) -> bytes:
        raise boom

    monkeypatch.setattr(endpoints[1], "control", control)
    query = FakeQuery(codec.encode(Batch((
        BatchItem("m1", codec.encode(Shutdown())), BatchItem("m2", codec.encode(Shutdown())),
    ))))  # fmt: skip
    assert host.failure is None
    host._on_batch(query)  # type: ignore[arg-type]
    ((_, data),) = query.replies
    m1, m2 = codec.decode(data, BatchReply).items
    assert not m1.error and m2.error and codec.decode_error(m2.data).code == "internal"
    assert host.failure == ("m2", boom) and host.nodes[1].stop.is_set()


def test_one_agent_is_not_batched() -> None:
    (endpoint,) = endpoints = [AgentEndpoint("m1", Kind.MENTOR, refuser)]
    AgentHost(Any, RUN, endpoints)  # type: ignore[arg-type]
    assert endpoint.batch == ""
    assert b"batch" not in endpoint.join_request()  # the field is omitted when empty


def test_a_join_naming_a_bad_batch_key_is_refused_as_malformed() -> None:
    seating = Seating({"m1": Kind.MENTOR})
    with pytest.raises(RemoteProtocolError) as err:
        seating.join("m1", codec.encode(JoinRequest("m1", Kind.MENTOR, "a/*")))
    assert (err.value.field, err.value.got) == ("b.batch", "a/*")
    assert "m1" not in seating.secrets
    seating.join("m1", codec.encode(JoinRequest("m1", Kind.MENTOR, "m1")))
    assert seating.batch == {"m1": "m1"}
    seating.leave("m1")
    assert seating.batch == {}


# --------------------------------------------------------------- over real sessions

NAMES = ("m1", "m2", "m3")
S0 = 3


@contextmanager
def world_and_host(*, batch: bool = True) -> Iterator[tuple[ZenohHub, AgentHost]]:
    """A world (this process's session, listening) and a host of NAMES (another session),
    seated; each endpoint is given its brain directly, as a Welcome and a GameStart of
    run ``r1`` would leave it."""
    endpoint = free_tcp_endpoint()
    with open_session(zenoh_config(listen=[endpoint])) as ws:
        node = WorldNode(ws, RUN, dict.fromkeys(NAMES, Kind.MENTOR))
        endpoints = [AgentEndpoint(n, Kind.MENTOR, refuser) for n in NAMES]
        for e in endpoints:
            e.brain, e.run_id, e.game = Refuser(e.name), "r1", 0
            e.model_sizes = (16, 16)  # the offers' states and cells (7, S0) are in range
        with open_session(zenoh_config(connect=[endpoint])) as hs:
            host = AgentHost(hs, RUN, endpoints, batch=batch)
            serving = threading.Thread(target=host.serve, kwargs={"join_timeout": 20.0})
            serving.start()
            hub = None
            try:
                # no wait for the agents to have read their Joined: a request right behind
                # it waits for that on the agent's side (AgentNode.seated), which the
                # first, signed, answers below depend on
                node.wait_for_agents(20.0)
                hub = ZenohHub(ws, RUN, NAMES, node.seating, deadlines=Deadlines(phase=10.0))
                node.attach(hub)
                yield hub, host
            finally:
                host.stop.set()
                serving.join(20.0)
                if hub is not None:
                    hub.undeclare()
                node.close()
            assert not serving.is_alive()


def proposals(names: tuple[str, ...] = NAMES) -> dict[str, Proposals]:
    return {n: Proposals("r1", 0, (Offer(f"c-{n}", 0, "o", n, 7, 7, S0, 0.5, 0),))
            for n in names}  # fmt: skip


@pytest.mark.timeout(60)
@pytest.mark.parametrize("batch", [True, False], ids=["batched", "one-query-each"])
def test_a_round_to_a_host_is_one_query_with_every_signed_answer(batch: bool) -> None:
    with world_and_host(batch=batch) as (hub, _host):
        assert hub.seating.batch == (dict.fromkeys(NAMES, "m1") if batch else {})
        got = hub.propose(proposals())
        assert {n: [(r.accepted, r.reason) for r in got[n]] for n in NAMES} == {
            n: [(False, Reason.PRICE_TOO_LOW)] for n in NAMES}  # fmt: skip
        assert hub.stats.by_kind.get("batch_queries", 0) == (1 if batch else 0)
        assert (hub.stats.bad_replies, hub.stats.missing_replies) == (0, 0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("batch", [True, False], ids=["batched", "one-query-each"])
def test_a_query_held_by_another_process_on_the_key_does_not_hold_the_world(batch: bool) -> None:
    """Peer mode: a process that also serves the key of m2's requests and never finishes
    a query. Once every agent of a query has its authentic answer the world stops
    waiting (the query is cancelled), instead of waiting for its 10 s deadline."""
    key = keys.batch(RUN, "m1") if batch else keys.agent_control(RUN, "m2")
    held: list[zenoh.Query] = []
    with world_and_host(batch=batch) as (hub, host):
        host.nodes[1].endpoint.brain = SlowRefuser("m2")
        holder = host.session.declare_queryable(key, held.append)
        try:
            deadline = time.monotonic() + 10.0
            while not held and time.monotonic() < deadline:  # until it is routed
                list(hub.session.get(key, payload=b"", timeout=0.2))
            assert held, "the holding queryable was never reached"
            before = len(held)
            t0 = time.monotonic()
            got = hub.propose(proposals())
            took = time.monotonic() - t0
            assert len(held) > before, "the world's query did not reach the holder first"
            assert sorted(got) == sorted(NAMES)
            assert took < 5.0, f"the world waited {took:.1f} s for a query already answered"
        finally:
            held.clear()
            holder.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub lacks a hint


@pytest.mark.timeout(60)
def test_another_agent_cannot_serve_a_hosts_batch_key(tmp_path: Path) -> None:
    """Secure mode: the host h serves m1 and m2; m3 (its own login) declares a queryable
    on m1's batch key; the world's query on it reaches the host's and never m3's."""
    seats = {"o": Kind.OBSERVER, "m1": Kind.MENTOR, "m2": Kind.MENTOR, "m3": Kind.MENTOR}
    files = write_deployment(RUN, seats, free_tcp_endpoint(), tmp_path, hosts={"h": ["m1", "m2"]})
    key = keys.batch(RUN, "m1")

    def answer(who: bytes) -> Any:
        def on_query(query: zenoh.Query) -> None:
            with query:
                query.reply(key, who)

        return on_query

    seen: set[bytes] = set()
    with (
        open_session(zenoh_config(config_file=str(files[WORLD]))) as world,
        open_session(zenoh_config(config_file=str(files["h"]))) as host,
        open_session(zenoh_config(config_file=str(files["m3"]))) as m3,
    ):
        entities = [m3.declare_queryable(key, answer(b"m3")),
                    host.declare_queryable(key, answer(b"h"))]  # fmt: skip
        deadline = time.monotonic() + 20.0
        while b"h" not in seen and time.monotonic() < deadline:  # until the router routes it
            for r in world.get(key, target=zenoh.QueryTarget.ALL, timeout=2.0):
                if r.ok is not None:
                    seen.add(r.ok.payload.to_bytes())
            time.sleep(0.01)  # a poll: a get with no route yet returns at once
        for _ in range(3):  # and m3's, were it routed, would have answered these too
            for r in world.get(key, target=zenoh.QueryTarget.ALL, timeout=2.0):
                if r.ok is not None:
                    seen.add(r.ok.payload.to_bytes())
        for e in entities:
            e.undeclare()
    assert seen == {b"h"}, seen


def test_a_batch_reply_item_for_a_stranger_is_dropped_and_counted() -> None:
    """The world's side alone: a BatchReply on the lead's key with items for m2 (asked)
    and m1 (not asked), and a reply on another key."""
    stats = SimpleNamespace(by_kind={}, bad_replies=0)
    stats.count = lambda kind, n=1: stats.by_kind.__setitem__(kind, stats.by_kind.get(kind, 0) + n)
    hub = SimpleNamespace(run=RUN, stats=stats)
    good = codec.encode(BatchReply((BatchItem("m2", b"m2-reply"), BatchItem("m1", b"x"))))

    # each reply as the world's reply collector hands it on: (ok, key, payload)
    timeout = (False, "", b"Timeout")
    replies = [(True, keys.batch(RUN, "m1"), good), (True, keys.batch(RUN, "m9"), good),
               (True, keys.batch(RUN, "m1"), b"junk"), timeout]  # fmt: skip
    got: dict[str, list[Any]] = {}
    inbox = SimpleNamespace(add=lambda agent, payload: got.setdefault(agent, []).append(payload))
    for r in replies:  # each as it arrives, into the phase's inbox
        ZenohHub._batch_reply(hub, r, keys.batch(RUN, "m1"), ("m2", "m3"), inbox)  # type: ignore[arg-type]
    assert got["m2"][0] == b"m2-reply"
    assert [r.code for r in got["m2"][1:]] == ["transport"]  # Zenoh's timeout, for each
    assert [r.code for r in got["m3"]] == ["transport"]  # type: ignore[union-attr]
    assert stats.by_kind == {"foreign_batch_item": 1, "foreign_reply_key": 1, "bad_BatchReply": 1}
    assert stats.bad_replies == 1


def test_a_querys_replies_are_kept_up_to_a_cap_and_never_block_the_deliverer() -> None:
    """_Replies takes each reply on Zenoh's thread and returns at once: the first ``cap``
    kept (reduced to ok, key, payload), the rest dropped and counted; iterating yields
    the kept ones until the query ends (its drop), or stops at the deadline when Zenoh
    never ends it."""
    from world_server.node import _Replies

    def reply(i: int) -> Any:
        return SimpleNamespace(ok=SimpleNamespace(key_expr=f"k/{i}", payload=SimpleNamespace(
            to_bytes=lambda: bytes([i]))), err=None)  # fmt: skip

    r = _Replies(3, time.monotonic() + 30.0, max_bytes=1 << 20)
    t0 = time.monotonic()
    for i in range(1000):  # a flood: none of it waits
        r._put(reply(i % 256))
    r._put(SimpleNamespace(ok=None, err=SimpleNamespace(payload=SimpleNamespace(
        to_bytes=lambda: b"Timeout"))))  # fmt: skip
    assert time.monotonic() - t0 < 5.0
    r._end()
    assert list(r) == [(True, "k/0", b"\x00"), (True, "k/1", b"\x01"), (True, "k/2", b"\x02")]
    assert r.dropped == 998
    never = _Replies(3, time.monotonic() + 0.2, 1 << 20)  # Zenoh never ends it: the deadline does
    t0 = time.monotonic()
    assert list(never) == [] and 0.15 < time.monotonic() - t0 < 5.0


def test_a_querys_replies_are_kept_up_to_a_byte_budget_too() -> None:
    """Few but large replies are bounded by their bytes, not only by their count: 39
    replies of 8 MB to one batch query held the world at 724 MB (attacker review)."""
    from world_server.node import _Replies

    def reply(n: int) -> Any:
        data = b"x" * n
        return SimpleNamespace(ok=SimpleNamespace(key_expr="k", payload=SimpleNamespace(
            to_bytes=lambda: data)), err=None)  # fmt: skip

    r = _Replies(100, time.monotonic() + 30.0, max_bytes=250)
    for n in (100, 100, 100, 10):  # the third would pass the budget; nothing after it fits
        r._put(reply(n))
    r._end()
    assert [len(p) for _, _, p in r] == [100, 100] and r.dropped == 2


# --------------------------------------------------------------- the world's watchdog


def test_the_watchdog_cancels_what_is_past_its_deadline_and_nothing_else() -> None:
    """A phase's queries that Zenoh leaves open are cancelled once past their deadline
    (within a poll); a phase that ended (unwatched) is left alone; stop ends the thread."""
    from world_server.node import WATCHDOG_POLL_S, _Watchdog

    dog = _Watchdog()
    late, done = zenoh.CancellationToken(), zenoh.CancellationToken()
    dog.watch(time.monotonic() + 0.05, [late])
    dog.unwatch(dog.watch(time.monotonic() + 0.05, [done]))
    deadline = time.monotonic() + 3 * WATCHDOG_POLL_S
    while not late.is_cancelled and time.monotonic() < deadline:
        time.sleep(0.01)
    assert late.is_cancelled and not done.is_cancelled
    dog.stop()
    assert dog._thread is not None and not dog._thread.is_alive()
