"""The C tracing of the windows' patches (`trace_windows` in detector/paper/_patches.c) gives the
rows that `find_patches`' numpy and OpenCV code gives (every crop traced on a mosaic with
OpenCV's border following): the same patches of every window, in the same order, with the same
contours, pixel counts and border tests, on drawn scenes, on noise of every density (lone
pixels, rings, one-pixel lines), on windows of several sizes and on the mBEST photographs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import detector
from detector import workspace
from detector.common import otsu
from detector.common.preprocess import prepare
from detector.paper.patches import find_patches
from detector.paper.window import window_boxes
from detector.workspace import Workspace
from helpers import MBEST, demo_scene, needs_mbest

needs_native = pytest.mark.skipif(workspace.COMPILED is None, reason="detector._native not built")


def _same_rows(binaries, boxes, cand_pass, cand_window, params):
    c = find_patches(binaries, boxes, cand_pass, cand_window, params, areas=True, ws=Workspace())
    n = find_patches(binaries, boxes, cand_pass, cand_window, params, areas=True, ws=Workspace(native=False))
    for name in ("cand", "area", "length", "kept", "whole"):
        assert np.array_equal(getattr(c, name), getattr(n, name)), name
    for k in range(len(n.cand)):
        assert np.array_equal(c.contour(k), n.contour(k))
    return len(n.cand)


def _every_window(binaries, boxes):
    return np.nonzero(np.ones((len(binaries), len(boxes)), bool))


@needs_native
def test_scene_and_noise_patches_are_traced_as_opencv_traces_them():
    params = detector.Params()
    img = demo_scene().image
    b = otsu.thresholded_edge_maps(prepare(img, params).blurred)[0]
    boxes = np.array(window_boxes(640, 480, 64, 64, 32), np.int64)
    assert _same_rows(b, boxes, *_every_window(b, boxes), params) > 100
    rng = np.random.default_rng(3)
    for density in (0.02, 0.1, 0.3, 0.5, 0.8):
        noise = (rng.random((3, 120, 150)) < density).astype(np.uint8)
        noise[0, 40:60, 30:50] = 1  # a ring with a hole and an island in it, a line one pixel wide
        noise[0, 44:56, 34:46] = 0
        noise[0, 49, 39] = 1
        noise[1, 10, :] = 1
        for win, stride, min_pixels in ((64, 32, 12), (40, 13, 1), (200, 64, 3)):  # 200: one window, clipped
            boxes = np.array(window_boxes(150, 120, win, win, stride), np.int64)
            p = detector.Params(min_patch_pixels=min_pixels)
            _same_rows(noise, boxes, *_every_window(noise, boxes), p)
        # boxes of many sizes in one call, as the strands method's Parmar cue asks (one per crossing)
        x0, y0 = rng.integers(0, 100, 60), rng.integers(0, 80, 60)
        boxes = np.stack([x0, y0, x0 + rng.integers(1, 50, 60), y0 + rng.integers(1, 40, 60)], 1).astype(np.int64)
        _same_rows(noise, boxes, rng.integers(0, 3, 60), np.arange(60), detector.Params())


@needs_native
@needs_mbest
def test_mbest_patches_are_traced_as_opencv_traces_them():
    params = detector.Params()
    for path in sorted(MBEST.glob("S3/images/*.jpg"))[:3]:
        b = otsu.thresholded_edge_maps(prepare(cv2.imread(str(path)), params).blurred)[0]
        h, w = b.shape[1:]
        boxes = np.array(window_boxes(w, h, 64, 64, 32), np.int64)
        assert _same_rows(b, boxes, *_every_window(b, boxes), params) > 100


@needs_native
def test_bad_trace_buffers_raise_value_errors():
    b = np.zeros((1, 8, 8), np.uint8)
    z = np.zeros(4, np.int64)
    pts = np.zeros((4, 2), np.int32)
    with pytest.raises(ValueError):  # a box reaching outside the image
        workspace.COMPILED.trace_windows(
            b, 1, 8, 8, np.zeros(1, np.int64), np.array([0, 0, 9, 8]), 1, 1, pts, 4, z, z, z, z, z, 4
        )
    with pytest.raises(ValueError):  # a pass that is not there
        workspace.COMPILED.trace_windows(
            b, 1, 8, 8, np.ones(1, np.int64), np.array([0, 0, 8, 8]), 1, 1, pts, 4, z, z, z, z, z, 4
        )
    full = np.ones((1, 8, 8), np.uint8)  # 28 border points, 4 given: told, not overrun
    assert (
        workspace.COMPILED.trace_windows(
            full, 1, 8, 8, np.zeros(1, np.int64), np.array([0, 0, 8, 8]), 1, 1, pts, 4, z, z, z, z, z, 4
        )
        == -1
    )
