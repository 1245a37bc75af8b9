"""The world as router enforces who may say what (``protocol.acl``), over real sessions.

One router session opened from the world's generated config, client sessions from the
agents' and the watcher's, all on loopback. What the world sends reaches the agents;
the same message sent by another process in the world's or in another agent's name is
dropped by the router, and a wrong password does not even open a session.
"""

from __future__ import annotations

import stat
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from protocol import keys
from protocol.acl import WATCHER, WORLD, access_control, write_deployment
from protocol.errors import InvalidValueError
from protocol.zconfig import free_tcp_endpoint, open_session, wait_for_tokens, zenoh_config

RUN = "acl-test"
AGENTS = ("observer", "mentor")
WAIT_S = 5.0


# ------------------------------------------------------------------ the files


def test_deployment_files(tmp_path: Path) -> None:
    files = write_deployment(RUN, AGENTS, "tcp/127.0.0.1:7447", tmp_path,
                             passwords={"mentor": "m-secret"})  # fmt: skip
    assert set(files) == {WORLD, WATCHER, *AGENTS}
    users = (tmp_path / "users.txt").read_text().splitlines()
    assert [u.split(":")[0] for u in users] == [WORLD, "observer", "mentor", WATCHER]
    assert "mentor:m-secret" in users
    assert len({u.split(":")[1] for u in users}) == 4  # everyone its own password
    for path in [tmp_path / "users.txt", *files.values()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path  # only the owner reads


@pytest.mark.parametrize(
    ("agents", "field"),
    [(("world", "mentor"), "agents"), (("watcher",), "agents"), (("a", "a"), "agents"),
     (("bad name",), "agent")],
)  # fmt: skip
def test_bad_agent_lists_are_refused(agents: tuple[str, ...], field: str) -> None:
    with pytest.raises(InvalidValueError) as err:
        access_control(RUN, agents)
    assert err.value.field == field


def test_a_password_with_a_colon_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InvalidValueError, match="passwords"):
        write_deployment(RUN, AGENTS, "tcp/127.0.0.1:7447", tmp_path, passwords={"mentor": "a:b"})


# ------------------------------------------------------------------ enforcement


@dataclass
class Net:
    world: zenoh.Session
    sessions: dict[str, zenoh.Session]
    files: dict[str, Path]
    seen: dict[str, list[bytes]] = field(default_factory=dict)  # key -> payloads (mentor)

    def __getitem__(self, name: str) -> zenoh.Session:
        return self.sessions[name]


@pytest.fixture
def net(tmp_path: Path) -> Iterator[Net]:
    """The world (router, ACL) and clients; the mentor serves its control and act keys."""
    endpoint = free_tcp_endpoint()
    files = write_deployment(RUN, AGENTS, endpoint, tmp_path)
    with open_session(zenoh_config(config_file=str(files[WORLD]))) as world:
        clients = {n: zenoh.open(zenoh_config(config_file=str(files[n])))
                   for n in (*AGENTS, WATCHER)}  # fmt: skip
        try:
            n = Net(world, clients, files)
            mentor = clients["mentor"]
            entities = []
            for key in (keys.agent_control(RUN, "mentor"),):
                n.seen[key] = []

                def serve(q: zenoh.Query, key: str = key) -> None:
                    n.seen[key].append(q.payload.to_bytes() if q.payload else b"")
                    q.reply(key, b"from mentor")

                entities.append(mentor.declare_queryable(key, serve))
            entities.append(mentor.liveliness().declare_token(keys.alive(RUN, "mentor", "mentor")))
            wait_for_tokens(world, keys.alive(RUN, "mentor", "mentor"), timeout=WAIT_S)
            yield n
            for e in entities:
                e.undeclare()
        finally:
            for s in clients.values():
                s.close()


def sync(session: zenoh.Session) -> None:
    """A round trip on ``session``'s link to the router: had the router taken an earlier
    message of this session, it would have forwarded it before this answer came back."""
    assert list(session.liveliness().get(keys.alive_all(RUN), timeout=WAIT_S))


def replies(session: zenoh.Session, key: str, payload: bytes) -> list[bytes]:
    return [
        r.ok.payload.to_bytes()
        for r in session.get(
            key, payload=payload, timeout=WAIT_S, consolidation=zenoh.ConsolidationMode.NONE
        )  # every reply
        if r.ok is not None
    ]


