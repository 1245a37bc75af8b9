"""Zenoh configuration and flags, endpoint validation, and real loopback sessions (in one
process, and across two processes via the RTT benchmark): readiness by liveliness
token with a deadline, never a fixed sleep; every session closed, no child left."""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import socket
import subprocess
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import zenoh

from protocol import keys
from protocol.errors import InvalidValueError
from protocol.zconfig import (
    DEFAULT_PEER_LISTEN,
    DEFAULT_ROUTER,
    add_zenoh_args,
    check_endpoint,
    config_from_args,
    free_tcp_endpoint,
    open_session,
    wait_for_tokens,
    zenoh_config,
)

TIMEOUT = 5.0
EXIT_TIMEOUT = 20.0  # a loaded machine: its exit closes a Zenoh session (seen > 5 s once)
ROOT = Path(__file__).resolve().parents[1]


def get(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


def children() -> list[int]:
    """PIDs of our live child processes (from /proc: ppid is field 4 of stat)."""
    me, found = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                found.append(int(entry.name))
    return found


# ------------------------------------------------------------------------ config


def test_defaults_are_loopback_and_no_multicast() -> None:
    peer = zenoh_config()
    assert get(peer, "mode") == "peer"
    assert get(peer, "listen/endpoints") == [DEFAULT_PEER_LISTEN] == ["tcp/127.0.0.1:0"]
    assert get(peer, "scouting/multicast/enabled") is False
    router = zenoh_config(mode="router")
    assert get(router, "listen/endpoints") == [DEFAULT_ROUTER] == ["tcp/127.0.0.1:7447"]
    client = zenoh_config(mode="client")
    assert get(client, "connect/endpoints") == [DEFAULT_ROUTER]


def test_explicit_values_are_set() -> None:
    conf = zenoh_config(
        mode="peer",
        listen=["tcp/127.0.0.1:7000", "unixsock-stream//tmp/a.sock"],
        connect=["tcp/[::1]:7447"],
        multicast=True,
        lease_ms=2000,
    )
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7000", "unixsock-stream//tmp/a.sock"]
    assert get(conf, "connect/endpoints") == ["tcp/[::1]:7447"]
    assert get(conf, "scouting/multicast/enabled") is True
    assert get(conf, "transport/link/tx/lease") == 2000


def test_flags_override_the_file(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] },'
        " scouting: { multicast: { enabled: true } } }"
    )
    from_file = zenoh_config(config_file=str(path))
    assert get(from_file, "mode") == "client"
    assert get(from_file, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert get(from_file, "scouting/multicast/enabled") is False  # off unless --multicast
    override = zenoh_config(
        config_file=str(path), mode="peer", connect=["tcp/127.0.0.1:9"], multicast=True
    )
    assert get(override, "mode") == "peer"
    assert get(override, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    assert get(override, "scouting/multicast/enabled") is True


def test_bad_config_values() -> None:
    with pytest.raises(InvalidValueError) as info:
        zenoh_config(config_file="/nonexistent/z.json5")
    assert info.value.field == "config"
    with pytest.raises(InvalidValueError) as info:
        zenoh_config(mode="server")  # type: ignore[arg-type]  # on purpose
    assert info.value.field == "mode"
    with pytest.raises(InvalidValueError) as info:
        zenoh_config(lease_ms=0)
    assert info.value.field == "lease_ms"
    with pytest.raises(InvalidValueError) as info:
        zenoh_config(connect=["tcp/127.0.0.1:0"])
    assert info.value.field == "connect"


@pytest.mark.parametrize(
    "endpoint",
    [
        "tcp/127.0.0.1:7447",
        "udp/192.168.1.2:1",
        "tls/router.example.org:7447",
        "quic/[::1]:7447",
        "tcp/localhost:65535",
        "tcp/zenoh_router:7447",  # a docker-compose service name
        "tcp/127.0.0.1:7447#iface=lo",
        "unixsock-stream//tmp/world.sock",
    ],
)
def test_good_endpoints(endpoint: str) -> None:
    assert check_endpoint(endpoint) == endpoint


@pytest.mark.parametrize(
    ("endpoint", "expected"),
    [
        ("127.0.0.1:7447", "PROTOCOL/HOST:PORT"),
        ("tcp/127.0.0.1", "tcp/HOST:PORT"),
        ("tcp/:7447", "tcp/HOST:PORT"),
        ("tcp/127.0.0.1:65536", "a port in [1, 65535]"),
        ("tcp/127.0.0.1:0", "a port in [1, 65535]"),  # port 0 only to listen
        ("tcp/127.0.0.1:x", "a port in [1, 65535]"),
        ("http/127.0.0.1:80", "a protocol of"),
        ("tcp/[zz::1]:7447", "an IPv6 address in [ ]"),
        ("tcp/bad host:7447", "a host name or IPv4 address"),
        ("tcp/-x:7447", "a host name or IPv4 address"),
        ("unixsock-stream/", "PROTOCOL/HOST:PORT"),
        (7447, "PROTOCOL/HOST:PORT"),
    ],
)
def test_bad_endpoints_say_what_was_expected(endpoint: object, expected: str) -> None:
    with pytest.raises(InvalidValueError) as info:
        check_endpoint(endpoint, field="--connect")
    assert info.value.field == "--connect"
    assert expected in (info.value.expected or "")


def test_listen_accepts_port_zero() -> None:
    assert check_endpoint("tcp/127.0.0.1:0", listen=True) == "tcp/127.0.0.1:0"


# ------------------------------------------------------------------------- flags


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="node")
    add_zenoh_args(p)
    return p


def test_flag_defaults() -> None:
    args = _parser().parse_args([])
    assert (args.mode, args.listen, args.connect, args.config) == (None, [], [], None)
    assert args.multicast is False and args.lease_ms is None
    conf = config_from_args(args)
    assert get(conf, "mode") == "peer"
    assert get(conf, "scouting/multicast/enabled") is False


def test_flags_are_repeatable_and_reach_the_config() -> None:
    argv = [
        "--mode=client",
        "--connect=tcp/127.0.0.1:7001",
        "--connect",
        "tcp/127.0.0.1:7002",
        "--listen=tcp/127.0.0.1:0",
        "--multicast",
        "--lease-ms=1500",
    ]
    args = _parser().parse_args(argv)
    assert args.connect == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]
    conf = config_from_args(args)
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get(conf, "scouting/multicast/enabled") is True
    assert get(conf, "transport/link/tx/lease") == 1500
    assert _parser().parse_args(["--no-multicast"]).multicast is False


