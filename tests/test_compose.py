"""docker-compose.yml: valid, and consistent with the code (no Docker engine needed).

Debian's docker-compose (v1) validates and lists a compose file without an engine.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from importlib.metadata import version
from pathlib import Path

import pytest

from ail.config import load_experiment

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"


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
    assert services == {"router", "world"} | agents


def test_router_image_is_pinned_to_the_python_package_version() -> None:
    text = COMPOSE.read_text()
    (tag,) = re.findall(r"image:\s*eclipse/zenoh:(\S+)", text)
    assert tag == version("eclipse-zenoh")


def test_every_process_connects_to_the_router_in_client_mode() -> None:
    text = compose("config")
    commands = re.findall(r"command:\n((?:\s+- .+\n)+)", text)
    assert len(commands) == 4  # router, world, observer, mentor
    runs = set()
    for block in commands:
        words = [w.strip().strip("'\"") for w in re.findall(r"- (.+)", block)]
        if words[0] in ("world", "observer", "mentor"):
            i = words.index("--connect")
            assert words[i + 1] == "tcp/router:7447"
            assert words[words.index("--mode") + 1] == "client"
            runs.add(words[words.index("--run") + 1])
    assert runs == {"compose"}
