"""Hypothesis-generated input on every key of a live run (issue 11, point 7).

A real ``ail world`` (fig2b, one seed, a few games per condition) with a real observer and
mentor on loopback. While it plays, every time the world announces a game on
``world/game``, a bounded batch of Hypothesis examples (a fixed seed per batch, no
database: the same inputs every run) goes to every key the protocol gives the world and
the agents: the world's join queryables (``world/join/<name>``), its action subscriber
(``agent/<name>/act``, a seat's and a stranger's), each agent's control queryable, the
states key, the game and events keys. The inputs: random bytes, random msgpack, valid
messages of the wrong type, the right type with boundary and non-finite numbers (NaN,
±inf, 2**64-1, -1), messages of another run, replays of what the world and the agents
published in earlier games, and payloads one byte above the codec's limit for the key.

Then: every process exits 0; every query got exactly one error reply, and the world's
``bad_joins`` and each agent's ``bad_messages`` (``--stats``) count them; every
publication is a counted drop (the world's ``by_kind`` for actions, the agents'
``bad_states`` / ``ignored_steps`` for states, no agent acting on any); and games.csv,
events.jsonl, ledger.jsonl and metrics.csv equal ``ail sim``'s byte for byte.

Not generated: messages that peer mode cannot refuse by design, because what the world
sends is unsigned (docs/RELIABILITY.md, first table) — a ``Shutdown``, a ``Welcome`` for
the agent itself, a ``GameStart`` of a future game, the next step or a negotiation round
of the game being played. Those are forgeries, held only by secure mode's access control.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import msgpack
import pytest
import zenoh
from conftest import (
    EXIT_TIMEOUT_S,
    READY_TIMEOUT_S,
    ProcessGroup,
    assert_same_results,
    run_sim,
)
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from agent.brain import Agent
from agent.endpoint import AgentEndpoint
from agent.settings import AgentConfig as WireAgentConfig
from ail.config import load_experiment
from ail.session import run_experiment, welcomes
from mdp.domain import load_domain
from protocol import codec, keys
from protocol.codec import PROTOCOL_VERSION
from protocol.errors import RemoteProtocolError
from protocol.messages import (
    Ack,
    Action,
    GameEnd,
    GameStart,
    JoinRequest,
    Kind,
    Offer,
    RunStart,
    Settlement,
    StepRequest,
    Welcome,
)
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config
from world_server.node import WorldNode, ZenohHub
from world_server.wire import Deadlines

pytestmark = pytest.mark.usefixtures("no_stray_children")

GAMES: Final = 4  # per condition: fig2b has two, so 8 games and 16 batches
EXAMPLES: Final = 10  # Hypothesis examples per batch
DEADLINES: Final = Deadlines(step=30.0, phase=60.0)  # a busy machine never costs a no-op
FUZZ_STEP: Final = 2  # the step of every game during which a batch is sent
GET_TIMEOUT_S: Final = 10.0
AGENTS: Final = ("observer", "mentor")
STRANGER: Final = "mallory"  # a name the run has no seat for
NUMBERS: Final = (math.nan, math.inf, -math.inf, 2**64 - 1, 2**63, -1, -(2**63), 1.5, True, "7")
"""Boundary and ill-typed values for a numeric field (msgpack holds -2**63 .. 2**64-1)."""
ACT_DROPS: Final = ("bad_Action", "foreign_action_key", "late_Action", "stale_Action",
                    "unseated_Action")  # fmt: skip
QUERIED: Final = ("join", "control")
PUBLISHED: Final = ("act", "states", "game", "events")


def _pack(obj: object) -> bytes:
    return bytes(msgpack.packb(obj, use_bin_type=True))


def _envelope(body: object) -> bytes:
    return _pack({"v": PROTOCOL_VERSION, "b": body})


def _body(data: bytes) -> dict[str, Any]:
    body: dict[str, Any] = msgpack.unpackb(data, raw=False)["b"]
    return body


# ------------------------------------------------------------------ what was captured


@dataclass
class Captured:
    """What the world and the agents published: (run_id, game, type, bytes), in arrival
    order; and the run ids seen so far."""

    runs: list[str] = field(default_factory=list)
    messages: list[tuple[str, int, str, bytes]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)


def tap(session: zenoh.Session, run: str, cap: Captured) -> list[Any]:
    """Subscribers (remote origin only: never our own inputs) on what the run publishes."""

    def on_world(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        body = _body(data)
        with cap.lock:
            cap.messages.append((body["run_id"], int(body.get("game", -1)), body["type"], data))

    def on_act(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        body = _body(data)
        with cap.lock:
            cap.messages.append((body["run_id"], int(body["game"]), "Action", data))

    remote = zenoh.Locality.REMOTE
    return [
        session.declare_subscriber(keys.game(run), on_world, allowed_origin=remote),
        session.declare_subscriber(keys.states(run), on_world, allowed_origin=remote),
        session.declare_subscriber(keys.act_all(run), on_act, allowed_origin=remote),
    ]


# ------------------------------------------------------------------------ strategies


def message_bodies(run_ids: list[str], past_game: int) -> st.SearchStrategy[dict[str, Any]]:
    """Bodies of protocol messages, well typed or not, that no receiver may act on.

    ``run_ids`` are ids of other runs (and junk); the real run's id comes only with a game
    ``past_game`` or earlier, or with ill-typed numbers (a forgery for the game being
    played is held by secure mode only: see the module's docstring)."""
    number = st.one_of(st.sampled_from(NUMBERS), st.floats(), st.integers(-(2**63), 2**64 - 1))
    name = st.sampled_from([*AGENTS, STRANGER, "", "x" * 100])
    other_run = st.one_of(st.sampled_from(run_ids[1:]), st.text(max_size=20))
    states = st.dictionaries(name, number, max_size=3)

    @st.composite
    def body(draw: st.DrawFn) -> dict[str, Any]:
        kind = draw(st.sampled_from(["GameStart", "StepRequest", "GameEnd", "Settlement",
                                     "Proposals", "Answers", "Action", "JoinRequest", "Ack",
                                     "Welcome", "Offers", "Replies", "NoSuch"]))  # fmt: skip
        real = draw(st.booleans()) and past_game >= 0
        run = run_ids[0] if real else draw(other_run)
        game = draw(st.integers(0, past_game)) if real else draw(number)
        t = draw(number)
        fields: dict[str, Any] = {
            "GameStart": {"run_id": run, "game": game, "states": draw(states)},
            "StepRequest": {"run_id": run, "game": game, "t": t, "states": draw(states),
                            "active": draw(st.lists(name, max_size=3))},
            "GameEnd": {"run_id": run, "game": game, "histories": {}, "returns": draw(states)},
            "Settlement": {"run_id": run, "game": game},
            "Proposals": {"run_id": run, "game": game, "offers": []},
            "Answers": {"run_id": run, "game": game, "replies": []},
            "Action": {"run_id": run, "game": game, "t": t, "agent": draw(name),
                       "action": draw(number)},
            "JoinRequest": {"agent": draw(name), "kind": draw(st.sampled_from(
                ["observer", "mentor", "both", "world", 3]))},
            "Ack": {"agent": draw(name)},
            "Welcome": {"agent": STRANGER, "run_id": run},
            "Offers": {"run_id": run, "game": game, "agent": draw(name), "offers": []},
            "Replies": {"run_id": run, "game": game, "agent": draw(name), "replies": []},
            "NoSuch": {"x": draw(number)},
        }[kind]  # fmt: skip
        return {"type": kind, **fields}

    return body()


def payloads(
    target: str, run_ids: list[str], past_game: int, past: list[tuple[str, bytes]]
) -> st.SearchStrategy[tuple[str, bytes]]:
    """(label, bytes) of one input for a key of kind ``target``."""
    cap = {"join": codec.limit_of(JoinRequest), "control": codec.MAX_MESSAGE_BYTES,
           "act": codec.limit_of(Action), "states": codec.limit_of(StepRequest),
           "game": codec.limit_of(GameEnd), "events": codec.DEFAULT_LIMIT}[target]  # fmt: skip
    msgpack_values = st.recursive(
        st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
        | st.text(max_size=10) | st.binary(max_size=10),
        lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids,
                                                                  max_size=4),
        max_leaves=12,
    )  # fmt: skip
    bodies = message_bodies(run_ids, past_game)
    options = [
        st.tuples(st.just("random bytes"), st.binary(max_size=200)),
        st.tuples(st.just("random msgpack"), msgpack_values.map(_pack)),
        st.tuples(st.just("random envelope"), msgpack_values.map(_envelope)),
        st.tuples(st.just("message body"), bodies.map(_envelope)),
        st.tuples(st.just("signed-looking body"),
                  st.tuples(bodies, st.binary(min_size=32, max_size=32)).map(
                      lambda ba: _pack({"v": PROTOCOL_VERSION, "b": ba[0], "auth": ba[1]}))),
        st.tuples(st.just("wrong version"), st.integers(-5, 50).filter(
            lambda v: v != PROTOCOL_VERSION).map(lambda v: _pack({"v": v, "b": {}}))),
        st.tuples(st.just("oversize"), st.just(b"\x80" * (cap + 1))),
        st.tuples(st.just("valid wrong type"), st.sampled_from([
            codec.encode(Ack(STRANGER)), codec.encode(JoinRequest(STRANGER, Kind.BOTH)),
            codec.encode(JoinRequest("mentor", Kind.MENTOR)),
        ])),
    ]  # fmt: skip
    if past:
        options.append(st.tuples(st.just("replay"), st.sampled_from(past).map(lambda kd: kd[1])))
    return st.one_of(options)


