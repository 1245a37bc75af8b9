"""``python -m benchmarks`` (issue 14.1): its JSON, its verdicts, and the committed tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from benchmarks import suite

ROW_TYPES = {
    "section": str,
    "what": str,
    "unit": str,
    "baseline_what": str,
    "better": str,
    "absolute": bool,
    "note": str,
    "readme": bool,
}
NUMBERS = ("measured", "baseline", "ratio", "target")


def check_schema(data: dict[str, object]) -> None:
    assert data["schema"] == suite.SCHEMA
    machine = data["machine"]
    assert isinstance(machine, dict)
    for key in ("cpu", "cores", "python", "numpy", "scipy", "zenoh", "pymdptoolbox"):
        assert machine[key], key
    rows = data["rows"]
    assert isinstance(rows, list) and rows
    for r in rows:
        assert set(r) == set(suite.Row.__annotations__), r
        for key, typ in ROW_TYPES.items():
            assert isinstance(r[key], typ), (key, r)
        for key in NUMBERS:
            assert r[key] is None or isinstance(r[key], (int, float)), (key, r)
        assert r["better"] in ("higher", "lower")
        assert r["ok"] in (None, True, False)
        assert r["section"] in data["sections"]  # type: ignore[operator]


def test_the_short_observer_section_writes_positive_finite_ratios(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert suite.main(["--short", "--only", "observer", "--json", str(out)]) == 0
    data = json.loads(out.read_text(encoding="utf-8"))
    check_schema(data)
    assert data["short"] is True and data["sections"] == ["observer"]
    rows = data["rows"]
    assert len(rows) == 6  # PI, sampling, regret, VOD, KL, Alg. 2
    for r in rows:
        assert r["section"] == "observer"
        assert r["ratio"] is not None and math.isfinite(r["ratio"]) and r["ratio"] > 0, r
        assert r["measured"] > 0 and r["baseline"] > 0
        assert r["ratio"] == pytest.approx(r["measured"] / r["baseline"])


def test_only_a_ratio_far_from_its_target_fails() -> None:
    fast = suite.row("solve", "x", 1.0, ratio=60.0, target=100.0)
    slow = suite.row("solve", "x", 1.0, ratio=40.0, target=100.0)
    assert fast["ok"] is False and not suite.far_from_target(fast)
    assert suite.far_from_target(slow)
    step = suite.row("transport", "x", 1.0, ratio=2.9, target=1.5, better="lower")
    assert step["ok"] is False and not suite.far_from_target(step)
    assert suite.far_from_target(suite.row("t", "x", 1.0, ratio=3.1, target=1.5, better="lower"))
    # an absolute time never fails, however far it is from its target
    big = suite.row("solve", "x", 9.0, target=1.0, better="lower", absolute=True)
    assert big["ok"] is False and big["ratio"] is None and not suite.far_from_target(big)
    # no baseline (peer not installed): no ratio, no verdict
    alone = suite.row("solve", "x", 0.01, baseline=None, target=100.0)
    assert alone["ratio"] is None and alone["ok"] is None


def test_the_committed_tables_are_what_the_committed_json_renders() -> None:
    data = json.loads(suite.DOCS_JSON.read_text(encoding="utf-8"))
    check_schema(data)
    assert data["short"] is False, "commit the full form's JSON"
    assert set(data["sections"]) == set(suite.SECTIONS)
    docs = suite.BENCHMARKS_MD.read_text(encoding="utf-8")
    readme = suite.README.read_text(encoding="utf-8")
    assert suite.between(docs, suite.TABLE_MARK) == suite.render_docs_table(data)
    assert suite.between(readme, suite.README_MARK) == suite.render_readme_table(data)


def test_the_short_solve_section_passes_its_ratio_gate(tmp_path: Path) -> None:
    # the CI form of the solve targets (≥ 100× pymdptoolbox's PI at 1,024 states): it
    # exits 1 only far below them; without the peer its rows carry no ratio
    out = tmp_path / "bench.json"
    assert suite.main(["--short", "--only", "solve", "--json", str(out)]) == 0
    data = json.loads(out.read_text(encoding="utf-8"))
    check_schema(data)
    assert data["short"] is True and data["sections"] == ["solve"]
    assert not any(suite.far_from_target(r) for r in data["rows"])


def test_the_step_legs_cover_each_round_trip() -> None:
    # a short run of benchmarks/bench_legs.py: every leg of both kinds is measured (> 0)
    # and, each round trip's legs adding up to its total by construction, their medians
    # come near it (medians do not add exactly)
    from benchmarks import bench_legs

    raw, step = bench_legs.raw_legs(30), bench_legs.step_legs(30)
    for legs in (raw, step):
        parts = [v for k, v in legs.items() if k != "total"]
        assert all(v > 0 for v in parts), legs
        assert 0.5 * legs["total"] < sum(parts) < 1.5 * legs["total"], legs
    assert len(step) == 10 and len(raw) == 6
