"""tools/on_backgrounds.py: an instance-label set's wires laid on busy floors."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tangle_viz.evaluation.datasets import load_dataset

TOOL = Path(__file__).resolve().parents[2] / "tools" / "on_backgrounds.py"


def _tool():
    spec = importlib.util.spec_from_file_location("on_backgrounds", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _label_set(root: Path, scene) -> None:
    """One instance-label set of two photographs: a drawn X crossing on black, each wire its id."""
    (root / "S9" / "images").mkdir(parents=True)
    (root / "S9" / "labels").mkdir()
    labels = (scene.owner + 1).astype(np.uint8)  # 0 floor, 1 and 2 the wires
    img = scene.image.copy()
    img[labels == 0] = 0  # a plain black floor, as mBEST's
    for name in ("img0", "img1"):
        cv2.imwrite(str(root / "S9" / "images" / f"{name}.png"), img)
        cv2.imwrite(str(root / "S9" / "labels" / f"{name}.png"), labels)


def test_wires_are_kept_the_floor_replaced_and_the_truths_unchanged(tmp_path, x_crossing):
    pytest.importorskip("skimage")  # the floors are drawn from scikit-image's photographs too
    tool = _tool()
    _label_set(tmp_path / "in", x_crossing())
    assert tool.main([str(tmp_path / "in"), str(tmp_path / "a"), "--seed", "3"]) == 0
    assert tool.main([str(tmp_path / "in"), str(tmp_path / "b"), "--seed", "3"]) == 0
    assert tool.main([str(tmp_path / "in"), str(tmp_path / "c"), "--seed", "4"]) == 0
    src = cv2.imread(str(tmp_path / "in" / "S9" / "images" / "img0.png"))
    labels = cv2.imread(str(tmp_path / "in" / "S9" / "labels" / "img0.png"), cv2.IMREAD_UNCHANGED)
    out = cv2.imread(str(tmp_path / "a" / "S9" / "images" / "img0.jpg"))
    assert np.array_equal(cv2.imread(str(tmp_path / "a" / "S9" / "labels" / "img0.png"), cv2.IMREAD_UNCHANGED), labels)
    inside = cv2.erode((labels > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    outside = cv2.dilate((labels > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) == 0
    # the wires as they were (JPEG's error aside), the black floor gone
    assert np.abs(out[inside].astype(int) - src[inside].astype(int)).mean() < 6
    assert out[outside].mean() > 20 and out[outside].std() > 3
    # the same seed, the same files; another seed, another floor; each photograph its own
    a, b = (tmp_path / d / "S9" / "images" / "img0.jpg" for d in "ab")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != (tmp_path / "c" / "S9" / "images" / "img0.jpg").read_bytes()
    assert a.read_bytes() != (tmp_path / "a" / "S9" / "images" / "img1.jpg").read_bytes()
    floors = json.loads((tmp_path / "a" / "S9" / "floors.json").read_text())
    assert set(floors) == {"img0", "img1"} and all(f["kind"] for f in floors.values())
    # eval reads it as the label set it came from: the same truths
    before, after = load_dataset(str(tmp_path / "in" / "S9")), load_dataset(str(tmp_path / "a" / "S9"))
    assert [len(s.truth.crossings) for s in after] == [len(s.truth.crossings) for s in before]
    assert len(before[0].truth.crossings) == 1


def test_a_folder_with_no_label_sets_is_refused(tmp_path, capsys):
    pytest.importorskip("skimage")
    assert _tool().main([str(tmp_path), str(tmp_path / "out")]) == 2
    assert "no SET/images" in capsys.readouterr().err
