"""TLS for secure runs across hosts (``ail acl --tls``, ``write_deployment(tls=True)``).

Against real Zenoh sessions on loopback: a router from the written world config and a
client from an agent's exchange a put over ``tls/`` (EC P-256, Ed25519 and RSA-2048 keys;
an IP address and a DNS name in the server certificate); the access-control matrix of
tests/test_acl.py holds over TLS; a client refuses a router whose certificate names
another host or comes from another CA; the router refuses a client with a certificate of
another CA, with none, with a wrong password, or over plain TCP; a valid certificate of
another name than the login gets nothing. And ``ail run --secure --tls`` writes what
``ail sim`` writes.
"""

from __future__ import annotations

import json
import os
import stat
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import acl_probe
import pytest
import zenoh
from conftest import assert_same_results, processes_matching, run_sim, wait_until
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

import protocol
from protocol import keys
from protocol.acl import WATCHER, WORLD, tls_endpoint, write_deployment
from protocol.errors import InvalidValueError
from protocol.messages import Kind
from protocol.zconfig import free_tcp_endpoint, open_session, zenoh_config

RUN = "tls-test"
SEATS = {"observer": Kind.OBSERVER, "mentor": Kind.MENTOR}
CLIENTS = ("observer", "mentor", WATCHER)
WAIT_S = 5.0


def deploy(directory: Path, host: str = "127.0.0.1", **kw: Any) -> dict[str, Path]:
    """A TLS deployment of RUN in ``directory`` on a free port of ``host``."""
    port = free_tcp_endpoint().rpartition(":")[2]
    return write_deployment(RUN, SEATS, f"tcp/{host}:{port}", directory, tls=True, **kw)


def variant(files: dict[str, Path], user: str, edit: Callable[[dict[str, Any]], None]) -> Path:
    """A copy of ``user``'s config changed by ``edit`` (what a misconfigured or hostile
    process would use)."""
    conf = json.loads(files[user].read_text())
    edit(conf)
    path = files[user].with_name(f"{user}-variant.json5")
    path.write_text(json.dumps(conf))
    return path


def link(conf: dict[str, Any]) -> dict[str, Any]:
    tls: dict[str, Any] = conf["transport"]["link"]["tls"]
    return tls


def session(path: Path) -> zenoh.Session:
    return zenoh.open(zenoh_config(config_file=str(path)))


def put_arrives(router: zenoh.Session, client: zenoh.Session, key: str) -> bool:
    """``client`` puts on ``key`` until the router's subscriber has it (deadline WAIT_S):
    the first put may precede the end of discovery (docs/ZENOH.md)."""
    got = threading.Event()
    with router.declare_subscriber(key, lambda _: got.set()):
        deadline = WAIT_S
        while deadline > 0 and not got.is_set():
            client.put(key, b"over tls")
            got.wait(0.05)
            deadline -= 0.05
    return got.is_set()


# ------------------------------------------------------------------ the files


def test_the_files_of_a_tls_deployment(tmp_path: Path) -> None:
    files = deploy(tmp_path)
    world = json.loads(files[WORLD].read_text())
    [endpoint] = world["listen"]["endpoints"]
    assert endpoint.startswith("tls/127.0.0.1:")
    assert link(world) == {
        "root_ca_certificate": str(tmp_path / "ca.crt"),
        "listen_certificate": str(tmp_path / "world.crt"),
        "listen_private_key": str(tmp_path / "world.key"),
        "enable_mtls": True,
    }
    # the router checks logins (its dictionary) and holds none of its own to steal
    assert set(world["transport"]["auth"]["usrpwd"]) == {"dictionary_file"}
    for user in CLIENTS:
        conf = json.loads(files[user].read_text())
        assert conf["connect"]["endpoints"] == [endpoint]
        assert conf["transport"]["auth"]["usrpwd"]["user"] == user
        assert link(conf) == {
            "root_ca_certificate": str(tmp_path / "ca.crt"),
            "connect_certificate": str(tmp_path / f"{user}.crt"),
            "connect_private_key": str(tmp_path / f"{user}.key"),
            "enable_mtls": True,
        }
    # the subjects are bound to the login and the certificate's name at once
    subjects = world["access_control"]["subjects"]
    assert {s["id"]: (s["usernames"], s["cert_common_names"]) for s in subjects} == {
        f"user-{u}": ([u], [u]) for u in (WORLD, *CLIENTS)
    }
    names = sorted(p.name for p in tmp_path.iterdir())
    pairs = [f"{u}.{ext}" for u in (WORLD, *CLIENTS) for ext in ("crt", "json5", "key")]
    assert names == sorted(["ca.crt", "users.txt", *pairs])  # no CA key was written
    for path in tmp_path.iterdir():
        mode = stat.S_IMODE(path.stat().st_mode)
        assert mode == (0o644 if path.suffix == ".crt" else 0o600), (path, oct(mode))


