"""The C fits and decisions (`detector/_native_curves.c`) give what the numpy code they replace
gives (`batch_fit._fit_many`, `batch_decide.decide_batch`), bit for bit, on the patches of
drawn scenes and on made-up clouds that reach every branch: the exact fit, the lost pivots,
sums longer than numpy's pairwise blocks."""

from __future__ import annotations

import numpy as np
import pytest

import detector
from detector import batch_fit, native, otsu
from detector.paper import decide_windows
from detector.preprocess import prepare
from detector.window import window_boxes
from tangle_viz import draw

needs_native = pytest.mark.skipif(native.lib is None, reason="detector._native not built")


def _strip(rng, n: int, degree: int, width: float, noise: float, angle: float, at=(300.0, 200.0)) -> np.ndarray:
    """The outline of a thin band along a random polynomial: out along one side, back along the
    other, as a patch's contour runs (integer pixels)."""
    t = np.linspace(-1, 1, n)
    y = np.polynomial.polynomial.polyval(t, rng.normal(0, 1, degree + 1)) * 20 + rng.normal(0, noise, n)
    x = t * rng.uniform(10, 150)
    side = np.concatenate([np.stack([x, y + width], 1), np.stack([x, y - width], 1)[::-1]])
    c, s = np.cos(angle), np.sin(angle)
    pts = side @ np.array([[c, s], [-s, c]]) + at
    return np.rint(pts).astype(np.int32)


def _clouds(seed: int = 5) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(300):
        out.append(_strip(rng, int(rng.integers(3, 90)), int(rng.integers(0, 6)), rng.uniform(0, 4),
                          rng.choice([0.0, 0.3, 2.0]), rng.uniform(0, np.pi)))
    for n in (64, 65, 70, 130, 400, 4500, 9000):  # beyond the pairwise sum's blocks of 128
        out.append(_strip(rng, n, 3, 2.0, 0.5, rng.uniform(0, np.pi)))
    # mid-points on three spots (a contour that runs back over itself pairs each point with
    # itself): too few abscissae for the higher degrees, whose pivots are lost
    spots = [[40, 40], [43, 41], [46, 40]] * 4
    out.append(np.array(spots + spots[::-1] + [[46, 40]], np.int32))
    return out


class _Recorder:
    """native.lib, recording what each fit_patches call returned and its patches' status."""

    def __init__(self, lib):
        self.lib, self.calls = lib, []

    def __getattr__(self, name):
        return getattr(self.lib, name)

    def fit_patches(self, *args):
        done = self.lib.fit_patches(*args)
        self.calls.append((done, np.bincount(args[-1], minlength=3) if done else None))
        return done


def _fit(contours, params, lib):
    saved = native.lib
    native.lib = lib
    try:
        lengths = np.array([len(c) for c in contours], np.int64)
        starts = np.cumsum(lengths) - lengths
        return batch_fit.fit_batch(np.concatenate(contours), starts, lengths, params)
    finally:
        native.lib = saved


def _same_fits(a, b) -> None:
    assert a.exact == b.exact
    for name in ("mid_count", "mean", "fitted", "origin", "axis", "normal", "coeffs", "degree", "scale", "u_min",
                 "u_max", "rms"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name


@needs_native
@pytest.mark.parametrize("tolerance", [1.0, 0.05, 3.0])
def test_fits_match_numpy(tolerance):
    params = detector.Params(fit_tolerance_px=tolerance)
    clouds = _clouds()
    rec = _Recorder(native.lib)
    fast, slow = _fit(clouds, params, rec), _fit(clouds, params, None)
    _same_fits(fast, slow)
    assert len(rec.calls) == 1 and rec.calls[0][0], "C handed the batch back"
    status = rec.calls[0][1]
    assert status[0] > 250 and status[1] >= 1  # fitted in C; lost pivots, for numpy
    assert fast.fitted.sum() > 250
    if tolerance >= 1.0:  # the clouds reach several degrees
        assert len(set(fast.degree[fast.fitted].tolist())) >= 3


@needs_native
def test_a_residual_at_the_tolerance_goes_to_the_exact_fit():
    clouds = _clouds()
    first = _fit(clouds, detector.Params(), None)
    i = int(np.flatnonzero(first.fitted & (first.degree == 2))[0])
    params = detector.Params(fit_tolerance_px=float(first.rms[i]))  # within rounding of patch i's residual
    rec = _Recorder(native.lib)
    _same_fits(_fit(clouds, params, rec), _fit(clouds, params, None))
    assert rec.calls[0][0] and rec.calls[0][1][2] >= 1


@needs_native
def test_a_batch_with_one_spot_is_fitted_by_numpy_whole():
    # a patch whose mid-points share one abscissa makes np.linspace change its formula for the
    # whole batch: C hands the batch back
    rng = np.random.default_rng(1)
    clouds = [_strip(rng, 40, 2, 2.0, 0.3, 0.5) for _ in range(5)] + [np.array([[5, 5]] * 12, np.int32)]
    rec = _Recorder(native.lib)
    fb = _fit(clouds, detector.Params(), rec)
    _same_fits(fb, _fit(clouds, detector.Params(), None))
    assert [done for done, _ in rec.calls] == [False]


def _scene_windows():
    for img in (draw.demo_scene().image, draw.demo_scene((320, 240)).image):
        b = otsu.thresholded_edge_maps(prepare(img, detector.Params()).blurred)[0]
        h, w = b.shape[1:]
        boxes = np.array(window_boxes(w, h, 60, 60, 30), np.int64)
        cand_pass, cand_window = np.nonzero(np.ones((len(b), len(boxes)), bool))
        yield b, boxes, cand_pass, cand_window, (w, h)


@needs_native
def test_scene_patches_fit_as_numpy_fits_them():
    for b, boxes, cp, cw, size in _scene_windows():
        found = detector.patches.find_patches(b, boxes, cp, cw, detector.Params())
        rows = np.flatnonzero(found.kept)
        contours = [found.contour(r) for r in rows]
        _same_fits(_fit(contours, detector.Params(), native.lib), _fit(contours, detector.Params(), None))


@needs_native
def test_bad_fit_buffers_raise_value_errors():
    f = np.zeros(4)
    with pytest.raises(ValueError):  # a patch reaching past the mid-points
        native.lib.fit_patches(f, f, np.array([2], np.int64), np.array([4], np.int64), 1, np.zeros(2), 5, 1.0,
                               np.zeros(2), np.zeros(2), np.zeros(6), np.zeros(1, np.int64), *(np.zeros(1),) * 4,
                               np.zeros(1, np.uint8))
    with pytest.raises(ValueError):  # coeffs of the wrong size
        native.lib.fit_patches(f, f, np.array([0], np.int64), np.array([4], np.int64), 1, np.zeros(2), 5, 1.0,
                               np.zeros(2), np.zeros(2), np.zeros(5), np.zeros(1, np.int64), *(np.zeros(1),) * 4,
                               np.zeros(1, np.uint8))
