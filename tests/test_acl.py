"""The run's router enforces who may say what (``protocol.acl``), over real sessions.

One router session opened from the world's generated config, client sessions from the
agents' and the watcher's, all on loopback: the probe matrix (tests/acl_probe.py) tries
every subject, action and key expression — wide selectors included — and finds each role
gets what it needs and nothing else; the same matrix catches a weakened policy; a wrong
password does not even open a session.
"""

from __future__ import annotations

import argparse
import json
import os
import stat
from pathlib import Path
from typing import Final

import acl_probe
import pytest
import zenoh

from protocol.acl import WATCHER, WORLD, access_control, write_deployment
from protocol.errors import InvalidValueError
from protocol.messages import Kind
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config

RUN = "acl-test"
AGENTS = ("observer", "mentor")
SEATS = {"observer": Kind.OBSERVER, "mentor": Kind.MENTOR}


# ------------------------------------------------------------------ the files


def test_deployment_files(tmp_path: Path) -> None:
    files = write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", tmp_path,
                             passwords={"mentor": "m-secret"})  # fmt: skip
    assert set(files) == {WORLD, WATCHER, *AGENTS}
    users = (tmp_path / "users.txt").read_text().splitlines()
    # the world is the router: it logs in nowhere, so nobody can log in as the world
    assert [u.split(":")[0] for u in users] == ["observer", "mentor", WATCHER]
    assert "password" not in json.dumps(json.loads(files[WORLD].read_text()))
    assert "mentor:m-secret" in users
    assert len({u.split(":")[1] for u in users}) == 3  # everyone its own password
    for path in [tmp_path / "users.txt", *files.values()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path  # only the owner reads


def test_files_planted_before_are_replaced_not_written_through(tmp_path: Path) -> None:
    """Another process that could write the folder earlier leaves a world-readable file
    and a symlink to a file it reads: neither gets a password."""
    out = tmp_path / "out"
    out.mkdir(mode=0o700)
    planted = out / "users.txt"
    planted.write_text("")
    planted.chmod(0o666)
    bait = tmp_path / "bait.txt"
    bait.write_text("")
    bait.chmod(0o666)
    (out / f"{WATCHER}.json5").symlink_to(bait)
    write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", out)
    assert stat.S_IMODE(planted.stat().st_mode) == 0o600
    assert not (out / f"{WATCHER}.json5").is_symlink() and bait.read_text() == ""
    assert sorted(p.name for p in out.iterdir()) == sorted(  # no temporary file left
        ["users.txt", f"{WORLD}.json5", f"{WATCHER}.json5", *(f"{a}.json5" for a in AGENTS)]
    )


@pytest.mark.parametrize("mode", [0o777, 0o770], ids=["anyone", "its_group"])
def test_a_folder_other_users_can_write_is_refused(tmp_path: Path, mode: int) -> None:
    out = tmp_path / "open"
    out.mkdir()
    out.chmod(mode)  # no sticky bit: they could swap the files after they are written
    with pytest.raises(InvalidValueError, match="other users cannot write"):
        write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", out)
    assert list(out.iterdir()) == []


NOBODY: Final = 65534  # uid and gid of nobody / nogroup (Debian), another user's
AS_ROOT = pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")


def _refused(directory: Path) -> str:
    with pytest.raises(InvalidValueError, match="no other user can replace") as err:
        write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", directory)
    return str(err.value)


def test_a_folder_under_one_anyone_can_write_is_refused_unless_sticky(tmp_path: Path) -> None:
    """Another user who may write a folder above the secrets' can rename the secrets'
    folder away and put their own in its place, configs without logins or access control
    included (attacker review); with the sticky bit (as /tmp has) they cannot; nothing
    is made under a refused folder, and a missing parent is made private."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    assert f"{shared} may be written by any user (mode 777)" in _refused(shared / "a" / "b")
    assert list(shared.iterdir()) == []  # nothing made under it
    shared.chmod(0o1777)
    write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", shared / "new" / "secrets")
    assert stat.S_IMODE((shared / "new").stat().st_mode) == 0o700


@AS_ROOT
def test_a_folder_under_one_another_user_owns_or_whose_group_writes_is_refused(
    tmp_path: Path,
) -> None:
    """A parent owned by ``nobody`` (the attacker review's case), or writable by a group
    with other members, is refused; writable by this user's own private group (a umask of
    002 under user private groups makes every new folder so) is not."""
    owned = tmp_path / "owned"
    owned.mkdir()
    os.chown(owned, NOBODY, -1)
    assert f"{owned} belongs to uid {NOBODY}" in _refused(owned / "secrets")
    group = tmp_path / "group"
    group.mkdir()
    group.chmod(0o770)
    os.chown(group, -1, NOBODY)  # nogroup: the primary group of nobody, not ours alone
    assert f"{group} may be written by the members of group {NOBODY}" in _refused(group / "s")
    own = tmp_path / "own"
    own.mkdir()
    own.chmod(0o775)  # root's group 0: root's alone on this machine
    write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", own / "secrets")
    import grp
    import pwd

    empty = [g.gr_gid for g in grp.getgrall() if not g.gr_mem and g.gr_gid != 0
             and all(u.pw_gid != g.gr_gid for u in pwd.getpwall())]  # fmt: skip
    if empty:  # an empty group not ours (staff, tty): a process may hold it anyway
        other = tmp_path / "other"
        other.mkdir()
        other.chmod(0o775)
        os.chown(other, -1, empty[0])
        assert f"members of group {empty[0]}" in _refused(other / "secrets")


@AS_ROOT
def test_a_link_on_the_way_is_checked_as_the_kernel_walks_it(tmp_path: Path) -> None:
    """A link another user owns can be repointed later, even in a sticky folder (code
    review: the check followed it); ``..`` after a link goes where the link went, not
    back where it was written (it was checked before the link was resolved)."""
    sticky, mine = tmp_path / "sticky", tmp_path / "mine"
    sticky.mkdir()
    sticky.chmod(0o1777)
    mine.mkdir()
    (sticky / "evil").symlink_to(mine)
    os.lchown(sticky / "evil", NOBODY, -1)
    assert f"{sticky / 'evil'} is a link belonging to uid {NOBODY}" in _refused(
        sticky / "evil" / "secrets"
    )
    theirs = tmp_path / "theirs"
    (theirs / "inner").mkdir(parents=True)
    os.chown(theirs, NOBODY, -1)
    (mine / "link").symlink_to(theirs / "inner")
    assert f"{theirs} belongs to uid {NOBODY}" in _refused(mine / "link" / ".." / "secrets")


def test_a_config_another_user_could_change_is_warned_of(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from protocol.zconfig import add_zenoh_args, config_from_args

    ap = argparse.ArgumentParser()
    add_zenoh_args(ap)
    conf = tmp_path / "world.json5"
    conf.write_text('{"mode": "peer"}')
    config_from_args(ap.parse_args(["--config", str(conf)]))
    assert capsys.readouterr().err == ""
    conf.chmod(0o666)
    config_from_args(ap.parse_args(["--config", str(conf)]))
    assert f"{conf} may be written by any user (mode 666)" in capsys.readouterr().err
    conf.chmod(0o600)
    tmp_path.chmod(0o777)
    config_from_args(ap.parse_args(["--config", str(conf)]))
    assert f"{tmp_path} may be written by any user" in capsys.readouterr().err
    tmp_path.chmod(0o700)
    with pytest.raises(InvalidValueError):  # a missing file is the error, with no warning
        config_from_args(ap.parse_args(["--config", str(tmp_path / "missing.json5")]))
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("agents", "field"),
    [(("world", "mentor"), "agents"), (("watcher",), "agents"), (("bad name",), "agent")],
)  # fmt: skip
def test_bad_agent_lists_are_refused(agents: tuple[str, ...], field: str) -> None:
    with pytest.raises(InvalidValueError) as err:
        access_control(RUN, dict.fromkeys(agents, Kind.OBSERVER))
    assert err.value.field == field


def test_a_password_with_a_colon_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InvalidValueError, match="passwords"):
        write_deployment(RUN, SEATS, "tcp/127.0.0.1:7447", tmp_path, passwords={"mentor": "a:b"})


# ------------------------------------------------------------------ enforcement


@pytest.mark.parametrize("router", [False, True], ids=["world-as-router", "router-apart"])
def test_every_probe_of_the_matrix_gets_what_its_role_needs_and_nothing_else(
    tmp_path: Path, router: bool
) -> None:
    """Every subject × action × key expression, concrete keys and wildcards alike
    (``**``, ``ail/*/...``, ``ail/<run>/**``, ...), against real sessions; the same policy
    whether the world is the router or a router runs apart (``ail acl --router``)."""
    files = write_deployment(acl_probe.RUN, SEATS, free_tcp_endpoint(), tmp_path, router=router)
    outcomes = acl_probe.run_matrix(files)
    assert len(outcomes) > 3000
    needed = [o for o in outcomes if o.allowed]
    assert len(needed) >= 10  # the protocol's own flows do work through the router
    bad = acl_probe.violations(outcomes)
    assert bad == [], "\n".join(map(str, bad[:20]))


def _weaken(
    files: dict[str, Path], user: str, flows: list[str], messages: list[str], key: str
) -> None:
    """Add one allow rule for ``user`` to the world's policy (what a careless edit does)."""
    conf = json.loads(files[WORLD].read_text())
    acl = conf["access_control"]
    acl["rules"].append({"id": "weakened", "permission": "allow", "flows": flows,
                         "messages": messages, "key_exprs": [key]})  # fmt: skip
    for policy in acl["policies"]:
        if policy["subjects"] == [f"user-{user}"]:
            policy["rules"].append("weakened")
    files[WORLD].write_text(json.dumps(conf))


R = acl_probe.RUN
IN, BOTH = ["ingress"], ["ingress", "egress"]


@pytest.mark.parametrize(
    ("user", "flows", "messages", "key"),
    [
        ("observer", IN, ["put"], f"ail/{R}/world/**"),  # forge the world's states
        # serve the mentor's control key (both flows: the router must also pass it the query)
        ("observer", BOTH, ["declare_queryable", "reply", "query"], f"ail/{R}/agent/mentor/**"),
        ("mentor", IN, ["query"], f"ail/{R}/agent/*/control"),  # command the agents
        ("observer", IN, ["liveliness_token"], f"ail/{R}/alive/world/*"),  # be the world
        (WATCHER, IN, ["put", "query"], "**"),  # the listen-only watcher speaks
    ],
)
def test_the_matrix_catches_a_weakened_policy(
    tmp_path: Path, user: str, flows: list[str], messages: list[str], key: str
) -> None:
    """The probe fails when the access policy is weakened: a check that can fail."""
    files = write_deployment(R, SEATS, free_tcp_endpoint(), tmp_path)
    _weaken(files, user, flows, messages, key)
    bad = acl_probe.violations(acl_probe.run_matrix(files))
    assert any(o.subject == user for o in bad), bad[:5]  # its own forbidden probe got through


