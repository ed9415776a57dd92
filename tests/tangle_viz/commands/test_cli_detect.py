"""`tangle-viz detect` through the real command line, on drawn PNGs."""

import json
import math
import subprocess
import sys

import cv2
import pytest

import detector
from detector import Params
from helpers import REPO, repo_env, straight_wire, x_crossing

TOP_KEYS = {"image", "width", "height", "method", "params", "elapsed_ms", "tangles", "strands", "groups"}
TANGLE_KEYS = {"x", "y", "confidence", "over_angle_deg", "under_angle_deg", "pass"}
# documented in the README as well
TANGLE_EXTRA_KEYS = {"window", "passes", "votes", "crossing_confidence", "over_strand", "under_strand"}


def tangle_viz(*args, cwd):
    """Run the installed `tangle-viz` (or the module, if the venv has no script yet)."""
    script = REPO / ".venv" / "bin" / "tangle-viz"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "tangle_viz.cli"]
    return subprocess.run(cmd + list(args), cwd=cwd, capture_output=True, text=True, timeout=180, env=repo_env())


def lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def _scenes():
    return {"x": x_crossing(), "straight": straight_wire()}


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("images")
    for name, sc in _scenes().items():
        assert cv2.imwrite(str(d / f"{name}.png"), sc.image)
    return d


@pytest.fixture(scope="module")
def single(images):
    return tangle_viz("detect", "x.png", cwd=images)


def test_one_image_gives_one_json_line_with_the_documented_keys(single):
    assert single.returncode == 0, single.stderr
    assert single.stderr == ""
    (rec,) = lines(single.stdout)
    assert single.stdout.count("\n") == 1
    assert set(rec) == TOP_KEYS
    assert rec["image"] == "x.png"  # the path as given
    assert (rec["width"], rec["height"], rec["method"]) == (640, 480, detector.DEFAULT_METHOD)
    assert rec["params"] == Params().to_dict()
    assert isinstance(rec["elapsed_ms"], (int, float)) and rec["elapsed_ms"] > 0
    (t,) = rec["tangles"]
    assert TANGLE_KEYS <= set(t) <= TANGLE_KEYS | TANGLE_EXTRA_KEYS
    (truth,) = _scenes()["x"].crossings
    assert math.hypot(t["x"] - truth.x, t["y"] - truth.y) <= 5
    assert 0 < t["confidence"] <= 1
    assert 0 <= t["over_angle_deg"] < 180 and 0 <= t["under_angle_deg"] < 180
    # the deciding pass: a compass direction for `paper`, the method's name for `strands`
    assert t["pass"] in (*detector.paper.method.DIRECTIONS, "strands") and t["pass"] in t["passes"]


def test_cli_output_is_the_library_result(single, images):
    (rec,) = lines(single.stdout)
    img = cv2.imread(str(images / "x.png"), cv2.IMREAD_UNCHANGED)
    expected = [t.to_json() for t in detector.detect(img).tangles]
    assert rec["tangles"] == json.loads(json.dumps(expected))


def test_json_file_with_two_images_gives_two_lines_in_order(images, tmp_path):
    out = tmp_path / "out" / "result.jsonl"
    done = tangle_viz("detect", "straight.png", str(images / "x.png"), "--json", str(out), cwd=images)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""  # the lines went to the file
    recs = lines(out.read_text())
    assert [r["image"] for r in recs] == ["straight.png", str(images / "x.png")]
    assert recs[0]["tangles"] == [] and len(recs[1]["tangles"]) == 1
    assert all(set(r) == TOP_KEYS for r in recs)
    assert sorted(p.name for p in out.parent.iterdir()) == ["result.jsonl"]  # no temporary left behind


def test_missing_image_gives_an_error_line_and_the_others_still_run(images):
    done = tangle_viz("detect", "nosuch.png", "x.png", cwd=images)
    assert done.returncode == 1
    first, second = lines(done.stdout)
    assert set(first) == {"image", "error"} and first["image"] == "nosuch.png"
    assert "nosuch.png" in first["error"] and "\n" not in first["error"]
    assert second["image"] == "x.png" and len(second["tangles"]) == 1
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and "nosuch.png" in err[0] and "error" in err[0]
    assert "Traceback" not in done.stderr


def test_color_option_selects_the_wire(images):
    done = tangle_viz("detect", "x.png", "--color", "red", cwd=images)
    assert done.returncode == 0, done.stderr
    (rec,) = lines(done.stdout)
    assert rec["params"]["colors"] == ["red"]
    img = cv2.imread(str(images / "x.png"), cv2.IMREAD_UNCHANGED)
    expected = detector.detect(img, Params(colors=("red",)))
    assert rec["tangles"] == json.loads(json.dumps([t.to_json() for t in expected.tangles]))
    assert rec.get("warnings", []) == list(expected.warnings)


def test_bad_color_is_a_usage_error_and_writes_nothing(images, tmp_path):
    out = tmp_path / "never.jsonl"
    done = tangle_viz("detect", "x.png", "--color", "nosuch", "--json", str(out), cwd=images)
    assert done.returncode == 2
    assert done.stdout == ""
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and "nosuch" in err[0] and "Traceback" not in done.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("method", ["paper", "strands"])
def test_an_image_smaller_than_a_window_is_said_so_by_the_method_of_windows_only(tmp_path, capsys, method):
    from tangle_viz.cli import main as cli_main

    assert cv2.imwrite(str(tmp_path / "strip.png"), cv2.resize(x_crossing().image, (640, 50)))
    assert cli_main(["detect", str(tmp_path / "strip.png"), "--method", method, "--no-progress"]) == 0
    (record,) = lines(capsys.readouterr().out)
    windows = [w for w in record.get("warnings", []) if "window" in w]
    assert len(windows) == (method == "paper")