def test_the_certificates_the_run_ca_signs(tmp_path: Path) -> None:
    deploy(tmp_path)
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.crt").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert isinstance(ca.public_key(), ec.EllipticCurvePublicKey)
    for user in (WORLD, *CLIENTS):
        cert = x509.load_pem_x509_certificate((tmp_path / f"{user}.crt").read_bytes())
        cert.verify_directly_issued_by(ca)
        [cn] = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        assert cn.value == user
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        want = ExtendedKeyUsageOID.SERVER_AUTH if user == WORLD else ExtendedKeyUsageOID.CLIENT_AUTH
        assert list(usage) == [want]
    world = x509.load_pem_x509_certificate((tmp_path / "world.crt").read_bytes())
    san = world.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]


@pytest.mark.parametrize(
    ("endpoint", "expected"),
    [
        ("tcp/10.0.0.5:7447", "tls/10.0.0.5:7447"),
        ("tls/router.example.org:7447", "tls/router.example.org:7447"),
        ("tcp/10.0.0.5:7447#iface=eth0", "tls/10.0.0.5:7447#iface=eth0"),
        ("udp/10.0.0.5:7447", "tcp/HOST:PORT or tls/HOST:PORT"),
        ("tcp/0.0.0.0:7447", "not 0.0.0.0"),
        ("tcp/[::1]:7447", "no [IPv6]"),
        ("tcp/10.0.0.5:0", "a port in [1, 65535]"),
    ],
)  # fmt: skip
def test_the_tls_endpoint_of_a_listen_endpoint(endpoint: str, expected: str) -> None:
    if expected.startswith("tls/"):
        assert tls_endpoint(endpoint) == expected
    else:
        with pytest.raises(InvalidValueError, match=expected.replace("[", r"\[")):
            tls_endpoint(endpoint)


def test_a_tls_endpoint_without_certificates_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InvalidValueError, match="needs tls=True"):
        write_deployment(RUN, SEATS, "tls/10.0.0.5:7447", tmp_path)


# ------------------------------------------------------------------ real sessions


@pytest.mark.parametrize(
    ("key_type", "host"),
    [("ec-p256", "127.0.0.1"), ("ed25519", "127.0.0.1"), ("rsa-2048", "127.0.0.1"),
     ("ec-p256", "localhost")],
    ids=["ec-p256", "ed25519", "rsa-2048", "dns-name"],
)  # fmt: skip
def test_an_agent_and_the_router_exchange_a_put_over_tls(
    tmp_path: Path, key_type: str, host: str
) -> None:
    """Every key type Zenoh's rustls takes, and a DNS name (``localhost``) as well as an
    IP address in the server certificate."""
    files = deploy(tmp_path, host, key_type=key_type)
    with (
        open_session(zenoh_config(config_file=str(files[WORLD]))) as router,
        session(files["observer"]) as observer,
    ):
        assert put_arrives(router, observer, keys.act(RUN, "observer"))


def test_the_access_matrix_holds_over_tls(tmp_path: Path) -> None:
    """tests/test_acl.py's probe matrix (every subject, action and key expression) over
    TLS links, with subjects bound to logins and certificate names."""
    files = write_deployment(acl_probe.RUN, SEATS, free_tcp_endpoint(), tmp_path, tls=True)
    assert json.loads(files["observer"].read_text())["connect"]["endpoints"][0][:4] == "tls/"
    outcomes = acl_probe.run_matrix(files)
    assert len([o for o in outcomes if o.allowed]) >= 10
    bad = acl_probe.violations(outcomes)
    assert bad == [], "\n".join(map(str, bad[:20]))


