"""The README's quick start runs as written, and every relative link of the docs resolves.

The quick-start blocks are found by the HTML comments just above them in README.md
(`<!-- quick-start-sh ... -->`, `<!-- quick-start-python ... -->`); they run in a temporary
folder holding `photo.jpg` (the built-in demo scene: two crossings) and `photo_mask.png` (its
wire pixels).
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

try:  # the layout of issue 18
    from tangle_viz.scenes.draw import demo_scene
except ImportError:  # the flat layout before it
    from tangle_viz.draw import demo_scene

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md")) + [README, ROOT / "recordings" / "README.md"]


def _block(marker: str, lang: str) -> str:
    """The first ```lang block after the line holding `<!-- marker`."""
    text = README.read_text(encoding="utf-8")
    at = text.find(f"<!-- {marker}")
    assert at >= 0, f"README.md has no <!-- {marker} --> comment"
    m = re.compile(rf"^```{lang}\n(.*?)^```", re.S | re.M).search(text, at)
    assert m, f"no ```{lang} block after <!-- {marker} -->"
    return m.group(1)


def _tangle_viz() -> str:
    exe = Path(sys.executable).with_name("tangle-viz")
    return str(exe) if exe.exists() else shutil.which("tangle-viz")


@pytest.fixture
def photo_dir(tmp_path):
    scene = demo_scene()
    cv2.imwrite(str(tmp_path / "photo.jpg"), scene.image)
    cv2.imwrite(str(tmp_path / "photo_mask.png"), (scene.owner >= 0).astype("uint8") * 255)
    return tmp_path


def _records(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def _check_record(rec: dict, at_least: int) -> None:
    assert "error" not in rec, rec
    assert rec["image"] == "photo.jpg" and (rec["width"], rec["height"]) == (640, 480)
    assert len(rec["tangles"]) >= at_least, rec["tangles"]
    for t in rec["tangles"]:
        assert 0.5 <= t["confidence"] <= 1.0  # the more likely strand is named on top
        assert 0 <= t["over_angle_deg"] < 180 and 0 <= t["under_angle_deg"] < 180
        assert 0 <= t["x"] < 640 and 0 <= t["y"] < 480


def test_readme_quick_start_commands(photo_dir):
    lines = [ln.split("#", 1)[0].strip() for ln in _block("quick-start-sh", "sh").splitlines()]
    commands = [shlex.split(ln) for ln in lines if ln]
    assert len(commands) >= 3, commands
    exe = _tangle_viz()
    assert exe, "tangle-viz is not installed"
    for argv in commands:
        assert argv[0] == "tangle-viz", argv
        run = subprocess.run([exe, *argv[1:]], cwd=photo_dir, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, f"{' '.join(argv)}: exit {run.returncode}\n{run.stderr}"
        if "--json" in argv:
            out = photo_dir / argv[argv.index("--json") + 1]
            records = _records(out.read_text())
        else:
            records = _records(run.stdout)
        assert len(records) == 1, run.stdout
        # every colour or mask the README uses must leave at least one of the scene's crossings
        # (red over blue is one of them); with no hint, both crossings
        hint = any(a in argv for a in ("--color", "--mask"))
        _check_record(records[0], at_least=1 if hint else 2)
        if "--save" in argv:
            rrd = photo_dir / argv[argv.index("--save") + 1]
            assert rrd.stat().st_size > 10_000, "the recording is (nearly) empty"
        if "--method" in argv:
            assert records[0]["method"] == argv[argv.index("--method") + 1]


def test_readme_quick_start_python(photo_dir, monkeypatch):
    code = _block("quick-start-python", "python")
    monkeypatch.chdir(photo_dir)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md quick start", "exec"), {"__name__": "__readme__"})
    printed = out.getvalue().splitlines()
    found = [ln for ln in printed if ln.startswith("tangle at (")]
    assert found, printed
    for ln in found:
        conf = float(ln.rsplit("confidence ", 1)[1])
        assert 0.5 <= conf <= 1.0, ln


# --- links ---------------------------------------------------------------------------------

_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    out = set()
    in_code = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    assert doc.exists(), doc
    broken = []
    for target in _LINK.findall(doc.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (doc.parent / file).resolve() if file else doc
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)}: broken links {broken}"


def test_docs_exist_and_readme_is_short():
    names = {p.name for p in (ROOT / "docs").glob("*.md")}
    assert {
        "paper-method.md",
        "strands-method.md",
        "debugger.md",
        "evaluation.md",
        "tuning.md",
        "performance.md",
    } <= names
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 200
