"""The documents point at what exists: every test docs/RELIABILITY.md cites is in the suite."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REF = re.compile(r"`(?:(tests/[\w/]+\.py)(?:::(\w+))?|::(\w+))`")  # in the order cited


def test_every_test_reliability_md_cites_exists() -> None:
    text = (ROOT / "docs" / "RELIABILITY.md").read_text(encoding="utf-8")
    cited = 0
    trees: dict[str, set[str]] = {}

    def defined(path: str) -> set[str]:
        if path not in trees:
            tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
            trees[path] = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        return trees[path]

    for line in text.splitlines():
        # each `path::name` in its own file; a bare `::name` in the file cited before it
        path = ""
        for full, name, bare in REF.findall(line):
            path = full or path
            if (cite := name or bare) and path:
                assert cite in defined(path), (
                    f"docs/RELIABILITY.md cites {path}::{cite}, which is gone"
                )
                cited += 1
    assert cited >= 20, cited
