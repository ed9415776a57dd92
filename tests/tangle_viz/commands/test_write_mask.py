"""`tangle-viz detect --write-mask`: the wire mask the method found, as a PNG to correct and give
back with --mask (issue 16: where the mask does not look like wires, the user is told to give one)."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from helpers import repo_env, straight_wire, x_crossing


def tangle_viz(*args, cwd):
    cmd = [sys.executable, "-m", "tangle_viz", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=180, env=repo_env())


def _tangles(stdout):
    lines = [json.loads(line) for line in stdout.splitlines()]
    return [[(t["x"], t["y"], t["over_angle_deg"]) for t in r["tangles"]] for r in lines]


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def scenes():
    return {"x": x_crossing(), "straight": straight_wire(), "small": x_crossing(size=(200, 150), widths=(7.0, 7.0))}


@pytest.fixture
def images(tmp_path, scenes):
    for name, scene in scenes.items():
        assert cv2.imwrite(str(tmp_path / f"{name}.png"), scene.image)
    (tmp_path / "sub").mkdir()
    assert cv2.imwrite(str(tmp_path / "sub" / "y.png"), scenes["x"].image)
    return tmp_path


def test_the_mask_is_the_wires_at_the_image_size_and_gives_the_same_tangles_back(images, scenes):
    done = tangle_viz("detect", "x.png", "--write-mask", "out/x_mask.png", cwd=images)
    assert done.returncode == 0, done.stderr
    mask = cv2.imread(str(images / "out" / "x_mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask.shape == scenes["x"].image.shape[:2] and mask.dtype == np.uint8
    assert set(np.unique(mask)) == {0, 255}
    truth = scenes["x"].owner >= 0
    wire = mask > 0
    assert np.count_nonzero(wire & truth) / np.count_nonzero(wire | truth) > 0.9  # IoU with the drawn tubes
    again = tangle_viz("detect", "x.png", "--mask", "out/x_mask.png", cwd=images)
    assert again.returncode == 0, again.stderr
    (first,), (second,) = _tangles(done.stdout), _tangles(again.stdout)
    assert len(first) == len(second) == 1
    assert np.allclose(first, second, atol=1.0)


def test_several_images_write_beside_each_image_where_mask_reads_them_back(images):
    done = tangle_viz("detect", "x.png", "straight.png", "sub/y.png", "--write-mask", "{stem}_mask.png", cwd=images)
    assert done.returncode == 0, done.stderr
    assert {"x_mask.png", "straight_mask.png", "sub/y_mask.png"} <= set(_files(images))
    assert not [f for f in _files(images) if "tmp" in f or f.startswith(".")]  # nothing temporary left
    again = tangle_viz("detect", "x.png", "straight.png", "sub/y.png", "--mask", "{stem}_mask.png", cwd=images)
    assert again.returncode == 0, again.stderr
    assert [len(t) for t in _tangles(again.stdout)] == [1, 0, 1]


def test_an_image_found_enlarged_gets_its_mask_at_its_own_size(images, scenes):
    done = tangle_viz("detect", "small.png", "--write-mask", "small_mask.png", cwd=images)
    assert done.returncode == 0, done.stderr
    mask = cv2.imread(str(images / "small_mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (150, 200)
    truth = scenes["small"].owner >= 0
    assert np.count_nonzero((mask > 0) & truth) / np.count_nonzero((mask > 0) | truth) > 0.8


def test_an_unreadable_image_gets_no_mask_and_the_others_do(images):
    done = tangle_viz("detect", "nosuch.png", "x.png", "--write-mask", "{stem}_mask.png", cwd=images)
    assert done.returncode == 1
    assert "x_mask.png" in _files(images) and "nosuch_mask.png" not in _files(images)
    assert done.stderr.count("\n") == 1 and "nosuch.png" in done.stderr