def _other_ca(c: dict[str, Any], other: Path) -> None:
    link(c).update(connect_certificate=str(other / "observer.crt"),
                   connect_private_key=str(other / "observer.key"))  # fmt: skip


def _no_cert(c: dict[str, Any], other: Path) -> None:
    for key in ("enable_mtls", "connect_certificate", "connect_private_key"):
        del link(c)[key]


def _mtls_off(c: dict[str, Any], other: Path) -> None:
    del link(c)["enable_mtls"]  # the certificate is named but, without it, not sent


def _wrong_password(c: dict[str, Any], other: Path) -> None:
    c["transport"]["auth"]["usrpwd"]["password"] = "x"  # the login stays on top of TLS


def _plain_tcp(c: dict[str, Any], other: Path) -> None:
    del c["transport"]["link"]
    c["connect"]["endpoints"] = [e.replace("tls/", "tcp/") for e in c["connect"]["endpoints"]]


def _trusts_other_ca(c: dict[str, Any], other: Path) -> None:
    link(c)["root_ca_certificate"] = str(other / "ca.crt")  # the router is not its router


REFUSALS = {
    "client cert of another CA": _other_ca,
    "no client cert": _no_cert,
    "mtls off": _mtls_off,
    "valid cert, wrong password": _wrong_password,
    "plain tcp": _plain_tcp,
    "client trusts another CA": _trusts_other_ca,
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_a_link_without_the_run_ca_on_both_sides_is_refused(tmp_path: Path, case: str) -> None:
    """``zenoh.open`` raises at once: the router refuses a client (another CA's
    certificate, none, a wrong password, plain TCP), or the client refuses a router its
    own CA did not sign."""
    files = deploy(tmp_path / "run")
    other = tmp_path / "other"
    deploy(other)  # another run: another CA, certificates of the same names
    bad = variant(files, "observer", lambda c: REFUSALS[case](c, other))
    with open_session(zenoh_config(config_file=str(files[WORLD]))):
        with session(files["observer"]):
            pass  # the genuine config opens a session: the refusal below is the change
        with pytest.raises(zenoh.ZError):
            session(bad).close()


def test_a_router_certificate_for_another_host_is_refused(tmp_path: Path) -> None:
    """The router listens on 127.0.0.2 too, with its certificate for 127.0.0.1: a client
    connecting to 127.0.0.2 refuses it (the name is checked, not only the CA)."""
    files = deploy(tmp_path)
    other = free_tcp_endpoint("127.0.0.2").replace("tcp/", "tls/")
    world = variant(files, WORLD, lambda c: c["listen"]["endpoints"].append(other))
    client = variant(files, "observer", lambda c: c["connect"].update(endpoints=[other]))
    with open_session(zenoh_config(config_file=str(world))):
        with session(files["observer"]):
            pass
        with pytest.raises(zenoh.ZError):
            session(client).close()


def test_a_valid_certificate_of_another_name_gets_nothing(tmp_path: Path) -> None:
    """The mentor's login with the observer's certificate (both genuine): the link opens,
    but no subject has that pair, so it may not publish, ask, serve or hold a token, as
    the mentor nor as the observer; the genuine mentor, opened after it, may."""
    files = deploy(tmp_path)
    impostor = variant(files, "mentor", lambda c: link(c).update(
        connect_certificate=str(tmp_path / "observer.crt"),
        connect_private_key=str(tmp_path / "observer.key")))  # fmt: skip
    seen: list[str] = []
    held: list[Any] = []  # what the clients declared lives as long as the test

    def answer(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, b"answer")

    def try_all(s: zenoh.Session, name: str) -> int:
        """Put, token, serve as ``name``; the replies to its own join query."""
        s.put(keys.act(RUN, name), b"x")
        held.append(s.liveliness().declare_token(keys.alive(RUN, "mentor", name)))
        held.append(s.declare_queryable(keys.agent_control(RUN, name), answer))
        return len(list(s.get(keys.join(RUN, name), timeout=1.0)))

    def served(router: zenoh.Session, name: str) -> int:
        return sum(r.ok is not None for r in router.get(keys.agent_control(RUN, name),
                                                        timeout=1.0))  # fmt: skip

    remote = zenoh.Locality.REMOTE
    with open_session(zenoh_config(config_file=str(files[WORLD]))) as router:
        held.append(router.declare_subscriber("**", lambda x: seen.append(str(x.key_expr)),
                                              allowed_origin=remote))  # fmt: skip
        held.append(router.declare_queryable("**", answer, allowed_origin=remote))
        tokens = router.liveliness()
        with session(impostor) as bad:
            assert [try_all(bad, n) for n in ("mentor", "observer")] == [0, 0]
            with session(files["mentor"]) as good:  # control: the genuine pair
                assert try_all(good, "mentor") == 1
                wait_until(lambda: keys.act(RUN, "mentor") in seen, WAIT_S, "the mentor's put")
                token = keys.alive(RUN, "mentor", "mentor")
                wait_until(lambda: bool(list(tokens.get(token))), WAIT_S, "the mentor's token")
                assert served(router, "mentor") == 1
                # what the impostor sent before the mentor's session existed is in by now
                assert seen == [keys.act(RUN, "mentor")]
                assert list(tokens.get(keys.alive(RUN, "mentor", "observer"))) == []
                assert served(router, "observer") == 0


# ------------------------------------------------------------------ the CLI


def test_ail_acl_tls(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ail.cli import main

    out = tmp_path / "secrets"
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/10.0.0.5:7447", "--out",
                 str(out), "--tls"]) == 0  # fmt: skip
    said = capsys.readouterr().out
    assert "ca.crt" in said and "--config" in said
    assert {p.name for p in out.iterdir()} >= {"ca.crt", "world.key", "observer.crt"}
    world = json.loads((out / "world.json5").read_text())
    assert world["listen"]["endpoints"] == ["tls/10.0.0.5:7447"]
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/0.0.0.0:7447", "--out",
                 str(tmp_path / "x"), "--tls"]) == 2  # fmt: skip
    assert "0.0.0.0" in capsys.readouterr().err


