"""The C fits and decisions (`detector/paper/_curves.c`) give what the numpy code they replace
gives (`batch_fit._fit_many`, `batch_decide.decide_batch`), bit for bit, on the patches of
drawn scenes and on made-up clouds that reach every branch: the exact fit, the lost pivots,
sums longer than numpy's pairwise blocks."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

import detector
from detector import workspace
from detector.common import otsu
from detector.common.preprocess import prepare
from detector.paper import batch_fit
from detector.paper.batch_decide import decide_batch
from detector.paper.method import decide_windows
from detector.paper.window import window_boxes
from helpers import MBEST, demo_scene, needs_mbest

needs_native = pytest.mark.skipif(workspace.COMPILED is None, reason="detector._native not built")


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
        out.append(
            _strip(
                rng,
                int(rng.integers(3, 90)),
                int(rng.integers(0, 6)),
                rng.uniform(0, 4),
                rng.choice([0.0, 0.3, 2.0]),
                rng.uniform(0, np.pi),
            )
        )
    for n in (64, 65, 70, 130, 400, 4500, 9000):  # beyond the pairwise sum's blocks of 128
        out.append(_strip(rng, n, 3, 2.0, 0.5, rng.uniform(0, np.pi)))
    # mid-points on three spots (a contour that runs back over itself pairs each point with
    # itself): too few abscissae for the higher degrees, whose pivots are lost
    spots = [[40, 40], [43, 41], [46, 40]] * 4
    out.append(np.array(spots + spots[::-1] + [[46, 40]], np.int32))
    return out


class _Recorder:
    """workspace.COMPILED, recording what each fit_patches call returned and its patches' status."""

    def __init__(self, lib):
        self.lib, self.calls = lib, []

    def __getattr__(self, name):
        return getattr(self.lib, name)

    def fit_patches(self, *args):
        done = self.lib.fit_patches(*args)
        self.calls.append((done, np.bincount(args[-1], minlength=3) if done else None))
        return done


def _with_lib(lib) -> workspace.Workspace:
    """A workspace that calls `lib` (the compiled module, a recorder of it, or None: numpy)."""
    ws = workspace.Workspace()
    ws.lib = lib
    return ws


def _fit(contours, params, lib):
    lengths = np.array([len(c) for c in contours], np.int64)
    starts = np.cumsum(lengths) - lengths
    return batch_fit.fit_batch(np.concatenate(contours), starts, lengths, params, _with_lib(lib))


def _same_fits(a, b) -> None:
    assert a.exact == b.exact
    for name in (
        "mid_count",
        "mean",
        "fitted",
        "origin",
        "axis",
        "normal",
        "coeffs",
        "degree",
        "scale",
        "u_min",
        "u_max",
        "rms",
    ):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name


@needs_native
@pytest.mark.parametrize("tolerance", [1.0, 0.05, 3.0])
def test_fits_match_numpy(tolerance):
    params = detector.Params(fit_tolerance_px=tolerance)
    clouds = _clouds()
    rec = _Recorder(workspace.COMPILED)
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
    rec = _Recorder(workspace.COMPILED)
    _same_fits(_fit(clouds, params, rec), _fit(clouds, params, None))
    assert rec.calls[0][0] and rec.calls[0][1][2] >= 1


@needs_native
def test_a_batch_with_one_spot_is_fitted_by_numpy_whole():
    # a patch whose mid-points share one abscissa makes np.linspace change its formula for the
    # whole batch: C hands the batch back
    rng = np.random.default_rng(1)
    clouds = [_strip(rng, 40, 2, 2.0, 0.3, 0.5) for _ in range(5)] + [np.array([[5, 5]] * 12, np.int32)]
    rec = _Recorder(workspace.COMPILED)
    fb = _fit(clouds, detector.Params(), rec)
    _same_fits(fb, _fit(clouds, detector.Params(), None))
    assert [done for done, _ in rec.calls] == [False]


def _scene_windows():
    for img in (demo_scene().image, demo_scene((320, 240)).image):
        b = otsu.thresholded_edge_maps(prepare(img, detector.Params()).blurred)[0]
        h, w = b.shape[1:]
        boxes = np.array(window_boxes(w, h, 60, 60, 30), np.int64)
        cand_pass, cand_window = np.nonzero(np.ones((len(b), len(boxes)), bool))
        yield b, boxes, cand_pass, cand_window, (w, h)


@needs_native
def test_scene_patches_fit_as_numpy_fits_them():
    for b, boxes, cp, cw, _size in _scene_windows():
        found = detector.paper.patches.find_patches(b, boxes, cp, cw, detector.Params())
        rows = np.flatnonzero(found.kept)
        contours = [found.contour(r) for r in rows]
        _same_fits(_fit(contours, detector.Params(), workspace.COMPILED), _fit(contours, detector.Params(), None))


@needs_native
def test_bad_fit_buffers_raise_value_errors():
    f = np.zeros(4)
    with pytest.raises(ValueError):  # a patch reaching past the mid-points
        workspace.COMPILED.fit_patches(
            f,
            f,
            np.array([2], np.int64),
            np.array([4], np.int64),
            1,
            np.zeros(2),
            5,
            1.0,
            np.zeros(2),
            np.zeros(2),
            np.zeros(6),
            np.zeros(1, np.int64),
            *(np.zeros(1),) * 4,
            np.zeros(1, np.uint8),
        )
    with pytest.raises(ValueError):  # coeffs of the wrong size
        workspace.COMPILED.fit_patches(
            f,
            f,
            np.array([0], np.int64),
            np.array([4], np.int64),
            1,
            np.zeros(2),
            5,
            1.0,
            np.zeros(2),
            np.zeros(2),
            np.zeros(5),
            np.zeros(1, np.int64),
            *(np.zeros(1),) * 4,
            np.zeros(1, np.uint8),
        )


