"""`tangle-viz detect --draw`, the per-image summary on a terminal, and --mask patterns (issue 19)."""

import json
import os
import pty
import subprocess
import sys

import cv2
import numpy as np
import pytest

from helpers import REPO, repo_env, straight_wire, x_crossing


def tangle_viz(*args, cwd, **kw):
    cmd = [sys.executable, "-m", "tangle_viz", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=180, env=repo_env(), **kw)


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("draw")
    assert cv2.imwrite(str(d / "x.png"), x_crossing().image)
    assert cv2.imwrite(str(d / "straight.png"), straight_wire().image)
    (d / "sub").mkdir()
    assert cv2.imwrite(str(d / "sub" / "y.jpg"), x_crossing().image)
    return d


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_one_image_one_picture_of_its_size(images, tmp_path):
    out = tmp_path / "pics" / "x_drawn.png"
    done = tangle_viz("detect", "x.png", "--draw", str(out), cwd=images)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # not a terminal: no summary
    pic = cv2.imread(str(out))
    assert pic.shape == x_crossing().image.shape
    assert not np.array_equal(pic, x_crossing().image)
    assert _files(tmp_path) == ["pics/x_drawn.png"]  # nothing temporary left


def test_several_images_into_a_folder_or_a_pattern(images, tmp_path):
    done = tangle_viz("detect", "x.png", "straight.png", "sub/y.jpg", "--draw", str(tmp_path / "f"), cwd=images)
    assert done.returncode == 0, done.stderr
    assert _files(tmp_path) == ["f/straight.png", "f/x.png", "f/y.png"]
    done = tangle_viz("detect", "x.png", "sub/y.jpg", "--draw", str(tmp_path / "p" / "{stem}_drawn.jpg"), cwd=images)
    assert done.returncode == 0, done.stderr
    assert [f for f in _files(tmp_path) if f.startswith("p/")] == ["p/x_drawn.jpg", "p/y_drawn.jpg"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["x.png", "straight.png", "--draw", "one.png"], "2 images need a folder or a pattern"),
        (["x.png", "sub/x.png", "--draw", "{stem}.jpg"], "would both be drawn to"),
        (["x.png", "--draw", "x.png"], "would overwrite the input image"),
        (["x.png", "--draw", "x.gif"], "a picture must end in .png, .jpg, .jpeg"),
        (["x.png", "--draw", "{name}.png"], "unknown field {name}"),
        # --write-mask (tests/tangle_viz/commands/test_write_mask.py)
        (["x.png", "straight.png", "--write-mask", "m.png"], "2 images need a pattern such as '{stem}_mask.png'"),
        (["x.png", "--write-mask", "x_mask.jpg"], "a mask is written as PNG"),
        (["x.png", "--write-mask", "x.png"], "would overwrite the input image"),
        (["x.png", "sub/x.png", "--write-mask", "/tmp/{stem}.png"], "would both write"),
        (["x.png", "--write-mask", "{name}.png"], "unknown field {name}"),
        (["x.png", "--mask", "straight.png", "--write-mask", "straight.png"], "would overwrite the --mask it reads"),
        (["x.png", "--write-mask", "m.png", "--method", "paper"], "Parmar's method (--method paper) has none"),
    ],
)
def test_bad_draw_and_mask_targets_are_one_line_usage_errors_before_any_work(images, args, message):
    before = _files(images)
    done = tangle_viz("detect", *args, cwd=images)
    assert done.returncode == 2, done.stderr
    assert done.stdout == "" and done.stderr.count("\n") == 1 and message in done.stderr, done.stderr
    assert _files(images) == before


def test_an_unreadable_image_is_skipped_and_the_other_pictures_are_written(images, tmp_path):
    done = tangle_viz("detect", "nosuch.png", "x.png", "--draw", str(tmp_path), cwd=images)
    assert done.returncode == 1
    assert _files(tmp_path) == ["x.png"]
    assert done.stderr.count("\n") == 1 and "nosuch.png" in done.stderr