# --------------------------------------------------------------------------- sending


@dataclass
class Fuzzer:
    """Sends inputs from its own session and tallies them: what went where, every reply."""

    session: zenoh.Session
    run: str
    cap: Captured
    sent: Counter[str] = field(default_factory=Counter)  # by key kind
    to: Counter[str] = field(default_factory=Counter)  # control queries by agent
    labels: Counter[str] = field(default_factory=Counter)
    codes: Counter[str] = field(default_factory=Counter)  # error replies by code
    publishers: dict[str, Any] = field(default_factory=dict)
    batches: int = 0

    def key(self, target: str, who: str) -> str:
        r = self.run
        return {"join": lambda: keys.join(r, who), "control": lambda: keys.agent_control(r, who),
                "act": lambda: keys.act(r, who), "states": lambda: keys.states(r),
                "game": lambda: keys.game(r),
                "events": lambda: keys.events(r)}[target]()  # fmt: skip

    def send(self, target: str, who: str, label: str, data: bytes) -> None:
        key = self.key(target, who)
        if target in QUERIED:
            replies = list(self.session.get(key, payload=data, timeout=GET_TIMEOUT_S))
            oks = [r for r in replies if r.ok is not None]
            assert len(replies) == 1 and not oks, (
                f"{key} / {label} {data[:80]!r}: {len(replies)} replies, {len(oks)} ok"
            )
            err = replies[0].err
            assert err is not None
            reply = codec.decode_error(err.payload.to_bytes())
            assert reply.code in ("bad_message", "unauthenticated", "refused"), (label, reply)
            self.codes[reply.code] += 1
            if target == "control":
                self.to[who] += 1
        else:
            pub = self.publishers.get(key)
            if pub is None:
                pub = self.publishers[key] = self.session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                )  # fmt: skip
            pub.put(data)
        self.sent[target] += 1
        self.labels[label] += 1

    def batch(self, run_id: str, game: int) -> None:
        """One batch of Hypothesis examples (a fixed seed per batch) while ``game`` of
        ``run_id`` is about to start or is being played."""
        with self.cap.lock:
            others = [r for r in self.cap.runs if r != run_id]
            past = [(k, d) for r, g, k, d in self.cap.messages if r != run_id or g < game]
        run_ids = [run_id, *others, "another-run"]
        k = self.batches
        self.batches += 1

        @seed(7919 * (k + 1))
        @settings(max_examples=EXAMPLES, database=None, deadline=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))  # fmt: skip
        @given(data=st.data())
        def example(data: st.DataObject) -> None:
            target = data.draw(st.sampled_from(("join", "control", *PUBLISHED)), label="key")
            names = {"join": [*AGENTS, STRANGER], "control": list(AGENTS),
                     "act": [*AGENTS, STRANGER]}.get(target, [""])  # fmt: skip
            who = data.draw(st.sampled_from(names), label="who")
            label, payload = data.draw(payloads(target, run_ids, game - 1, past), label="input")
            self.send(target, who, label, payload)

        example()

    def close(self) -> None:
        for pub in self.publishers.values():
            pub.undeclare()