def _decide_both(b, boxes, cp, cw, params, size):
    return [decide_windows(b, boxes, cp, cw, params, size, ws=_with_lib(lib)).dec for lib in (workspace.COMPILED, None)]


def _same_decisions(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.dtype == y.dtype and np.array_equal(x, y), f.name


@needs_native
@pytest.mark.parametrize(
    "params",
    [
        detector.Params(),
        detector.Params(intersection_margin=0.0, min_crossing_angle_deg=40.0, on_curve_tolerance_px=0.7),
    ],
)
def test_decisions_match_numpy(params):
    decided = 0
    for b, boxes, cp, cw, size in _scene_windows():
        fast, slow = _decide_both(b, boxes, cp, cw, params, size)
        _same_decisions(fast, slow)
        decided += int(fast.valid.sum())
    assert decided >= 30


@needs_native
def test_a_region_of_no_width_is_decided_by_numpy():
    # a horizontal line one pixel wide fits the axis (1, 0) exactly: over a box of no width
    # its stretch has no length, and C hands the windows back to numpy
    img = np.zeros((80, 80), np.uint8)
    img[39, 5:75] = 1
    img[10:34, 30:32] = img[46:70, 44:46] = 1  # a slanting line below, cut by the other
    found = detector.paper.patches.find_patches(
        img[None], np.array([[0, 0, 80, 80]], np.int64), np.array([0]), np.array([0]), detector.Params()
    )
    rows = np.flatnonzero(found.kept)
    fb = batch_fit.fit_batch(found.points, found.start[rows], found.length[rows], detector.Params())
    assert len(rows) == 3 and fb.fitted.all() and [1.0, 0.0] in fb.axis.tolist()
    ent_patch = np.array([0, 1, 2], np.int64)
    lib, calls = workspace.COMPILED, []

    class Recorder:
        def __getattr__(self, name):
            return getattr(lib, name)

        def decide_windows(self, *args):
            calls.append(lib.decide_windows(*args))
            return calls[-1]

    for box in ([20, 20, 60, 60], [40, 20, 40, 60]):
        boxes, ent_window = np.array([box], np.int64), np.zeros(3, np.int64)
        fast = decide_batch(fb, boxes, ent_window, ent_patch, detector.Params(), (80, 80), _with_lib(Recorder()))
        slow = decide_batch(fb, boxes, ent_window, ent_patch, detector.Params(), (80, 80), _with_lib(None))
        _same_decisions(fast, slow)
    assert calls == [True, False] and fast.valid.sum() == 0 < int(
        decide_batch(
            fb, np.array([[20, 20, 60, 60]], np.int64), ent_window, ent_patch, detector.Params(), (80, 80)
        ).valid.sum()
    )


@needs_native
def test_bad_decide_buffers_raise_value_errors():
    f = lambda n: np.zeros(n)  # noqa: E731
    i = lambda *v: np.array(v, np.int64)  # noqa: E731
    good = dict(ent_window=i(0, 0), ent_patch=i(0, 1))
    for bad in (dict(ent_window=i(1, 0)), dict(ent_patch=i(0, 2)), dict(ent_window=i(0, 5))):
        args = {**good, **bad}
        with pytest.raises(ValueError):
            workspace.COMPILED.decide_windows(
                f(4),
                f(4),
                f(4),
                f(12),
                6,
                i(1, 1),
                f(2),
                f(4),
                np.ones(2, np.uint8),
                2,
                i(0, 0, 9, 9),
                f(1),
                1,
                args["ent_window"],
                args["ent_patch"],
                2,
                0.25,
                20.0,
                1.5,
                10.0,
                10.0,
                np.zeros(1, np.uint8),
                f(1),
                f(1),
                i(0),
                i(0),
                f(1),
                f(1),
                f(1),
                f(2),
            )
    with pytest.raises(ValueError):  # distances of the wrong size
        workspace.COMPILED.decide_windows(
            f(4),
            f(4),
            f(4),
            f(12),
            6,
            i(1, 1),
            f(2),
            f(4),
            np.ones(2, np.uint8),
            2,
            i(0, 0, 9, 9),
            f(1),
            1,
            i(0, 0),
            i(0, 1),
            2,
            0.25,
            20.0,
            1.5,
            10.0,
            10.0,
            np.zeros(1, np.uint8),
            f(1),
            f(1),
            i(0),
            i(0),
            f(1),
            f(1),
            f(1),
            f(3),
        )


PHOTOGRAPHS = ("img23.jpg", "img42.jpg", "img47.jpg", "img58.jpg")


@needs_native
@needs_mbest
def test_decisions_match_numpy_on_photographs():
    # every window of real photographs: ties and near misses that drawn scenes do not make.
    # These four of S3's 60 reach every line and branch of _curves.c, and every line of the
    # numpy code, that all 60 reach (gcov and a line trace): a window with fewer than two
    # curves through its point (img42), an angle that rounds to 180 degrees (img58)
    params = detector.Params(intersection_margin=0.0, min_crossing_angle_deg=40.0, on_curve_tolerance_px=0.7)
    decided = 0
    for name in PHOTOGRAPHS:
        img = cv2.imread(str(MBEST / "S3" / "images" / name))
        assert img is not None, name
        b = otsu.thresholded_edge_maps(prepare(img, params).blurred)[0]
        h, w = b.shape[1:]
        boxes = np.array(window_boxes(w, h, 64, 64, 32), np.int64)
        cp, cw = np.nonzero(np.ones((len(b), len(boxes)), bool))
        fast, slow = _decide_both(b, boxes, cp, cw, params, (w, h))
        _same_decisions(fast, slow)
        decided += int(fast.valid.sum())
    assert decided > 400  # 458
