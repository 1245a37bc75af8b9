"""Key expressions: the table of docs/PROTOCOL.md, validation, parsing, and Zenoh's own
matching of the wildcard selectors (one step query reaches every agent, and nothing else)."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.errors import InvalidValueError, RemoteProtocolError


def test_key_table_by_hand() -> None:
    r = "exp-1.s3"
    assert keys.join(r, "obs_0") == "ail/exp-1.s3/world/join/obs_0"
    assert keys.join_all(r) == "ail/exp-1.s3/world/join/*"
    assert keys.game(r) == "ail/exp-1.s3/world/game"
    assert keys.states(r) == "ail/exp-1.s3/world/states"
    assert keys.events(r) == "ail/exp-1.s3/world/events"
    assert keys.act(r, "obs_0") == "ail/exp-1.s3/agent/obs_0/act"
    assert keys.act_all(r) == "ail/exp-1.s3/agent/*/act"
    assert keys.agent_control(r, "m") == "ail/exp-1.s3/agent/m/control"
    assert keys.control_all(r) == "ail/exp-1.s3/agent/*/control"
    assert keys.alive(r, "mentor", "m") == "ail/exp-1.s3/alive/mentor/m"
    assert keys.alive_role(r, "observer") == "ail/exp-1.s3/alive/observer/*"
    assert keys.alive_all(r) == "ail/exp-1.s3/alive/*/*"
    assert keys.bench(r, "echo") == "ail/exp-1.s3/bench/echo"
    assert keys.run_all(r) == "ail/exp-1.s3/**"


@pytest.mark.parametrize(
    "bad", ["", "a/b", "a*", "**", "a$b", "a#", "a?x", "a b", "é", ".", "..", "x" * 65, 3, None]
)
def test_bad_names_are_refused_with_the_field(bad: object) -> None:
    with pytest.raises(InvalidValueError) as info:
        keys.act("run", bad)  # type: ignore[arg-type]  # on purpose
    assert info.value.field == "agent"
    with pytest.raises(InvalidValueError) as info:
        keys.states(bad)  # type: ignore[arg-type]
    assert info.value.field == "run"


def test_roles_are_a_closed_set() -> None:
    with pytest.raises(InvalidValueError) as info:
        keys.alive("r", "spy", "x")
    assert info.value.field == "role"
    assert "observer" in (info.value.expected or "")


def test_every_key_is_a_canonical_zenoh_key() -> None:
    built = [
        keys.join("r", "a"),
        keys.join_all("r"),
        keys.states("r"),
        keys.events("r"),
        keys.act("r", "a.b-c_d"),
        keys.act_all("r"),
        keys.alive_all("r"),
        keys.run_all("r"),
    ]
    for k in built:
        assert str(zenoh.KeyExpr.autocanonize(k)) == k
        zenoh.KeyExpr(k)  # raises on an invalid key expression


def test_wildcards_match_exactly_their_keys() -> None:
    ke = zenoh.KeyExpr
    step = ke(keys.act_all("r"))
    assert step.includes(keys.act("r", "obs")) and step.includes(keys.act("r", "m2"))
    assert not step.intersects(keys.act("r2", "obs"))  # another run
    assert not step.intersects(keys.agent_control("r", "obs"))
    assert not step.intersects(keys.join("r", "obs"))
    assert ke(keys.control_all("r")).includes(keys.agent_control("r", "obs"))
    assert ke(keys.join_all("r")).includes(keys.join("r", "m"))
    assert not ke(keys.join_all("r")).intersects(keys.states("r"))
    alive = ke(keys.alive_all("r"))
    assert alive.includes(keys.alive("r", "world", "world"))
    assert alive.includes(keys.alive("r", "mentor", "m"))
    assert not alive.intersects(keys.act("r", "m"))
    mentors = ke(keys.alive_role("r", "mentor"))
    assert mentors.includes(keys.alive("r", "mentor", "m"))
    assert not mentors.intersects(keys.alive("r", "observer", "m"))
    assert not ke(keys.states("r")).intersects(keys.events("r"))
    assert ke(keys.run_all("r")).includes(keys.events("r"))
    assert not ke(keys.run_all("r")).intersects(keys.states("r2"))


name = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True).filter(lambda s: set(s) != {"."})


@settings(max_examples=100, deadline=None)
@given(run=name, agent=name, role=st.sampled_from(keys.ROLES))
def test_parse_inverts_build(run: str, agent: str, role: str) -> None:
    assert keys.parse_act(keys.act(run, agent)) == (run, agent)
    assert keys.parse_agent_control(keys.agent_control(run, agent)) == (run, agent)
    assert keys.parse_join(keys.join(run, agent)) == (run, agent)
    assert keys.parse_alive(keys.alive(run, role, agent)) == (run, role, agent)
    assert keys.parse_key(keys.bench(run, agent)) == keys.KeyInfo("bench", run, agent)
    for fn in (keys.game, keys.states, keys.events):
        assert keys.parse_key(fn(run)) == keys.KeyInfo(fn.__name__, run)


@pytest.mark.parametrize(
    "key",
    [
        "ail/r/agent/*/act",  # a selector, not a concrete key
        "ail/r/agent/a/b/act",
        "ail/r/agent/a/jump",
        "ail/*/world/join/a",
        "ail/r/world/join",
        "ail/r/world/join/*",
        "ail/r/world",
        "zenoh/r/world/join",
        "ail/r/alive/spy/x",
        "ail/r/alive/mentor",
        "ail",
        "",
        b"ail/r/world/states",
    ],
)
def test_parse_refuses_foreign_keys(key: object) -> None:
    with pytest.raises(RemoteProtocolError) as info:
        keys.parse_key(key)
    assert info.value.field == "key"


def test_parse_kind_must_match() -> None:
    with pytest.raises(RemoteProtocolError, match="act key"):
        keys.parse_act(keys.agent_control("r", "m"))
    with pytest.raises(RemoteProtocolError, match="join key"):
        keys.parse_join(keys.act("r", "m"))
    with pytest.raises(RemoteProtocolError):
        keys.parse_alive(keys.act("r", "m"))
