"""Malformed bytes on every key a live process serves: an error reply, never a crash.

Against a real ``ail world`` waiting for its agents (``world/join/<name>``) and a real
``ail mentor`` (its ``agent/<name>/control`` queryable, and the ``world/states`` it
subscribes to) before its Welcome and between phases of a run, every ``session.get`` with
garbage —
no payload, empty, random, truncated, trailing bytes, not a map, a wrong protocol
version, an unknown or unexpected message type, a wrong field type, a missing or
unknown field, an oversize payload — comes back as exactly one error reply whose
:class:`protocol.codec.ErrorReply` names the offending field. Afterwards the process
still serves the run, whose results equal ``ail sim``'s byte for byte.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import msgpack
import numpy as np
import pytest
import zenoh
from conftest import (
    EXIT_TIMEOUT_S,
    READY_TIMEOUT_S,
    ProcessGroup,
    assert_same_results,
    read_events,
    run_sim,
    write_experiment,
)

from ail.config import AgentConfig, ConditionConfig, ExperimentConfig, load_experiment
from ail.session import run_experiment, welcomes
from mdp.domain import load_domain
from protocol import codec, keys
from protocol.codec import PROTOCOL_VERSION, ErrorReply
from protocol.messages import (
    Answers,
    GameEnd,
    GameStart,
    JoinRequest,
    Kind,
    Message,
    Offer,
    Proposals,
    RunStart,
    Settlement,
    Shutdown,
    StepRequest,
    Welcome,
)
from protocol.zconfig import free_tcp_endpoint, open_session, wait_for_tokens, zenoh_config
from world_server.node import WorldNode, ZenohHub
from world_server.wire import Deadlines

pytestmark = pytest.mark.usefixtures("no_stray_children")

GET_TIMEOUT_S: Final = 10.0
ANY: Final = "<any field>"
EXPERIMENT: Final = """\
games = 3
seeds = [1]
max_steps = 150

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
pricing = "bayes"
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"
"""


@dataclass(frozen=True)
class Case:
    """One malformed request and the field its error reply must name (None: none)."""

    label: str
    payload: bytes | None
    field: str | None
    code: str = "bad_message"  # "unauthenticated" for a complaint about the auth tag


def _pack(obj: object) -> bytes:
    return bytes(msgpack.packb(obj, use_bin_type=True))


def garbage(valid: bytes, field: str, bad: object, cap: int, seed: int) -> list[Case]:
    """Every kind of malformed request derived from one ``valid`` message.

    ``field`` of its body gets the ill-typed value ``bad``; ``cap`` is the receiver's
    size limit for what it accepts on this key (one byte more is oversize).
    """
    env = msgpack.unpackb(valid, raw=False)
    body = env["b"]
    assert field in body, f"{field} is not a field of {body['type']}"
    rng = np.random.default_rng(seed)
    return [
        Case("no payload", None, None),
        Case("empty payload", b"", None),
        Case("random bytes", rng.bytes(64), ANY),
        Case("truncated msgpack", valid[: len(valid) // 2], None),
        Case("trailing bytes", valid + b"\xc0", None),
        Case("not a map", _pack([1, 2, 3]), None),
        Case("wrong protocol version", _pack({**env, "v": PROTOCOL_VERSION + 1}), "v"),
        Case("unknown message type", _pack({**env, "b": {**body, "type": "NoSuch"}}), "b.type"),
        Case(
            "unexpected message type",
            _pack({**env, "b": {"type": "Ack", "agent": "x", "note": ""}}),
            "b.type",
        ),
        Case("wrong field type", _pack({**env, "b": {**body, field: bad}}), f"b.{field}"),
        Case(
            "missing field",
            _pack({**env, "b": {k: v for k, v in body.items() if k != field}}),
            f"b.{field}",
        ),
        Case("unknown field", _pack({**env, "b": {**body, "zzz": 1}}), "b.zzz"),
        Case("body not a map", _pack({**env, "b": 5}), "b"),
        Case("malformed auth tag", _pack({**env, "auth": b"short"}), "auth", "unauthenticated"),
        Case("oversize payload", b"\x80" * (cap + 1), None),
    ]


def cap_of(*types: type[Message]) -> int:
    return max(codec.limit_of(t) for t in types)


def ask(session: zenoh.Session, key: str, payload: bytes | None) -> list[Any]:
    if payload is None:
        return list(session.get(key, timeout=GET_TIMEOUT_S))
    return list(session.get(key, payload=payload, timeout=GET_TIMEOUT_S))


def error_reply(session: zenoh.Session, key: str, payload: bytes | None) -> ErrorReply:
    """The one error reply to a request (AssertionError if it is anything else)."""
    replies = ask(session, key, payload)
    assert len(replies) == 1, f"{key}: expected one reply, got {len(replies)}"
    (r,) = replies
    assert r.ok is None and r.err is not None, f"{key}: an ok reply to garbage"
    return codec.decode_error(r.err.payload.to_bytes())


def assert_refused(session: zenoh.Session, key: str, cases: list[Case]) -> int:
    """Each case gets an error reply with its code, naming its field; returns the count."""
    for case in cases:
        err = error_reply(session, key, case.payload)
        what = f"{key} / {case.label}: {err}"
        assert err.code == case.code, what
        if case.field != ANY:
            assert err.field == case.field, what
        if case.label == "oversize payload":
            assert "too large" in err.message and err.got == repr(len(case.payload or b"")), what
        if case.label == "wrong protocol version":
            assert (err.expected, err.got) == (str(PROTOCOL_VERSION), repr(PROTOCOL_VERSION + 1))
    return len(cases)


def summary(out: Path) -> dict[str, Any]:
    result: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return result


# ----------------------------------------------------------------- the world's join


@pytest.mark.timeout(180)
def test_world_join_refuses_garbage_and_still_runs(procs: ProcessGroup, tmp_path: Path) -> None:
    """Garbage and bad JoinRequests on world/join: error replies, counted; then the real
    agents join and the run equals ail sim."""
    exp = write_experiment(tmp_path, "robust_world", EXPERIMENT, domain="maze12")
    out = tmp_path / "zenoh"
    world = procs.world(exp, out)
    key = keys.join(world.run, "mentor")
    valid = codec.encode(JoinRequest("mentor", Kind.MENTOR))
    with open_session(zenoh_config(connect=[world.endpoint])) as s:
        wait_for_tokens(s, keys.alive(world.run, "world", "world"), 1, READY_TIMEOUT_S)
        sent = assert_refused(s, key, garbage(valid, "agent", 7, cap_of(JoinRequest), 1))
        refusals = [
            # (key's seat, request) -> (field, expected, got)
            ("mallory", JoinRequest("mallory", Kind.OBSERVER), "b.agent", "mentor | observer"),
            ("mentor", JoinRequest("observer", Kind.OBSERVER), "b.agent", "mentor"),
            ("mentor", JoinRequest("mentor", Kind.OBSERVER), "b.kind", "mentor (or a process "
             "that hosts it)"),
        ]  # fmt: skip
        for seat, req, field, expected in refusals:
            err = error_reply(s, keys.join(world.run, seat), codec.encode(req))
            assert (err.code, err.field, err.expected) == ("refused", field, expected), err
        sent += len(refusals)
        assert world.proc.poll() is None, "the world died of garbage"
    mentor = procs.agent("mentor", world.run, "mentor", world.endpoint)
    observer = procs.agent("observer", world.run, "observer", world.endpoint)
    assert (world.wait(), observer.wait(), mentor.wait()) == (0, 0, 0), world.stderr()
    assert summary(out)["wire"]["bad_joins"] == sent
    sim = tmp_path / "sim"
    run_sim(exp, sim)
    assert_same_results(out, sim)


# ------------------------------------------------------------ a live mentor agent


CONTROL: Final = (Welcome, GameStart, Proposals, Answers, GameEnd, Settlement, Shutdown)


def control_cases(name: str, seed: int) -> list[Case]:
    """Garbage for one agent's control queryable."""
    start = codec.encode(GameStart("r", 0, {name: 5}))
    return garbage(start, "game", "zero", cap_of(*CONTROL), seed)