def test_a_default_allow_policy_is_caught(tmp_path: Path) -> None:
    files = write_deployment(acl_probe.RUN, SEATS, free_tcp_endpoint(), tmp_path)
    conf = json.loads(files[WORLD].read_text())
    conf["access_control"]["default_permission"] = "allow"
    files[WORLD].write_text(json.dumps(conf))
    bad = acl_probe.violations(acl_probe.run_matrix(files))
    assert {o.subject for o in bad} >= {"observer", "mentor", WATCHER}


def test_a_wrong_password_does_not_open_a_session(tmp_path: Path) -> None:
    files = write_deployment(acl_probe.RUN, SEATS, free_tcp_endpoint(), tmp_path)
    text = files["observer"].read_text()
    bad = tmp_path / "bad.json5"
    bad.write_text(text.replace('"password": "', '"password": "x'))
    with open_session(zenoh_config(config_file=str(files[WORLD]))):
        with open_session(zenoh_config(config_file=str(files["observer"]))):
            pass  # the right password opens a session
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config(config_file=str(bad)))


def test_the_router_refuses_a_message_larger_than_any_protocol_message(tmp_path: Path) -> None:
    """An agent publishing 20 MiB on its own act key (allowed: its key) gets nothing
    through: every link caps a message at twice the codec's 8 MiB; a small put passes."""
    import threading

    from protocol import codec, keys
    from protocol.acl import MAX_LINK_MESSAGE_BYTES

    assert MAX_LINK_MESSAGE_BYTES < 20 * 2**20
    files = write_deployment(acl_probe.RUN, SEATS, free_tcp_endpoint(), tmp_path)
    got: list[int] = []
    arrived = threading.Event()

    def on_act(sample: zenoh.Sample) -> None:
        got.append(len(sample.payload.to_bytes()))
        arrived.set()

    key = keys.act(acl_probe.RUN, "observer")
    with open_session(zenoh_config(config_file=str(files[WORLD]))) as world:
        sub = world.declare_subscriber(keys.act_all(acl_probe.RUN), on_act)
        with open_session(zenoh_config(config_file=str(files["observer"]))) as agent:
            pub = agent.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(b"x" * (20 * 2**20))
            pub.put(b"small")  # after the big one: its arrival says the big one was refused
            assert arrived.wait(10.0) or got, "nothing arrived at all"
        sub.undeclare()
    assert max(got, default=0) < codec.MAX_MESSAGE_BYTES, got