def test_without_cryptography_tls_is_one_line_naming_the_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from ail.cli import main

    monkeypatch.setitem(sys.modules, "cryptography", None)  # `import cryptography` fails
    monkeypatch.delitem(sys.modules, "protocol.tls", raising=False)
    monkeypatch.delattr(protocol, "tls", raising=False)
    out = tmp_path / "secrets"
    assert main(["acl", "fig2b", "--run", "r1", "--listen", "tcp/10.0.0.5:7447", "--out",
                 str(out), "--tls"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "cryptography" in err and "active-imitation[tls]" in err
    assert not out.exists()  # nothing written, not even the passwords
    assert main(["run", "fig2b", "--secure", "--tls", "--out", str(tmp_path / "r")]) == 2
    assert "active-imitation[tls]" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_ail_run_tls_needs_secure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ail.cli import main

    assert main(["run", "fig2b", "--tls", "--out", str(tmp_path / "r")]) == 2
    assert "--tls needs --secure" in capsys.readouterr().err


@pytest.mark.timeout(120)
@pytest.mark.usefixtures("no_stray_children")
def test_ail_run_secure_tls_writes_what_sim_writes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from ail.cli import main

    zen, sim = tmp_path / "run", tmp_path / "sim"
    flags = ["--seeds", "1", "--games", "4"]
    assert main(["run", "fig2b", "--out", str(zen), "--quiet", "--secure", "--tls", *flags]) == 0
    assert " world tls/127.0.0.1:" in capsys.readouterr().err  # the links were TLS
    for marker in (f"fig2b-{os.getpid()}-", str(zen)):
        assert processes_matching(marker) == [], f"ail run left processes behind ({marker})"
    run_sim("fig2b", sim, *flags)
    assert_same_results(zen, sim)  # games.csv, events, ledger and metrics, byte for byte