class _Before:
    """A publisher that calls ``hook`` before each put."""

    def __init__(self, pub: Any, hook: Callable[[], None]) -> None:
        self.pub, self.hook = pub, hook

    def put(self, data: bytes) -> None:
        self.hook()
        self.pub.put(data)

    def undeclare(self) -> None:
        self.pub.undeclare()


class FuzzingHub(ZenohHub):
    """The world's real Zenoh hub, which lets the fuzzer in before every game starts and
    while step ``FUZZ_STEP`` of every game is in flight (the world waiting for actions):
    the run is live at every input, whatever the machine's speed."""

    def __init__(self, *args: Any, fuzzer: Fuzzer, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.fuzzer = fuzzer
        self.real_steps: list[StepRequest] = []
        self._states = _Before(self._states, self._in_step)  # type: ignore[assignment]

    def welcome(self, run: RunStart, msgs: Mapping[str, Welcome]) -> None:
        with self.fuzzer.cap.lock:
            self.fuzzer.cap.runs.append(run.run_id)
        super().welcome(run, msgs)

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        self.fuzzer.batch(msg.run_id, msg.game)
        return super().game_start(msg)

    def _in_step(self) -> None:
        step = self._current
        assert step is not None
        self.real_steps.append(step)
        if step.t == FUZZ_STEP:
            self.fuzzer.batch(step.run_id, step.game)


# ---------------------------------------------------------------------------- the test


def read_json(path: Path) -> dict[str, Any]:
    result: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return result


class _Errors(logging.Handler):
    """Records of exceptions Zenoh swallowed in this process's callbacks."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(self.format(record))


@pytest.mark.timeout(240)
def test_hypothesis_input_on_every_key_of_a_live_run(procs: ProcessGroup, tmp_path: Path) -> None:
    """Every input refused or dropped and counted, nothing crashed, the results unchanged."""
    began = time.monotonic()
    out, sim = tmp_path / "zenoh", tmp_path / "sim"
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=GAMES)
    run = procs.run_id("fuzz")
    endpoint = free_tcp_endpoint()
    stats = {a: tmp_path / f"{a}.stats.json" for a in AGENTS}
    cap = Captured()
    swallowed = _Errors()
    logging.getLogger("zenoh.handlers").addHandler(swallowed)
    hub: FuzzingHub | None = None
    try:
        with open_session(zenoh_config(listen=[endpoint])) as session, \
                open_session(zenoh_config(connect=[endpoint])) as mine:  # fmt: skip
            node = WorldNode(session, run, {a.name: a.kind for a in cfg.agents})
            taps = tap(mine, run, cap)
            fuzz = Fuzzer(mine, run, cap)
            agents = [procs.agent(a, run, a, endpoint, "--stats", str(stats[a])) for a in AGENTS]
            try:
                node.wait_for_agents(READY_TIMEOUT_S)
                hub = FuzzingHub(session, run, [a.name for a in cfg.agents], node.seating,
                                 deadlines=DEADLINES, fuzzer=fuzz)  # fmt: skip
                node.attach(hub)
                live, st_ = hub, hub.stats

                def factory(*_: Any) -> ZenohHub:
                    return live

                run_experiment(
                    cfg, out, hub_factory=factory, transport="zenoh", show_progress=False,
                    extra=lambda: {"wire": st_.summary(node.bad_joins)},
                )  # fmt: skip
            finally:
                if hub is not None:
                    node.closing = True
                    hub.shutdown()
                    hub.undeclare()
                fuzz.close()
                for t in taps:
                    t.undeclare()
                node.close()
    finally:
        logging.getLogger("zenoh.handlers").removeHandler(swallowed)
    codes = [a.wait(EXIT_TIMEOUT_S) for a in agents]
    elapsed = time.monotonic() - began
    assert hub is not None

    summary = read_json(out / "summary.json")
    wire, by_kind = summary["wire"], summary["wire"]["by_kind"]
    agent_stats = {a: read_json(p) for a, p in stats.items()}
    counts = (f"{fuzz.batches} batches, sent {dict(fuzz.sent)}, by input {dict(fuzz.labels)}, "
              f"error replies {dict(fuzz.codes)}; world wire {wire}; "
              f"agents {agent_stats}")  # fmt: skip
    print(f"\nfuzzing a live fig2b run ({elapsed:.1f} s): {counts}")
    assert codes == [0, 0], f"agents' exit codes {codes}: {counts}"
    assert not swallowed.records, swallowed.records
    assert fuzz.batches == 2 * 2 * GAMES and set(fuzz.sent) == {*QUERIED, *PUBLISHED}, counts
    assert fuzz.labels["replay"] > 0 and fuzz.labels["oversize"] > 0, counts
    # queries: one error reply each (checked as sent), each counted by its receiver
    assert wire["bad_joins"] == fuzz.sent["join"], counts
    for a in AGENTS:
        assert agent_stats[a]["bad_messages"] == fuzz.to[a], counts
    # actions: every one a counted drop, none missing
    assert sum(by_kind.get(k, 0) for k in ACT_DROPS) == fuzz.sent["act"], counts
    assert wire["missing_actions"] == 0 and wire["missing_replies"] == 0, counts
    assert wire["bad_replies"] == by_kind.get("bad_Action", 0), counts
    # states: each agent acted on exactly the real steps it was active in, dropped the rest
    for a in AGENTS:
        mine_ = sum(a in m.active and a in m.states for m in hub.real_steps)
        got = agent_stats[a]
        assert got["acted"] == mine_, f"{a} acted {got['acted']} times, not {mine_}: {counts}"
        dropped = got["bad_states"] + got["ignored_steps"]
        assert dropped == fuzz.sent["states"] + len(hub.real_steps) - mine_, counts
    assert summary["status"] == "complete", summary["status"]

    run_sim("fig2b", sim, "--seeds", "1", "--games", str(GAMES))
    assert_same_results(out, sim)
    assert read_json(sim / "summary.json")["world"] == summary["world"], counts


# ------------------------------------------------------- the replay it found (fixed)


def _observer() -> tuple[AgentEndpoint, list[str], Any]:
    """A welcomed observer endpoint of fig2b, and a log of its brain's calls."""
    cfg = load_experiment("fig2b")
    domain = load_domain(cfg.domain, failure=cfg.failure)
    welcome = welcomes(cfg, domain, cfg.agents, "fig2b-1", 1)["observer"]
    calls: list[str] = []

    class Logged(Agent):
        def game_end(self, msg: GameEnd) -> Any:
            calls.append("game_end")
            return super().game_end(msg)

        def settlement(self, msg: Settlement) -> None:
            calls.append("settlement")
            super().settlement(msg)

    factory: Callable[[WireAgentConfig], Agent] = Logged
    ep = AgentEndpoint("observer", Kind.OBSERVER, factory)
    ep.secret = bytes(32)
    ep.control(codec.encode(welcome))
    return ep, calls, welcome


def test_a_replayed_game_end_or_settlement_is_refused() -> None:
    """Found by the live fuzzing: the world's GameEnd of the game just played, replayed
    from ``world/game`` before the next GameStart, was learned from a second time (the
    observer's learner counted the game twice, its payments drew from its generator
    again: the results changed). Now a second GameEnd, a second Settlement, an offer
    round or a step after the end are refused and never reach the brain."""
    ep, calls, welcome = _observer()
    run = welcome.run_id
    start = welcome.model.start_states[0]
    ep.control(codec.encode(GameStart(run, 0, {"observer": int(start), "mentor": 0})))
    end = codec.encode(GameEnd(run, 0, {"observer": (int(start),)}, {"observer": 0.0}))
    ep.control(end)
    late = [
        end,
        codec.encode(StepRequest(run, 0, 99, {"observer": int(start)}, ("observer",))),
    ]
    with pytest.raises(RemoteProtocolError, match="after the game has ended"):
        ep.control(late[0])
    with pytest.raises(RemoteProtocolError, match="after the game has ended"):
        ep.states(late[1])
    settle = codec.encode(Settlement(run, 0))
    ep.control(settle)
    for data in (settle, end):
        with pytest.raises(RemoteProtocolError, match="after the game has settled"):
            ep.control(data)
    assert calls == ["game_end", "settlement"]
    assert (ep.stats.bad_messages, ep.stats.bad_states) == (3, 1)
    # the next game plays as before
    ep.control(codec.encode(GameStart(run, 1, {"observer": int(start), "mentor": 0})))
    ep.control(codec.encode(GameEnd(run, 1, {"observer": (int(start),)}, {"observer": 0.0})))
    assert calls == ["game_end", "settlement", "game_end"]
