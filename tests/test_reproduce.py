"""The results tables are generated, not pasted (issue 12.4): what docs/RESULTS.md and the
README show is exactly what docs/results/claims.json (written by scripts/reproduce.py from
the full runs) says, and reproduce's exit status says whether every claim holds."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest

from ail import reproduce
from ail.claims import claim_p, from_paper, holm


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
    assert _block(readme, "readme") == reproduce.render_readme(record, reproduce.load_generated())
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


def test_holm_against_hand_values() -> None:
    """Sorted 0.01, 0.03, 0.04 of m = 3: 3·0.01 = 0.03, 2·0.03 = 0.06, max(1·0.04, 0.06) =
    0.06, in the order given; a NaN is no test (m = 2 for the rest); the cap is 1."""
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    out = holm([0.02, math.nan, 0.04])
    assert out[0] == pytest.approx(0.04) and math.isnan(out[1]) and out[2] == pytest.approx(0.04)
    assert holm([0.6, 0.7]) == [1.0, 1.0]
    assert claim_p({"p": 0.2, "x": 1.0}) == 0.2
    assert claim_p({"p_a": 0.01, "p_b": 0.03}) == 0.03  # every conjunct must hold: the largest
    assert claim_p({"share": 0.5}) is None


def test_a_claim_that_only_holds_uncorrected_is_listed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Three tested claims of one run at p = 0.001, 0.02, 0.04: each holds at p < 0.05 on
    its own; Holm gives 0.003, 0.04, 0.04, so none is lost; at 0.001, 0.03, 0.04 the
    second becomes 0.06 and the third 0.06: those two are listed, the first is not."""

    def run(ps: list[float]) -> dict[str, Any]:
        return {"label": "x", "experiment": "fig2b", "ablation": "", "claims": [
            {"figure": "x", "text": f"claim {i}", "holds": True, "numbers": {"p": p}}
            for i, p in enumerate(ps)]}  # fmt: skip

    assert reproduce.render_holm({"runs": [run([0.001, 0.02, 0.04])]})[0].endswith("still holds.")
    lines = reproduce.render_holm({"runs": [run([0.001, 0.03, 0.04])]})
    assert [ln for ln in lines if ln.startswith("- ")] == [
        "- `x`: claim 1 (p = 0.03, Holm-adjusted 0.06)",
        "- `x`: claim 2 (p = 0.04, Holm-adjusted 0.06)",
    ]


def test_the_paper_claims_and_the_projects_own_are_tallied_apart() -> None:
    assert from_paper("fig2b") and from_paper("flags") and not from_paper("market")
    text = reproduce.render_results(reproduce.load_record())
    assert "of the paper's claims hold (fig2b, fig2c, fig2d, fig3, fig4, flags)" in text
    assert "of this project's own (market:" in text


def test_the_generated_domains_split_by_a_welch_test_from_the_recorded_intervals() -> None:
    """Five seeds: t(0.975, 4) = 2.776445, so a half-width of 2.776445 is a standard
    deviation of √5. Paid 10 ± that vs control 0 ± that: t = 10 / √2 = 7.07, p ≈ 2e-5;
    -10 vs 0 the other way; 1 vs 0: t = 0.71, p ≈ 0.5, not significant."""
    h = 2.776445
    gen = {"seeds": 5, "results": [
        {"paid": [10.0, h], "control": [0.0, h]}, {"paid": [-10.0, h], "control": [0.0, h]},
        {"paid": [1.0, h], "control": [0.0, h]},
        {"paid": [12.0, h], "control": [1.0, h]}]}  # fmt: skip
    assert reproduce.domain_split(gen) == (2, 1)