def test_on_a_terminal_a_summary_per_image_and_a_progress_bar(images, tmp_path):
    main, child = pty.openpty()
    try:
        cmd = [sys.executable, "-m", "tangle_viz", "detect", "x.png", "straight.png", "--draw", str(tmp_path)]
        done = subprocess.run(cmd, cwd=images, stdout=subprocess.PIPE, stderr=child, env=repo_env(), timeout=180)
        os.close(child)
        child = None
        err = b""
        while True:
            try:
                chunk = os.read(main, 65536)
            except OSError:
                break
            if not chunk:
                break
            err += chunk
    finally:
        if child is not None:
            os.close(child)
        os.close(main)
    assert done.returncode == 0
    text = err.decode()
    assert "x.png: 1 tangle: #1 (320, 240)" in text and "straight.png: 0 tangles" in text
    assert "detect [" in text and "2/2 images" in text
    assert [json.loads(line)["image"] for line in done.stdout.decode().splitlines()] == ["x.png", "straight.png"]


def test_progress_on_request_and_never_in_the_json(images):
    done = tangle_viz("detect", "x.png", "straight.png", "--progress", cwd=images)
    assert done.returncode == 0
    assert "x.png: 1 tangle" in done.stderr and "2/2 images" in done.stderr
    assert len(done.stdout.splitlines()) == 2


def test_a_person_sees_the_methods_warnings_and_a_script_only_in_the_json(tmp_path):
    assert cv2.imwrite(str(tmp_path / "tiny.png"), x_crossing(size=(90, 80), length=70, widths=(5.0, 5.0)).image)
    for shown in (True, False):
        done = tangle_viz("detect", "tiny.png", "--progress" if shown else "--no-progress", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        (warning,) = json.loads(done.stdout)["warnings"]
        assert "the image is only 90x80 px" in warning
        line = f"tangle-viz detect: warning: tiny.png: {warning}"
        assert (line in done.stderr.splitlines()) is shown, done.stderr


# --- --mask FILE or PATTERN -----------------------------------------------------------------------


@pytest.fixture()
def masked(tmp_path):
    for name in ("a", "b", "c"):
        assert cv2.imwrite(str(tmp_path / f"{name}.png"), x_crossing().image)
    owner = np.asarray(x_crossing().owner)
    assert cv2.imwrite(str(tmp_path / "a_mask.png"), ((owner >= 0) * 255).astype(np.uint8))
    assert cv2.imwrite(str(tmp_path / "c_mask.png"), np.zeros((10, 10), np.uint8))  # the wrong size
    return tmp_path


def test_mask_pattern_per_image_with_errors_naming_the_mask(masked):
    done = tangle_viz("detect", "a.png", "b.png", "c.png", "--mask", "{stem}_mask.png", cwd=REPO)
    assert done.returncode == 1  # the images are not in REPO: every one fails, each on its own line
    done = tangle_viz("detect", "a.png", "b.png", "c.png", "--mask", "{stem}_mask.png", cwd=masked)
    assert done.returncode == 1
    a, b, c = (json.loads(line) for line in done.stdout.splitlines())
    assert a["image"] == "a.png" and len(a["tangles"]) == 1 and "error" not in a
    assert b["error"] == "b.png: mask b_mask.png: no such file"
    assert c["error"] == "c.png: mask c_mask.png: is 10x10 px but the image is 640x480"
    err = done.stderr.splitlines()
    assert len(err) == 2 and "b_mask.png" in err[0] and "c_mask.png" in err[1]
    assert "Traceback" not in done.stderr


def test_mask_pattern_is_relative_to_each_image(masked):
    done = tangle_viz("detect", str(masked / "a.png"), "--mask", "{stem}_mask.png", cwd=REPO)
    assert done.returncode == 0, done.stderr
    (rec,) = (json.loads(line) for line in done.stdout.splitlines())
    assert len(rec["tangles"]) == 1


def test_one_mask_file_for_every_image_is_still_read_once(masked):
    done = tangle_viz("detect", "a.png", "b.png", "--mask", "a_mask.png", cwd=masked)
    assert done.returncode == 0, done.stderr
    done = tangle_viz("detect", "a.png", "--mask", "nosuch_mask.png", cwd=masked)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "nosuch_mask.png" in done.stderr
