"""Every shipped experiment played once with every message as bytes through the codec.

``ail sim --wire`` links the world to each agent's own protocol endpoint (``agent.endpoint``)
by direct calls carrying encoded, signed bytes (h11's ``ConnectionPair``): the checks and
the codec of a networked run, without a network. Its files must equal the direct
in-process run's, byte for byte.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import assert_same_results

from ail.config import load_experiment
from ail.session import in_process_hub, loopback_hub, run_experiment
from mdp.registry import REGISTRY

GAMES = {"fig3": 20, "flags": 3}  # fig3 records its maps after game 20; flags has 7 arms
SHORT = 6


@pytest.mark.parametrize("name", REGISTRY.names("experiment"))
def test_every_shipped_experiment_through_the_codec_equals_direct_calls(
    tmp_path: Path, name: str
) -> None:
    cfg = load_experiment(name)
    cfg = cfg.with_overrides(seeds=cfg.seeds[:1], games=GAMES.get(name, SHORT))
    direct, wire = tmp_path / "direct", tmp_path / "wire"
    run_experiment(cfg, direct, hub_factory=in_process_hub, show_progress=False)
    run_experiment(cfg, wire, hub_factory=loopback_hub, show_progress=False)
    files = ["games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv"]
    if (direct / "states.csv").exists():
        files.append("states.csv")
    assert_same_results(direct, wire, files)
