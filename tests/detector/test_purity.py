"""`detector/` is the algorithm alone: it never imports rerun or tangle_viz, reads no environment
variable, and reaches the compiled module only through `detector.workspace` (what a caller does
not pass, it does not depend on). Read from the source, so that a new module is held to it too."""

from __future__ import annotations

import ast
from pathlib import Path

DETECTOR = Path(__file__).resolve().parents[2] / "detector"


def _modules():
    return sorted(DETECTOR.rglob("*.py"))


def _imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def test_detector_imports_neither_rerun_nor_tangle_viz():
    assert len(_modules()) > 20
    for path in _modules():
        for name in _imports(ast.parse(path.read_text())):
            assert name.split(".")[0] not in ("rerun", "tangle_viz"), f"{path.relative_to(DETECTOR)} imports {name}"


def test_detector_reads_no_environment_variable():
    for path in _modules():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv", "environb"):
                raise AssertionError(f"{path.relative_to(DETECTOR)}:{node.lineno} reads the environment")


def test_only_the_workspace_loads_the_compiled_module():
    for path in _modules():
        if path.name == "workspace.py":
            continue
        for name in _imports(ast.parse(path.read_text())):
            assert "_native" not in name, f"{path.relative_to(DETECTOR)} imports {name}: go through a Workspace"


def test_each_c_kernel_sits_beside_the_python_it_speeds_up():
    """Every C source but the module's table is in a method's or the shared stages' folder, next to
    a Python module of the same topic (_otsu.c beside otsu.py, ...); _curves.c serves batch_fit/decide."""
    sources = sorted(p for p in DETECTOR.rglob("_*.c") if p.parent != DETECTOR)
    assert len(sources) >= 6
    for c in sources:
        beside = {p.stem for p in c.parent.glob("*.py")}
        topic = c.stem.lstrip("_")
        assert topic in beside or (topic == "curves" and {"batch_fit", "batch_decide"} <= beside), c