def step_garbage(run_id: str, name: str, seed: int) -> list[bytes]:
    """Garbage published on the states key: no reply comes; the agent must drop it."""
    step = codec.encode(StepRequest(run_id, 0, 0, {name: 5}, (name,)))
    cases = garbage(step, "t", 1.5, cap_of(StepRequest), seed)
    stale = codec.encode(StepRequest(run_id, 10**6, 0, {name: 5}, (name,)))  # another game
    other_run = codec.encode(StepRequest("another-run", 0, 0, {name: 5}, (name,)))
    return [c.payload for c in cases if c.payload is not None] + [stale, other_run]


class ProbingHub(ZenohHub):
    """The real Zenoh hub; after every Welcome, and before game 1 (between phases), it
    fires every garbage request at one agent's control key and garbage states at every
    agent, and checks each error reply."""

    def __init__(self, *args: Any, target: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.target = target
        self.probes = 0
        self.cases = control_cases(target, seed=3)
        self.run_id = ""

    def probe(self) -> None:
        key = keys.agent_control(self.run, self.target)
        self.probes += assert_refused(self.session, key, self.cases)
        for data in step_garbage(self.run_id, self.target, seed=4):
            self.session.put(keys.states(self.run), data)

    def welcome(self, run: RunStart, msgs: Mapping[str, Welcome]) -> None:
        self.run_id = run.run_id
        super().welcome(run, msgs)
        self.probe()

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        if msg.game == 1:
            self.probe()
        return super().game_start(msg)


@pytest.mark.timeout(180)
def test_agent_queryables_refuse_garbage_and_the_run_is_unchanged(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """This process plays the world; a real observer and mentor join. The mentor's three
    keys get garbage before its Welcome and between phases; the run equals ail sim."""
    exp = write_experiment(tmp_path, "robust_agent", EXPERIMENT, domain="maze12")
    cfg = load_experiment(exp)
    out = tmp_path / "zenoh"
    run = procs.run_id("agent")
    endpoint = free_tcp_endpoint()
    hub: ProbingHub | None = None
    with open_session(zenoh_config(listen=[endpoint])) as session:
        node = WorldNode(session, run, {a.name: a.kind for a in cfg.agents})
        observer = procs.agent("observer", run, "observer", endpoint)
        mentor = procs.agent("mentor", run, "mentor", endpoint)
        try:
            node.wait_for_agents(READY_TIMEOUT_S)
            before = probe_before_welcome(session, run, cfg)
            deadlines = Deadlines(step=5.0, phase=30.0)
            hub = ProbingHub(session, run, [a.name for a in cfg.agents], node.seating,
                             target="mentor", deadlines=deadlines)  # fmt: skip
            live = hub

            def factory(
                c: ExperimentConfig, cond: ConditionConfig, seed: int,
                agents: tuple[AgentConfig, ...],
            ) -> ZenohHub:  # fmt: skip
                return live

            run_experiment(cfg, out, hub_factory=factory, transport="zenoh", show_progress=False)
            assert mentor.proc.poll() is None and observer.proc.poll() is None
        finally:
            if hub is not None:
                hub.shutdown()
                hub.undeclare()
            node.close()
    assert (observer.wait(EXIT_TIMEOUT_S), mentor.wait(EXIT_TIMEOUT_S)) == (0, 0)
    per_probe = len(control_cases("mentor", 0))
    assert before > 0
    assert hub is not None and hub.probes == 2 * per_probe  # after the Welcome, before game 1
    assert hub.stats.bad_replies == 0 and hub.stats.missing_actions == 0
    sim = tmp_path / "sim"
    run_sim(exp, sim)
    assert_same_results(out, sim)
    answers = [e for e in read_events(out) if e["type"] == "Answer"]
    assert answers, "no offer reached the mentor: its control key was not tested afterwards"
    assert all(e["reason"] != "timeout" for e in answers)


def probe_before_welcome(session: zenoh.Session, run: str, cfg: ExperimentConfig) -> int:
    """Joined but not welcomed: garbage, valid messages it cannot take yet, a second join."""
    sent = assert_refused(session, keys.agent_control(run, "mentor"), control_cases("mentor", 11))
    # well-formed, but before the Welcome: refused, naming what is missing
    start = codec.encode(GameStart("r", 0, {"mentor": 5}))
    err = error_reply(session, keys.agent_control(run, "mentor"), start)
    assert (err.code, err.field, err.expected) == ("bad_message", "b.type", "Welcome first")
    # a Welcome meant for another agent
    domain = load_domain(cfg.domain, failure=cfg.failure)
    other = welcomes(cfg, domain, cfg.agents, "probe", 1)["observer"]
    err = error_reply(session, keys.agent_control(run, "mentor"), codec.encode(other))
    assert (err.field, err.expected, err.got) == ("b.agent", "mentor", "'observer'")
    # a second join for a seat that is held (the real mentor keeps it)
    taken = codec.encode(JoinRequest("mentor", Kind.MENTOR))
    err = error_reply(session, keys.join(run, "mentor"), taken)
    assert (err.code, err.field, err.message) == ("refused", "b.agent", "the seat is taken")
    return sent + 2


def test_states_and_cells_outside_the_agents_model_are_refused_not_a_crash() -> None:
    """Well-formed messages whose states or cells its model does not have (PROTOCOL §7:
    a peer's bytes never crash a receiver): each is a RemoteProtocolError naming the
    field, counted, before the brain indexes its arrays with it (an IndexError there
    ends the agent as its own bug); a model whose arrays disagree is refused at decode."""
    from agent.brain import build_agent
    from agent.endpoint import AgentEndpoint
    from ail.config import resolve
    from ail.session import run_id
    from protocol.errors import RemoteProtocolError
    from protocol.messages import GameEnd, GameStart, Joined, Offer, Proposals, StepRequest

    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=2)
    agents = cfg.agents_for(cfg.conditions[0])
    rid = run_id(cfg, cfg.conditions[0].name, 1)
    w = welcomes(cfg, resolve(cfg), agents, rid, 1)
    S, C = w["observer"].model.n_states, w["observer"].model.n_cells

    def seated(name: str) -> AgentEndpoint:
        ep = AgentEndpoint(name, next(a.kind for a in agents if a.name == name), build_agent)
        ep.joined(codec.encode(Joined(name, b"k" * 32)))
        ep.control(codec.encode(w[name]))
        return ep

    def refused(call: Any, data: bytes, field: str) -> None:
        with pytest.raises(RemoteProtocolError) as err:
            call(data)
        assert err.value.field == field, err.value

    obs, men = seated("observer"), seated("mentor")
    refused(obs.control, codec.encode(GameStart(rid, 0, {"observer": S, "mentor": 0})),
            "b.states.observer")  # fmt: skip
    for ep in (obs, men):
        ep.control(codec.encode(GameStart(rid, 0, {"observer": 0, "mentor": 0})))
    refused(obs.states, codec.encode(StepRequest(rid, 0, 0, {"observer": S + 10**6,
                                                             "mentor": 0}, ("observer",))),
            "b.states.observer")  # fmt: skip
    assert obs.stats.bad_states == 1
    offer = Offer("observer:x", 0, "observer", "mentor", 0, C, 0, 1.0)
    refused(men.control, codec.encode(Proposals(rid, 0, (offer,))), "b.offers[0].cell")
    end = GameEnd(rid, 0, {"observer": (0, S + 5), "mentor": (0, 3 * S)}, {"observer": 0.0})
    refused(obs.control, codec.encode(end), "b.histories.observer[1]")
    # another agent's states are read through their cells: any int >= 0 is one
    obs.control(codec.encode(GameEnd(rid, 0, {"observer": (0,), "mentor": (0, 3 * S)}, {})))
    raw = msgpack.unpackb(codec.encode(w["observer"]))
    r = raw["b"]["model"]["R"]
    r["shape"], r["data"] = [S - 1], r["data"][:-8]  # one state short of terminal's
    with pytest.raises(RemoteProtocolError) as err:
        codec.decode(msgpack.packb(raw), type(w["observer"]))
    assert err.value.field == "b.model.R", err.value


def test_steps_of_a_game_it_was_never_started_on_mark_an_agent_behind() -> None:
    """An agent paused past the lease may never see the world's token go (its link is
    back before the token's end reaches it): the world freed its seat and plays on. The
    world's steps then name it in a game (or a run) it got no GameStart (Welcome) for:
    the endpoint notes that (``behind``), and its node asks for the seat again. A step of
    an earlier game, or one without it, or before any Welcome, marks nothing."""
    from agent.brain import build_agent
    from agent.endpoint import AgentEndpoint
    from ail.config import resolve
    from ail.session import run_id
    from protocol.errors import RemoteProtocolError
    from protocol.messages import GameStart, Joined, StepRequest

    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=3)
    agents = cfg.agents_for(cfg.conditions[0])
    rid = run_id(cfg, cfg.conditions[0].name, 1)
    w = welcomes(cfg, resolve(cfg), agents, rid, 1)
    ep = AgentEndpoint("mentor", Kind.MENTOR, build_agent)
    ep.joined(codec.encode(Joined("mentor", b"k" * 32)))
    both = {"observer": 0, "mentor": 0}

    def step(run: str, game: int, states: dict[str, int] = both) -> None:
        with pytest.raises(RemoteProtocolError):
            ep.states(codec.encode(StepRequest(run, game, 0, states, ("mentor",))))

    step(rid, 1)  # before its Welcome: it knows no run yet
    assert ep.behind is None
    ep.control(codec.encode(w["mentor"]))
    ep.control(codec.encode(GameStart(rid, 1, both)))
    step(rid, 0)  # an earlier game: late, not behind
    step(rid, 2, {"observer": 0})  # a later game without it
    assert ep.behind is None
    step(rid, 2)
    assert ep.behind == (rid, 2)
    step("fig2b__control__seed1", 0)  # a run it was not welcomed to
    assert ep.behind == ("fig2b__control__seed1", 0)


