"""docs/reliability.md stays true: every test it names exists, and every case in its table names one."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "reliability.md"
NODE = re.compile(r"`(tests/[\w/]+\.py)::(\w+)(?:\[[^\]`]*\])?`")


def _tests_in(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def test_every_test_the_document_names_exists():
    text = DOC.read_text()
    named = NODE.findall(text)
    assert len(named) >= 20, "the document names the tests of its cases"
    missing = [f"{f}::{t}" for f, t in named if not (ROOT / f).is_file() or t not in _tests_in(ROOT / f)]
    assert not missing, missing


def test_every_row_of_the_cases_table_names_a_test():
    rows = [line for line in DOC.read_text().splitlines() if line.startswith("| ") and not line.startswith("| case")]
    rows = [r for r in rows if not set(r) <= set("|- ")]
    assert rows
    untested = [r for r in rows if not NODE.search(r)]
    assert not untested, untested
