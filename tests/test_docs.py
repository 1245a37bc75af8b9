"""The documents point at what exists: every test docs/RELIABILITY.md cites is in the suite."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CITED = re.compile(r"`(tests/[\w/]+\.py)(?:::(\w+))?`")
ALSO = re.compile(r"`::(\w+)`")


def test_every_test_reliability_md_cites_exists() -> None:
    text = (ROOT / "docs" / "RELIABILITY.md").read_text(encoding="utf-8")
    cited = 0
    for line in text.splitlines():
        refs = CITED.findall(line)
        if not refs:
            continue
        path = refs[0][0]
        names = [n for _, n in refs if n] + ALSO.findall(line)
        tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
        defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        for name in names:
            assert name in defined, f"docs/RELIABILITY.md cites {path}::{name}, which is gone"
            cited += 1
    assert cited >= 20, cited