@pytest.mark.parametrize(
    "argv", [["--connect=tcp/127.0.0.1"], ["--mode=server"], ["--lease-ms=-1"], ["--listen=x"]]
)
def test_bad_flags_exit_with_a_precise_message(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "expected" in err or "invalid choice" in err


def test_free_tcp_endpoint_can_be_bound() -> None:
    endpoint = free_tcp_endpoint()
    assert endpoint.startswith("tcp/127.0.0.1:")
    port = int(endpoint.rsplit(":", 1)[1])
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", port))  # free: binding it again works


# ---------------------------------------------------------------------- loopback


def test_two_sessions_put_and_get_over_loopback() -> None:
    endpoint = free_tcp_endpoint()
    run = f"t{os.getpid()}"
    received: list[bytes] = []
    got_put = threading.Event()

    def on_put(sample: zenoh.Sample) -> None:
        received.append(sample.payload.to_bytes())
        got_put.set()

    def on_query(query: zenoh.Query) -> None:
        with query:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(keys.act(run, "a"), payload[::-1])

    with (
        open_session(zenoh_config(listen=[endpoint])) as server,
        open_session(zenoh_config(connect=[endpoint])) as client,
        server.declare_subscriber(keys.states(run), on_put),
        server.declare_queryable(keys.act(run, "a"), on_query),
        server.liveliness().declare_token(keys.alive(run, "observer", "a")),
    ):
        seen = wait_for_tokens(client, keys.alive_all(run), 1, TIMEOUT)
        assert seen == {keys.alive(run, "observer", "a")}
        client.put(keys.states(run), b"step-1")
        assert got_put.wait(TIMEOUT) and received == [b"step-1"]
        replies = list(
            client.get(
                keys.act_all(run),
                payload=b"abc",
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=TIMEOUT,
            )
        )
        oks = [r.ok for r in replies if r.ok is not None]
        assert [(keys.parse_act(str(s.key_expr)), s.payload.to_bytes()) for s in oks] == [
            ((run, "a"), b"cba")
        ]
    assert server.is_closed() and client.is_closed()


def test_open_session_closes_on_error_and_wait_times_out() -> None:
    with pytest.raises(TimeoutError, match="saw \\[\\]"), open_session(zenoh_config()) as s:
        wait_for_tokens(s, keys.alive_all("nobody"), 1, timeout=0.2)
    assert s.is_closed()


def _bench() -> ModuleType:
    path = ROOT / "benchmarks" / "bench_zenoh_rtt.py"
    spec = importlib.util.spec_from_file_location("bench_zenoh_rtt", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "measure", ["measure_raw_rtt", "measure_raw_pubsub", "measure_codec_pubsub"]
)
def test_rtt_across_two_processes_stops_its_child(measure: str) -> None:
    started: list[subprocess.Popen[bytes]] = []
    result = getattr(_bench(), measure)(30, warmup=5, on_start=started.append)
    assert result["n"] == 30
    assert 0 < result["min_us"] <= result["median_us"] <= result["p90_us"] <= result["p99_us"]
    assert result["p99_us"] <= result["max_us"] < 1e6  # loopback: well under a second
    (proc,) = started
    assert proc.returncode == 0  # it shut down by itself, closing its session
    assert proc.pid not in children()


def test_echo_process_exits_cleanly_on_sigterm() -> None:
    bench = _bench()
    run, endpoint = f"sig{os.getpid()}", free_tcp_endpoint()
    try:
        with open_session(zenoh_config(listen=[endpoint])) as s:
            proc = bench.start_echo(run, endpoint)
            wait_for_tokens(s, keys.alive(run, "bench", "echo0"), 1, bench.START_TIMEOUT_S)
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(EXIT_TIMEOUT) == 0  # not -15: the handler closed the session
    finally:
        bench.stop(proc)
    assert proc.pid not in children()


def test_a_config_file_that_does_not_parse_says_where(tmp_path: Path) -> None:
    """A malformed JSON5 file said only "expected a readable ... config file": Zenoh's own
    reason (line and column) is in the error now, in one line."""
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer",\n listen: {endpoints: [ }\n')
    with pytest.raises(InvalidValueError) as err:
        zenoh_config(config_file=str(bad))
    assert "2:24" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InvalidValueError, match="No such file or directory"):
        zenoh_config(config_file=str(tmp_path / "missing.json5"))