def test_only_the_world_commands_an_agent(net: Net) -> None:
    key = keys.agent_control(RUN, "mentor")
    assert replies(net.world, key, b"step") == [b"from mentor"]
    for forger in ("observer", WATCHER):
        assert replies(net[forger], key, b"forged") == []
    assert net.seen[key] == [b"step"]  # the forged queries never reached the mentor


def test_no_one_answers_in_another_agents_name(net: Net) -> None:
    key = keys.agent_control(RUN, "mentor")
    impostor = net["observer"].declare_queryable(key, lambda q: q.reply(key, b"from impostor"))
    try:
        token = net["observer"].liveliness().declare_token(keys.alive(RUN, "observer", "x"))
        wait_for_tokens(net.world, keys.alive(RUN, "observer", "x"), timeout=WAIT_S)
        assert replies(net.world, key, b"welcome") == [b"from mentor"]
        token.undeclare()
    finally:
        impostor.undeclare()


def test_only_the_world_publishes_world_keys(net: Net) -> None:
    got: list[bytes] = []
    real = threading.Event()

    def on_sample(s: zenoh.Sample) -> None:
        got.append(s.payload.to_bytes())
        if got[-1] == b"real":
            real.set()

    key = keys.states(RUN)
    with net[WATCHER].declare_subscriber(key, on_sample):  # the watcher may listen
        wait_for_tokens(net.world, keys.alive(RUN, "mentor", "mentor"), timeout=WAIT_S)
        pub = net.world.declare_publisher(key)
        # the subscription is routable once the world sees a matching subscriber
        matched = threading.Event()
        listener = pub.declare_matching_listener(lambda st: matched.set() if st.matching else None)
        assert matched.wait(WAIT_S) or pub.matching_status.matching
        net["observer"].put(key, b"forged")
        # a round trip on the observer's link: had the router taken the put, it would
        # have forwarded it to the mentor before this reply came back
        sync(net["observer"])
        pub.put(b"real")
        assert real.wait(WAIT_S)
        listener.undeclare()
        pub.undeclare()
    assert got == [b"real"]


def test_only_an_agent_publishes_its_actions(net: Net) -> None:
    got: list[bytes] = []
    real = threading.Event()

    def on_sample(s: zenoh.Sample) -> None:
        got.append(s.payload.to_bytes())
        if got[-1] == b"real":
            real.set()

    key = keys.act(RUN, "mentor")
    with net.world.declare_subscriber(keys.act_all(RUN), on_sample):
        # each client's put crosses the router, which had the world's subscriber declared
        for forger in ("observer", WATCHER):
            net[forger].put(key, b"forged")
            sync(net[forger])
        net["mentor"].put(key, b"real")
        assert real.wait(WAIT_S)
    assert got == [b"real"]


def test_no_one_holds_the_worlds_token(net: Net) -> None:
    seen: list[str] = []
    token_key = keys.alive(RUN, WORLD, WORLD)
    with (
        net["mentor"]
        .liveliness()
        .declare_subscriber(
            keys.alive_all(RUN), lambda s: seen.append(str(s.key_expr)), history=True
        )
    ):
        forged = net["observer"].liveliness().declare_token(token_key)
        own = net["observer"].liveliness().declare_token(keys.alive(RUN, "observer", "observer"))
        wait_for_tokens(net["mentor"], keys.alive(RUN, "observer", "observer"), timeout=WAIT_S)
        forged.undeclare()
        own.undeclare()
    assert token_key not in seen


def test_a_wrong_password_does_not_open_a_session(net: Net, tmp_path: Path) -> None:
    text = net.files["observer"].read_text()
    bad = tmp_path / "bad.json5"
    bad.write_text(text.replace('"password": "', '"password": "x'))
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh_config(config_file=str(bad)))


def test_ail_acl_writes_a_deployment(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ail.cli import main

    out = tmp_path / "secrets"
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/10.0.0.5:7447",
                 "--out", str(out)]) == 0  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == [
        "mentor.json5", "observer.json5", "users.txt", "watcher.json5", "world.json5",
    ]  # fmt: skip
    assert "--config" in capsys.readouterr().out
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/nowhere", "--out",
                 str(tmp_path / "x")]) == 2  # fmt: skip
    assert "endpoint" in capsys.readouterr().err
