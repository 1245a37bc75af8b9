"""docker-compose.yml: valid, and consistent with the code (no Docker engine needed):
fig2b's world and one service per agent, and (profile ``market``) a market experiment
whose mentors are one scalable host service (``ail mentor --name m --count K``).

Debian's docker-compose (v1) validates and lists a compose file without an engine.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from importlib.metadata import version
from pathlib import Path

import pytest

from ail.config import load_experiment

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"
MARKET_SERVICES = {"router-market", "world-market", "observers-market", "mentors-market"}


def compose(*args: str) -> str:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.skip("docker-compose (Debian package) is not installed: .ci/run installs it")
    out = subprocess.run([exe, "-f", str(COMPOSE), *args], capture_output=True, text=True,
                         timeout=60, check=False)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_compose_file_is_valid() -> None:
    compose("config", "-q")


def test_services_are_the_router_the_world_and_every_fig2b_agent() -> None:
    services = set(compose("config", "--services").split())
    agents = {a.name for a in load_experiment("fig2b").agents}
    assert services == {"router", "world"} | agents | MARKET_SERVICES


def test_router_image_is_pinned_to_the_python_package_version() -> None:
    text = COMPOSE.read_text()
    (tag,) = set(re.findall(r"image:\s*eclipse/zenoh:(\S+)", text))  # every router's
    assert tag == version("eclipse-zenoh")


def commands() -> dict[str, list[str]]:
    """Every service's command, as words."""
    text = compose("config")
    blocks = re.findall(r"^  ([\w-]+):\n(?:    .*\n)*?    command:\n((?:\s+- .+\n)+)", text, re.M)
    return {name: [w.strip().strip("'\"") for w in re.findall(r"- (.+)", block)]
            for name, block in blocks}  # fmt: skip


def test_every_process_logs_in_to_the_router_with_the_config_ail_acl_writes(
    tmp_path: Path,
) -> None:
    """The comment's ``ail acl ... --router --mounted-at /secrets`` writes a config per
    service; each service reads its own at the mount; every process but the router is a
    client of tcp/router:7447 with its own login, and the router holds the policy."""
    from protocol.acl import write_deployment

    cfg = load_experiment("fig2b")
    seats = {a.name: a.kind for a in cfg.agents}
    files = write_deployment("compose", seats, "tcp/router:7447", tmp_path, router=True,
                             mounted_at="/secrets")  # fmt: skip
    cmds = {k: v for k, v in commands().items() if k not in MARKET_SERVICES}
    assert set(cmds) == {"router", "world", *seats}
    assert cmds["router"] == ["-c", "/secrets/router.json5"]
    for name, words in cmds.items():
        if name == "router":
            continue
        assert words[words.index("--config") + 1] == f"/secrets/{name}.json5"
        assert words[words.index("--run") + 1] == "compose"
        conf = json.loads(files[name].read_text())
        assert (conf["mode"], conf["connect"]["endpoints"]) == ("client", ["tcp/router:7447"])
        assert conf["transport"]["auth"]["usrpwd"]["user"] == name
    router = json.loads(files["router"].read_text())
    assert router["access_control"]["default_permission"] == "deny"
    assert router["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/secrets/users.txt"
    assert (
        "ail acl fig2b --run compose --listen tcp/router:7447 --router --out secrets "
        "--mounted-at /secrets" in COMPOSE.read_text()
    )


def test_the_market_agents_are_hosts_logged_in_as_themselves(tmp_path: Path) -> None:
    """The market profile's ``ail acl market ... --agents-per-process 4`` line writes a
    login per process: each agent service hosts exactly the agents of its host login (the
    mentors ``--name m --count 4``: m1 .. m4; the observers o1 and o2) and reads that
    host's config; the world its own."""
    from agent.host import hosted_names
    from ail.cli import main
    from ail.launcher import processes

    line = ("ail acl market --run market --listen tcp/router-market:7447 --router --out "
            "secrets/market --mounted-at /secrets/market --agents-per-process 4")  # fmt: skip
    assert line in COMPOSE.read_text()
    words = line.split()[1:]
    words[words.index("--out") + 1] = str(tmp_path)
    assert main(words) == 0
    cfg = load_experiment("market")
    plan = processes(cfg, 4)
    cmds = commands()
    assert cmds["router-market"] == ["-c", "/secrets/market/router.json5"]
    assert cmds["world-market"][:2] == ["world", "market"]
    logins = {"world-market": "world"}
    served: list[str] = []
    for service in ("observers-market", "mentors-market"):
        words = cmds[service]
        names = [words[i + 1] for i, w in enumerate(words) if w == "--name"]
        count = int(words[words.index("--count") + 1]) if "--count" in words else None
        hosted = hosted_names(names, count)
        served += hosted
        (logins[service],) = [label for label, p in plan.items() if p.agents == hosted]
    assert sorted(served) == sorted(a.name for a in cfg.agents)  # every agent, once
    for service, login in logins.items():
        words = cmds[service]
        assert words[words.index("--config") + 1] == f"/secrets/market/{login}.json5"
        assert words[words.index("--run") + 1] == "market"
        conf = json.loads((tmp_path / f"{login}.json5").read_text())
        assert conf["transport"]["auth"]["usrpwd"]["user"] == login
        assert conf["connect"]["endpoints"] == ["tcp/router-market:7447"]


def test_the_image_holds_every_package() -> None:
    """The Dockerfile copies every package pyproject.toml installs (a new package that is
    not copied makes an image that cannot start)."""
    import tomllib

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"]["find"]["include"]  # fmt: skip
    packages = {p.rstrip("*") for p in include}
    copied = set(re.findall(r"^COPY (\w+) \1$", (ROOT / "Dockerfile").read_text(), re.M))
    assert packages <= copied, packages - copied


def mounts() -> dict[str, list[str]]:
    """Every service's volume mounts (container paths), from ``compose config``."""
    out: dict[str, list[str]] = {}
    service, in_volumes = "", False
    for line in compose("config").splitlines():
        if (m := re.match(r"^  ([\w-]+):$", line)) is not None:
            service, in_volumes = m[1], False
            out.setdefault(service, [])
        elif re.match(r"^    volumes:$", line):
            in_volumes = True
        elif in_volumes and (m := re.match(r"^    - (.+)$", line)) is not None:
            out[service].append(m[1].split(":")[1])
        elif re.match(r"^    \S", line):
            in_volumes = False
    return out


def test_each_service_sees_only_its_own_login() -> None:
    """No container can read another's password: an agent's, the world's, or the
    router's dictionary (with the world's login an agent could speak as the world)."""
    seen = mounts()
    for service, words in commands().items():
        secret = [m for m in seen[service] if m.startswith("/secrets")]
        if service.startswith("router"):
            folder = words[1].rsplit("/", 1)[0]
            assert sorted(secret) == [f"{folder}/router.json5", f"{folder}/users.txt"]
        else:
            assert secret == [words[words.index("--config") + 1]], (service, secret)
