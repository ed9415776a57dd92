"""Section V.B: the paper's contour tracing (Fig. 7) and the OpenCV version production uses."""

import cv2
import numpy as np
import pytest

from detector.common.contour import find_contours, first_pixel, trace_boundary


def _both(mask):
    mask = np.asarray(mask, bool)
    return trace_boundary(mask, first_pixel(mask)), find_contours(mask)


def _components(binary):
    n, labels = cv2.connectedComponents(binary.astype(np.uint8), connectivity=8)
    return [labels == k for k in range(1, n)]


def _random_blobs(rng):
    h, w = rng.integers(3, 40, 2)
    a = rng.random((h, w)) < rng.uniform(0.15, 0.75)
    if rng.random() < 0.5:  # smoother, rounder shapes
        a = cv2.GaussianBlur(a.astype(np.float32), (3, 3), 0) > rng.uniform(0.3, 0.6)
    return a


@pytest.mark.parametrize("seed", range(4))
def test_paper_tracing_equals_find_contours_on_random_blobs(seed):
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(60):
        for comp in _components(_random_blobs(rng)):
            paper, cv = _both(comp)
            np.testing.assert_array_equal(paper, cv)
            checked += 1
    assert checked > 200


def test_contour_starts_at_the_first_raster_pixel_and_walks_the_border():
    rng = np.random.default_rng(9)
    for comp in _components(_random_blobs(rng) | True):  # one solid rectangle
        c = trace_boundary(comp, first_pixel(comp))
        assert tuple(c[0]) == (0, 0)
        # consecutive points are 8-neighbours, and every point is on the region
        steps = np.abs(np.diff(np.vstack([c, c[:1]]), axis=0)).max(axis=1)
        assert (steps == 1).all()
        assert comp[c[:, 1], c[:, 0]].all()


def test_rectangle_contour_is_its_border_once():
    m = np.zeros((8, 10), bool)
    m[2:6, 3:8] = True  # 5 wide, 4 high
    paper, cv = _both(m)
    np.testing.assert_array_equal(paper, cv)
    assert len(paper) == 2 * (5 + 4) - 4
    assert len({tuple(p) for p in paper}) == len(paper)
    assert tuple(paper[0]) == (3, 2)


def test_lone_pixel():
    m = np.zeros((5, 5), bool)
    m[2, 3] = True
    paper, cv = _both(m)
    assert paper.tolist() == [[3, 2]]
    assert cv.tolist() == [[3, 2]]


@pytest.mark.parametrize("shape", ["horizontal", "vertical", "diagonal", "antidiagonal", "L", "zigzag"])
def test_one_pixel_wide_lines_are_walked_there_and_back(shape):
    m = np.zeros((12, 12), bool)
    if shape == "horizontal":
        m[4, 2:9] = True
    elif shape == "vertical":
        m[1:10, 6] = True
    elif shape == "diagonal":
        m[np.arange(2, 9), np.arange(2, 9)] = True
    elif shape == "antidiagonal":
        m[np.arange(2, 9), np.arange(9, 2, -1)] = True
    elif shape == "L":
        m[2:9, 3] = True
        m[8, 3:10] = True
    else:
        m[[3, 4, 3, 4, 3, 4], [2, 3, 4, 5, 6, 7]] = True
    paper, cv = _both(m)
    np.testing.assert_array_equal(paper, cv)
    n = int(m.sum())
    if shape == "L":
        # on the way back the 8-connected walk cuts the corner diagonally: one visit fewer
        assert len(paper) == 2 * n - 3
    else:
        # a line of n pixels: out along one side and back along the other, ends visited once
        assert len(paper) == 2 * n - 2
    assert {tuple(p) for p in paper} == {(int(x), int(y)) for y, x in zip(*np.nonzero(m))}


def test_two_pixel_line():
    m = np.zeros((3, 4), bool)
    m[1, 1:3] = True
    paper, cv = _both(m)
    assert paper.tolist() == [[1, 1], [2, 1]]
    np.testing.assert_array_equal(paper, cv)


def test_region_with_a_hole_gives_the_outer_boundary_only():
    m = np.zeros((9, 9), bool)
    m[1:8, 1:8] = True
    m[3:6, 3:6] = False
    paper, cv = _both(m)
    np.testing.assert_array_equal(paper, cv)
    assert len(paper) == 24  # the 7x7 ring's outside
    assert not ((paper >= 2) & (paper <= 6)).all(axis=1).any()


def test_touching_the_image_border():
    m = np.ones((4, 6), bool)
    m[2:, :2] = False
    paper, cv = _both(m)
    np.testing.assert_array_equal(paper, cv)
