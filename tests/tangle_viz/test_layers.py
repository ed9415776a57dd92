"""The layout of tangle_viz/, checked on the source: viz/ is the only place that imports rerun,
nothing below the commands imports them, and the commands are thin (parse, call, print)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "tangle_viz"
COMMAND_MAX_LINES = 150  # a command parses, calls and prints; more than this holds library code


def _modules(under: Path = PACKAGE) -> list[Path]:
    return sorted(p for p in under.rglob("*.py") if "__pycache__" not in p.parts)


def _imported(path: Path) -> set[str]:
    """Every module `path` imports, at any depth (functions' lazy imports included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def _imports(path: Path, package: str) -> bool:
    return any(n == package or n.startswith(package + ".") for n in _imported(path))


def _rel(path: Path) -> str:
    return path.relative_to(PACKAGE.parent).as_posix()


def test_the_package_is_where_the_test_looks():
    assert (PACKAGE / "viz" / "stream.py").is_file() and (PACKAGE / "commands").is_dir()
    assert _imports(PACKAGE / "viz" / "stream.py", "rerun")  # the check below sees rerun imports


def test_only_viz_imports_rerun():
    outside = [_rel(p) for p in _modules() if not p.is_relative_to(PACKAGE / "viz") and _imports(p, "rerun")]
    assert outside == [], f"rerun imported outside tangle_viz/viz/: {outside}"


def test_only_the_command_line_imports_the_commands():
    allowed = [PACKAGE / "commands", PACKAGE / "cli.py"]
    found = [
        _rel(p)
        for p in _modules()
        if not any(p == a or p.is_relative_to(a) for a in allowed) and _imports(p, "tangle_viz.commands")
    ]
    assert found == [], f"library modules importing tangle_viz.commands: {found}"


@pytest.mark.parametrize("path", _modules(PACKAGE / "commands"), ids=lambda p: p.name)
def test_commands_are_thin(path):
    lines = len(path.read_text().splitlines())
    assert lines <= COMMAND_MAX_LINES, f"{_rel(path)}: {lines} lines; move what is not parse/call/print out"


def test_the_commands_table_names_command_modules():
    from tangle_viz.cli import COMMANDS

    for name, (module, func, _) in COMMANDS.items():
        assert module.startswith("tangle_viz.commands."), (name, module)
        assert func == "main", (name, func)