def test_ail_acl_writes_a_deployment(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ail.cli import main

    out = tmp_path / "secrets"
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/10.0.0.5:7447",
                 "--out", str(out)]) == 0  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == [
        "mentor.json5", "observer.json5", "users.txt", "watcher.json5", "world.json5",
    ]  # fmt: skip
    assert "--config" in capsys.readouterr().out
    users = (out / "users.txt").read_text()
    again = ["acl", "fig2b", "--run", "r1", "--listen", "tcp/10.0.0.5:7447", "--out", str(out)]
    assert main(again) == 2  # a deployment's passwords are not replaced unasked
    assert "holds a deployment" in capsys.readouterr().err
    assert (out / "users.txt").read_text() == users
    assert main([*again, "--force"]) == 0 and (out / "users.txt").read_text() != users
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/nowhere", "--out",
                 str(tmp_path / "x")]) == 2  # fmt: skip
    assert "endpoint" in capsys.readouterr().err


def test_a_folder_an_acl_lets_another_user_write_is_refused(tmp_path: Path) -> None:
    """A POSIX ACL entry ``user:nobody:rwx`` shows as mode 775, its group bits the ACL's
    mask: read as this user's private group, it passed (attacker review), and nobody
    could swap the secrets' folder."""
    import struct

    shared = tmp_path / "shared"
    shared.mkdir(mode=0o755)
    entries = [(0x01, 7, 0xFFFFFFFF), (0x02, 7, NOBODY), (0x04, 5, 0xFFFFFFFF),
               (0x10, 7, 0xFFFFFFFF), (0x20, 5, 0xFFFFFFFF)]  # fmt: skip
    acl = struct.pack("<I", 2) + b"".join(struct.pack("<HHI", *e) for e in entries)
    try:
        os.setxattr(shared, "system.posix_acl_access", acl)
    except OSError as err:
        pytest.skip(f"this file system keeps no POSIX ACLs: {err}")
    assert stat.S_IMODE(shared.stat().st_mode) == 0o775
    assert f"{shared} may be written by uid {NOBODY} (its ACL)" in _refused(shared / "dep")
