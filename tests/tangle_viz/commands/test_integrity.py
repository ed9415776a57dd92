"""Outputs are whole or absent: recordings and JSON appear under their final name only when
complete (and pass `rerun rrd verify`); an interrupted run (SIGINT, SIGTERM, SIGKILL) leaves no
file under the final name; servers stay on loopback unless asked; output is deterministic."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from helpers import REPO, repo_env, rrd_verify, start_paused


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "tangle_viz.cli", *map(str, args)]


def run_cli(*args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout, cwd=cwd or REPO, env=repo_env())


@pytest.fixture(scope="module")
def images(tmp_path_factory, demo_image_path, x_crossing):
    small = tmp_path_factory.mktemp("images") / "small_x.png"
    cv2.imwrite(str(small), x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0)).image)
    return small, demo_image_path


def test_saved_recording_and_json_are_complete(images, tmp_path):
    small, _ = images
    out, js = tmp_path / "out" / "run.rrd", tmp_path / "out" / "run.jsonl"
    proc = run_cli("detect", small, small, "--save", out, "--json", js)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["run.jsonl", "run.rrd"]  # no temporary left
    check = rrd_verify(out)
    assert check.returncode == 0, check.stdout + check.stderr
    records = [json.loads(line) for line in js.read_text().splitlines()]
    assert len(records) == 2 and all(r["tangles"] for r in records)
    assert proc.stdout == ""  # the JSON went to the file


def test_no_recording_when_every_image_failed(tmp_path):
    """--save with nothing readable: exit 1, one line on stderr per image, and no file (it would hold
    only the layout); the JSON Lines still say what failed."""
    out, js = tmp_path / "run.rrd", tmp_path / "run.jsonl"
    proc = run_cli("detect", tmp_path / "missing.jpg", "--save", out, "--json", js)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "no recording written" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.jsonl"]
    assert "error" in json.loads(js.read_text())


def test_per_image_recordings_skip_bad_images(images, tmp_path):
    """--record writes recordings/<name>.rrd per image; a bad image gets none, and no temp file stays."""
    small, _ = images
    bad = tmp_path / "broken.png"
    bad.write_bytes(small.read_bytes()[:300])
    proc = run_cli("detect", small, bad, "--record", cwd=tmp_path)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    written = sorted(p.name for p in (tmp_path / "recordings").iterdir())
    assert written == ["small_x.rrd"]
    assert rrd_verify(tmp_path / "recordings" / "small_x.rrd").returncode == 0


# --- interrupted runs -----------------------------------------------------------------------


def _start_and_interrupt(images, tmp_path, sig) -> tuple[subprocess.Popen, str, Path]:
    """Start a recording run of three images; once the first is done and recorded, send `sig`.
    No race with the run's speed: the run waits for the signal at that point
    (`tangle_viz.testhook`: it writes its pid to a file and waits there)."""
    _, demo = images
    out = tmp_path / "final" / "run.rrd"
    js = tmp_path / "final" / "run.jsonl"
    proc = start_paused(["detect", *[demo] * 3, "--save", out, "--json", js], tmp_path / "ready")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return proc, err, out


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_leaves_nothing(images, tmp_path, sig, code):
    """Ctrl-C and kill: cleanup runs, so neither the final files nor temporary files remain."""
    proc, err, out = _start_and_interrupt(images, tmp_path, sig)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"tangle-viz detect: interrupted ({signal.Signals(sig).name})"
    assert list(out.parent.iterdir()) == []


def test_sigkill_leaves_nothing(images, tmp_path):
    """SIGKILL cannot be caught, and still nothing is left: the recording is written to a file
    with no name (O_TMPFILE), named only when complete; the JSON lines file, a hidden
    `.run.jsonl.*` temporary, is the only thing that may stay, never under the final name."""
    proc, _, out = _start_and_interrupt(images, tmp_path, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    names = sorted(p.name for p in out.parent.iterdir())
    assert "run.rrd" not in names and "run.jsonl" not in names
    assert all(n.startswith(".run.jsonl") for n in names), names


# --- servers stay local ----------------------------------------------------------------------


def test_bind_without_serve_is_refused(images):
    proc = run_cli("detect", images[0], "--bind", "0.0.0.0")
    assert proc.returncode == 2
    assert proc.stderr.strip() == "tangle-viz detect: error: --bind 0.0.0.0: only used with --serve"


def test_binding_beyond_loopback_warns(images):
    """The warning comes before anything starts; a bad --set then stops the run, so no server
    ever opens here (tests must not listen beyond loopback)."""
    proc = run_cli("detect", images[0], "--serve", "--bind", "0.0.0.0", "--set", "no_such_knob=1")
    assert proc.returncode == 2
    warning, error = proc.stderr.strip().splitlines()
    assert warning.startswith("tangle-viz detect: warning: --bind 0.0.0.0") and "other machines" in warning
    assert "no_such_knob" in error


def test_loopback_needs_no_warning(images):
    for bind in ("127.0.0.1", "::1", "localhost"):
        proc = run_cli("detect", images[0], "--serve", "--bind", bind, "--set", "no_such_knob=1")
        assert proc.returncode == 2
        assert "warning" not in proc.stderr, (bind, proc.stderr)


def test_default_bind_is_loopback():
    from tangle_viz.commands.detect import parser

    assert parser().parse_args(["x.png", "--serve"]).bind == "127.0.0.1"


# --- deterministic output ----------------------------------------------------------------------

ELAPSED = re.compile(r'"elapsed_ms": [0-9.]+')


def test_same_input_gives_byte_identical_json(images, tmp_path):
    small, demo = images
    runs = []
    for i in range(2):
        js = tmp_path / f"run{i}.jsonl"
        proc = run_cli("detect", demo, small, "--json", js)
        assert proc.returncode == 0, proc.stderr
        runs.append(js.read_bytes())
    assert b"elapsed_ms" in runs[0] and b'"tangles": [{' in runs[0]
    first, second = (ELAPSED.sub('"elapsed_ms": _', r.decode()) for r in runs)
    assert first == second


def test_json_is_written_whole_or_not_at_all(tmp_path):
    from tangle_viz.imageio import write_json_atomic

    obj = {"rows": [{"x": 1.5, "name": "a"}] * 3, "n": None}
    write_json_atomic(tmp_path / "r.json", obj)
    assert (tmp_path / "r.json").read_text() == json.dumps(obj, indent=1) + "\n"
    with pytest.raises(TypeError):
        write_json_atomic(tmp_path / "bad.json", {"rows": [1, 2], "oops": object()})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]  # no half-written file, no temp file
