"""The results tables are generated, not pasted (issue 12.4): what docs/RESULTS.md and the
README show is exactly what docs/results/claims.json (written by scripts/reproduce.py from
the full runs) says, and reproduce's exit status says whether every claim holds."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from ail import reproduce


def _block(text: str, name: str) -> str:
    start, end = reproduce.MARK.format(name), reproduce.END.format(name)
    return text[text.index(start) + len(start) + 1 : text.index(end) - 1]


def test_the_committed_tables_are_what_the_recorded_results_give() -> None:
    record = reproduce.load_record()
    results = reproduce.RESULTS_MD.read_text(encoding="utf-8")
    readme = reproduce.README.read_text(encoding="utf-8")
    assert _block(results, "results") == reproduce.render_results(record), (
        "docs/RESULTS.md's table is stale: run `python scripts/reproduce.py --render`"
    )
    assert _block(readme, "readme") == reproduce.render_readme(record)
    generated = reproduce.render_generated(reproduce.load_generated())
    assert _block(results, "generated") == generated


def test_every_shipped_run_is_recorded_with_its_claims() -> None:
    record = reproduce.load_record()
    labels = [r["label"] for r in record["runs"]]
    assert labels[: len(reproduce.runs_of([]))] == reproduce.runs_of([])
    for r in record["runs"]:
        assert r["claims"], r["label"]
        if r["ablation"]:
            assert r["ablation_description"], r["label"]


def _sandbox(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, record: dict[str, Any]) -> None:
    rec = tmp_path / "claims.json"
    rec.write_text(json.dumps(record))
    for name, path, names in (("RESULTS_MD", "RESULTS.md", ("results", "generated")),
                              ("README", "README.md", ("readme",))):  # fmt: skip
        f = tmp_path / path
        blocks = "".join(f"{reproduce.MARK.format(b)}\nold\n{reproduce.END.format(b)}\n"
                         for b in names)  # fmt: skip
        f.write_text(f"before\n{blocks}after\n")
        monkeypatch.setattr(reproduce, name, f)
    monkeypatch.setattr(reproduce, "RECORD", rec)
    monkeypatch.setattr(reproduce, "GENERATED", tmp_path / "no-generated.json")


def test_reproduce_exits_1_when_a_claim_does_not_hold_and_0_when_all_do(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    record = reproduce.load_record()
    passing = copy.deepcopy(record)
    for r in passing["runs"]:
        for c in r["claims"]:
            c["holds"] = True
    _sandbox(tmp_path, monkeypatch, passing)
    assert reproduce.main(["--render"]) == 0
    text = (tmp_path / "RESULTS.md").read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "\nold\n" not in text
    failing = copy.deepcopy(passing)
    failing["runs"][-1]["claims"][0]["holds"] = False
    _sandbox(tmp_path, monkeypatch, failing)
    assert reproduce.main(["--render"]) == 1
    assert "| **no** |" in (tmp_path / "RESULTS.md").read_text()


def test_an_unknown_run_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert reproduce.main(["fig2b@no_such_ablation"]) == 2
    assert "no ablation 'no_such_ablation'" in capsys.readouterr().err
