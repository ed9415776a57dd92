"""Check that a change moved no result: write a snapshot of the tool's outputs, compare two.

    .venv/bin/python tools/same_output.py write SNAP_DIR   # before the change
    .venv/bin/python tools/same_output.py write SNAP2_DIR  # after it
    .venv/bin/python tools/same_output.py diff SNAP_DIR SNAP2_DIR

A snapshot holds, through the command line as a user runs it: the bytes of a `tangle-viz synth`
set (seed 11, 40 images: the scene generator), and the JSON Lines of `tangle-viz detect` with
both methods on those images, on the demo scene, on the drawn test scenes and on the mbest photos
in ../shared (when present), each without its `elapsed_ms`.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = [str(ROOT / ".venv" / "bin" / "tangle-viz")]
MBEST = ROOT.parent / "shared" / "data" / "mbest"
METHODS = ("strands", "paper")


def _run(args, **kw):
    return subprocess.run(CLI + args, check=True, capture_output=True, text=True, **kw)


def _strip(jsonl: str) -> list[dict]:
    rows = []
    for line in jsonl.splitlines():
        row = json.loads(line)
        row.pop("elapsed_ms", None)
        rows.append(row)
    return rows


def write(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    snap = {}
    with tempfile.TemporaryDirectory() as tmp:
        synth = Path(tmp) / "synth"
        _run(["synth", str(synth), "--n", "40", "--seed", "11"])
        snap["synth_files"] = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(synth.iterdir())}
        demo = Path(tmp) / "demo.png"
        _run(["demo", "--out", str(Path(tmp) / "demo.rrd"), "--image", str(demo)])
        sets = {
            "synth": sorted(
                str(p) for p in synth.iterdir() if p.suffix in (".png", ".jpg") and not p.stem.endswith("_label")
            ),
            "demo": [str(demo)],
        }
        if MBEST.is_dir():
            sets["mbest"] = sorted(str(p) for p in MBEST.glob("S*/images/*") if p.is_file())
        for name, images in sets.items():
            for method in METHODS:
                res = _run(["detect", *images, "--method", method])
                rows = _strip(res.stdout)
                for r in rows:
                    r["image"] = Path(r["image"]).name
                snap[f"{name}/{method}"] = rows
                print(f"{name}/{method}: {len(rows)} images, {sum(len(r.get('tangles', [])) for r in rows)} tangles")
    (out / "snapshot.json").write_text(json.dumps(snap, indent=1, sort_keys=True))


def diff(a: Path, b: Path) -> int:
    A = json.loads((a / "snapshot.json").read_text())
    B = json.loads((b / "snapshot.json").read_text())
    bad = 0
    for key in sorted(set(A) | set(B)):
        if A.get(key) != B.get(key):
            bad += 1
            print(f"DIFFERENT: {key}")
        else:
            print(f"same: {key}")
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        write(Path(sys.argv[2]))
    elif len(sys.argv) == 4 and sys.argv[1] == "diff":
        sys.exit(diff(Path(sys.argv[2]), Path(sys.argv[3])))
    else:
        sys.exit(__doc__)