def test_an_error_replys_code_names_a_counter_only_if_it_is_a_protocol_code() -> None:
    """An agent's error reply is counted by its code; a code that is none of §7's (here
    60 kB with a newline and ANSI escapes, a new one each time) is ``error_other``: one
    agent grew summary.json to 5 MB with a counter per made-up code (attacker review)."""
    from protocol.messages import GameStart, Kind, Offers
    from world_server.wire import Inbox, Seating, WireHub

    hub = WireHub(["m"], Seating({"m": Kind.MENTOR}))
    about = {"m": GameStart("r", 0, {"m": 0})}
    codes = ["refused", "invalid_value", *(f"evil{i}\n\x1b[2J" + "x" * 60_000 for i in range(3))]
    for code in codes:
        Inbox(hub, Offers, about, signed=True).add("m", ErrorReply(code, None, None, None, ""))
    assert hub.stats.by_kind == {"error_refused": 1, "error_invalid_value": 1, "error_other": 3}
    assert hub.stats.bad_replies == 5


def test_an_action_is_bad_if_it_names_another_agent_and_stale_if_for_another_step() -> None:
    """docs/PROTOCOL.md §10: ``bad_Action`` is an Action that does not decode, is not
    signed by the agent whose key it came on, or names another agent (a clean-room
    review saw one signed by o2 on its own key in o1's name counted ``stale_Action``);
    ``stale_Action`` is a verified Action in its own name for another step, game or run."""
    from protocol.messages import Action, Kind, StepRequest
    from world_server.wire import Seating, WireHub

    seating = Seating({"o1": Kind.OBSERVER, "o2": Kind.OBSERVER})
    seating.secrets |= {"o1": b"1" * 32, "o2": b"2" * 32}
    hub = WireHub(["o1", "o2"], seating)
    step = StepRequest("r", 3, 7, {"o1": 0, "o2": 0}, ("o1", "o2"))

    def sent(agent: str, signer: str, **changes: object) -> int | None:
        fields = {"run_id": "r", "game": 3, "t": 7, "agent": agent, "action": 2} | changes
        data = codec.encode(Action(**fields), secret=seating.secrets[signer])  # type: ignore[arg-type]
        return hub.action_of(signer, data, step)

    assert sent("o2", "o2") == 2
    assert sent("o1", "o2") is None  # o2's own key and secret, o1's name
    assert hub.stats.by_agent == {"o2": {"bad_Action": 1}} and hub.stats.bad_replies == 1
    assert sent("o2", "o2", t=8) is None and sent("o2", "o2", game=2) is None
    assert sent("o2", "o2", run_id="q") is None
    assert hub.stats.by_agent == {"o2": {"bad_Action": 1, "stale_Action": 3}}
    assert hub.stats.bad_replies == 1
    data = codec.encode(Action("r", 3, 7, "o2", 1), secret=seating.secrets["o2"])
    assert hub.action_of("o1", data, step) is None  # o2's Action on o1's key: not o1's secret
    assert hub.stats.by_agent["o1"] == {"bad_Action": 1}
