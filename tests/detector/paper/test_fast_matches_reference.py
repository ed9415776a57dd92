"""The fast `paper` implementation finds what the straightforward one finds, tangle for tangle.

`paper_oracle` does the paper's steps window by window (crop, label, trace with
`contour.trace_boundary`, fit, decide, merge). `detector.paper.method` skips windows without labelling
them, traces all windows in one call and fits and decides in batches. The speed work must not
change a result: same tangles at the same positions (within 1e-6 px, i.e. rounding), the same
strand on top, the same passes; and the same window-by-window trace.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

import paper_oracle as reference
from detector import Params
from detector.common.compass import DIRECTIONS, edge_maps
from detector.common.otsu import otsu_binaries, threshold
from detector.paper import batch_decide
from detector.paper import method as paper
from detector.paper.batch_fit import fit_batch
from detector.paper.fit import make_patch
from detector.paper.patches import _large, _pixels, component_bound, count_inside, find_patches, pass_components
from detector.paper.window import window_boxes
from detector.trace import Recorder
from helpers import demo_scene, x_crossing
from tangle_viz.scenes import draw, synth

TOL_PX = 1e-6
TOL_DEG = 1e-6
SYNTH_SEED = 7
# 320x240 photos of seed 7: wood (JPEG) and grass. With the other cases they reach every line
# and branch of the C code and every Python line, of detector/ and the oracle, that eight photos
# (also cloth, concrete, gradient, tiles: seeds 0, 2, 4, 6, 9, 15) reached (gcov, a line trace)
SYNTH = (3, 7)


def clutter_image(size=(256, 192), seed=3, floor_share=1.0):  # see also tangle_viz.evaluation.bench.clutter_scene
    """An orange wire crossing another on a floor of about the same colour, with wood grain:
    the colour filter passes most of the image and the edge maps fill it. With `floor_share`
    < 1, only that share of the floor (from the left) is salmon, the rest dark grey grain."""
    rng = np.random.default_rng(seed)
    grain = synth.make_background(rng, "wood", size)
    lum = cv2.cvtColor(grain.astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(np.float32)
    lum = (lum - lum.mean()) / max(float(lum.std()), 1e-3)
    floor = np.array([105, 140, 235], np.float32) * (1 + 0.35 * lum[..., None])
    w, h = size
    dark = floor[:, int(floor_share * w) :]
    dark[:] = 0.3 * dark.mean(axis=2, keepdims=True)
    strands = [
        draw.Strand(draw.line((w / 2, h / 2), 30, 0.9 * w), 14, (30, 130, 240)),
        draw.Strand(draw.line((w / 2, h / 2), 120, 0.9 * h), 12, (40, 120, 230)),
    ]
    return draw.render(strands, size, np.clip(floor, 0, 255)).image


@functools.cache
def case(name: str):
    """(image, params) of a named test image."""
    if name == "demo":
        return demo_scene().image, Params()
    if name == "x":
        return x_crossing().image, Params()
    if name == "clutter":  # the filter passes every window whole: none is decided
        return clutter_image(), Params(colors=("orange",))
    if name == "clutter-half":  # ... some windows whole, the others decided
        return clutter_image(floor_share=0.4), Params(colors=("orange",))
    if name == "clutter-all":  # every window decided, though the filter passes them whole
        return clutter_image(), Params(colors=("orange",), max_window_wire_fraction=1.0)
    i = int(name.removeprefix("synth"))
    image, _, truth = synth.make_image(np.random.default_rng([SYNTH_SEED, i]), (320, 240), True)
    return image, Params(colors=tuple(s["color"] for s in truth["strands"]))


CASES = ["demo", "x", "clutter", "clutter-half", "clutter-all"] + [f"synth{i}" for i in SYNTH]


@functools.cache
def traced(name: str):
    """(fast result, reference result, fast trace, reference trace)."""
    image, params = case(name)
    fast_rec, slow_rec = Recorder(), Recorder()
    return paper.detect(image, params, fast_rec), reference.detect(image, params, slow_rec), fast_rec, slow_rec


def results(name: str):
    return traced(name)[:2]


def angle_diff(a: float, b: float) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def assert_same_tangles(fast, slow):
    assert (fast.width, fast.height, fast.method, fast.warnings) == (
        slow.width,
        slow.height,
        slow.method,
        slow.warnings,
    )
    assert len(fast.tangles) == len(slow.tangles), (fast.tangles, slow.tangles)
    for k, (a, b) in enumerate(zip(fast.tangles, slow.tangles)):
        where = f"tangle {k}: fast {a} / reference {b}"
        assert abs(a.x - b.x) <= TOL_PX and abs(a.y - b.y) <= TOL_PX, where
        assert angle_diff(a.over_angle_deg, b.over_angle_deg) <= TOL_DEG, where  # same strand on top
        assert angle_diff(a.under_angle_deg, b.under_angle_deg) <= TOL_DEG, where
        assert a.passes == b.passes and a.votes == b.votes, where
        # the reported window is the most confident decision's: two windows that see the same
        # crossing through the same patches can tie to the last bit in one implementation and
        # differ by rounding in the other, so only its confidence and angles must agree
        assert abs(a.confidence - b.confidence) <= 1e-9, where


@pytest.mark.parametrize("name", CASES)
def test_fast_path_finds_the_reference_tangles(name):
    fast, slow = results(name)
    assert_same_tangles(fast, slow)


def test_the_cases_are_not_trivial():
    # the comparison means something only if there is something to compare
    found = {name: len(results(name)[1].tangles) for name in CASES}
    assert sum(found.values()) >= 2 * len(CASES), found
    assert results("clutter")[1].warnings, "the clutter image should pass the colour filter almost everywhere"
    # the rule on windows the filter passes whole is compared where it skips some windows only
    (skipped,) = [w.split()[:3] for w in results("clutter-half")[1].warnings if "windows skipped" in w]
    assert 0 < int(skipped[0]) < int(skipped[2]), skipped
    assert found["clutter-half"] and found["clutter-all"]


@pytest.mark.parametrize("name", ["synth7", "clutter-half"])
def test_trace_reports_the_reference_windows_patches_and_decisions(name):
    image, params = case(name)
    fast, slow, fast_rec, slow_rec = traced(name)
    assert fast == paper.detect(image, params)  # tracing changes nothing
    assert_same_tangles(fast, slow)
    assert [e for e, _ in fast_rec.events] == [e for e, _ in slow_rec.events]
    for kind in ("window", "pass_begin"):
        assert [{k: v for k, v in d.items() if k != "mask"} for d in fast_rec.of(kind)] == [
            {k: v for k, v in d.items() if k != "mask"} for d in slow_rec.of(kind)
        ]
    for fe, se in zip(fast_rec.of("edges"), slow_rec.of("edges")):
        np.testing.assert_array_equal(fe["edge_map"], se["edge_map"])
        np.testing.assert_array_equal(fe["binary"], se["binary"])
        assert fe["threshold"] == se["threshold"]
    fast_patches, slow_patches = fast_rec.of("patches"), slow_rec.of("patches")
    assert len(fast_patches) == len(slow_patches) > 0
    for fp, sp in zip(fast_patches, slow_patches):
        assert (fp["pass_index"], fp["window_index"]) == (sp["pass_index"], sp["window_index"])
        for a, b in zip(fp["patches"], sp["patches"], strict=True):
            assert a.pixels == b.pixels
            np.testing.assert_array_equal(a.contour, b.contour)  # same start, same order
            np.testing.assert_array_equal(a.midpoints, b.midpoints)
            assert (a.curve is None) == (b.curve is None)
            if a.curve is not None:
                assert a.curve.degree == b.curve.degree
                u = np.linspace(b.curve.u_min, b.curve.u_max, 9)
                pts = b.curve.points(u)
                mine = a.curve.points([a.curve.project(p) for p in pts])
                np.testing.assert_allclose(mine, pts, atol=1e-7)
    fast_dec, slow_dec = fast_rec.of("crossing"), slow_rec.of("crossing")
    assert len(fast_dec) == len(slow_dec) > 0
    for fd, sd in zip(fast_dec, slow_dec):
        a, b = fd["decision"], sd["decision"]
        assert (fd["pass_index"], fd["window_index"], a.over, a.under) == (
            sd["pass_index"],
            sd["window_index"],
            b.over,
            b.under,
        )
        assert abs(a.x - b.x) <= TOL_PX and abs(a.y - b.y) <= TOL_PX
        np.testing.assert_allclose(a.distances, b.distances, atol=1e-6)


# --- the shortcuts, one by one -------------------------------------------------------------------


def _binaries(image, params):
    from detector.common.preprocess import prepare

    maps = edge_maps(prepare(image, params).blurred)
    return np.stack([threshold(maps[d])[1] for d in DIRECTIONS]).view(np.uint8), maps


def test_otsu_binaries_equal_otsu_of_each_map():
    image, params = case("clutter")
    binaries, maps = _binaries(image, params)
    fast, thresholds = otsu_binaries(maps)
    np.testing.assert_array_equal(fast, binaries)
    assert thresholds == [threshold(maps[d])[0] for d in DIRECTIONS]


def test_pixel_counts_from_borders_equal_labelled_areas():
    rng = np.random.default_rng(0)
    for _ in range(200):
        m = (rng.random(tuple(rng.integers(2, 40, 2))) < rng.uniform(0.1, 0.9)).astype(np.uint8)
        if rng.random() < 0.5:  # rings, with holes and islands
            m = cv2.dilate(m, np.ones((2, 2), np.uint8)) ^ cv2.erode(m, np.ones((3, 3), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if not contours:
            continue
        length = np.array([len(c) for c in contours])
        head = np.concatenate([[0], np.cumsum(length)[:-1]])
        pts = np.concatenate(contours).reshape(-1, 2)
        area = _pixels(pts, head, length, hierarchy[0][:, 3])
        for k in np.flatnonzero(hierarchy[0][:, 3] < 0):
            x, y = pts[head[k]]
            assert area[k] == stats[labels[y, x], cv2.CC_STAT_AREA]


def test_large_borders_are_those_with_enough_pixels():
    # `_large` counts pixels only for short borders; it must agree with counting them all
    rng = np.random.default_rng(1)
    for i in range(300):
        m = (rng.random(tuple(rng.integers(2, 60, 2))) < rng.uniform(0.05, 0.95)).astype(np.uint8)
        if i % 3 == 0:  # rings, with holes and islands
            m = cv2.dilate(m, np.ones((2, 2), np.uint8)) ^ cv2.erode(m, np.ones((3, 3), np.uint8))
        if i % 3 == 1:  # diagonal chains: borders passing pixels several times
            m &= (np.add.outer(np.arange(m.shape[0]), np.arange(m.shape[1])) % 2).astype(np.uint8)
        contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if not contours:
            continue
        parent = hierarchy[0][:, 3]
        length = np.array([len(c) for c in contours])
        head = np.concatenate([[0], np.cumsum(length)[:-1]])
        pts = np.concatenate(contours).reshape(-1, 2)
        area = _pixels(pts, head, length, parent)
        for min_pixels in (1, 4, 12, 40):
            np.testing.assert_array_equal(
                _large(pts, head, length, parent, min_pixels), (parent < 0) & (area >= min_pixels)
            )


def _random_fits(rng, n):
    """FitBatch of n curves fitted to noisy polynomial arcs around (100, 100), some nearly parallel."""
    contours = []
    for k in range(n):
        angle = rng.choice([rng.uniform(0, np.pi), 0.3 + rng.normal(0, 0.01)])
        a, b = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
        t = np.linspace(-1, 1, int(rng.integers(8, 80)))
        bend = rng.normal(0, [2, 1, 3, 2])
        offset = rng.normal(0, 1) * (t[:, None] * 0 + b)
        line = 100 + rng.normal(0, 15, 2) + (rng.uniform(5, 40) * t)[:, None] * a
        line = line + ((bend[0] * t**2 + bend[1] * t**3 + bend[2] * t**4 * (k % 2))[:, None] * b) + offset
        contours.append(np.round(np.concatenate([line, line[::-1][1:]]) + rng.normal(0, 0.4, (2 * len(t) - 1, 2))))
    length = np.array([len(c) for c in contours])
    return fit_batch(np.concatenate(contours).astype(np.int32), np.cumsum(length) - length, length, Params())


def test_batch_intersections_and_on_curve_test_skip_nothing():
    # the cuts of batch_decide (segment blocks, samples near the point) against all segment
    # pairs and all samples, with the same sampled points
    rng = np.random.default_rng(2)
    fb = _random_fits(rng, 60)
    slots = np.flatnonzero(fb.fitted)
    corner = rng.integers(40, 120, (len(slots), 2))
    region = batch_decide._regions(np.concatenate([corner, corner + 64], axis=1), 0.25)
    u, xs, ys = batch_decide._sample(fb, slots, region, batch_decide._SAMPLES)
    pa, pb = rng.integers(0, len(slots), 3000), rng.integers(0, len(slots), 3000)
    pair, hx, hy, order = batch_decide._pair_hits(fb, slots, u, xs, ys, pa, pb, region[pa])
    within = (order - pair * (batch_decide._SAMPLES - 1) ** 2).tolist()  # (i, j) order within the pair
    found = sorted(zip(pair.tolist(), within, hx.tolist(), hy.tolist()))
    expected = []
    for k, (i, j) in enumerate(zip(pa.tolist(), pb.tolist())):  # intersect.intersect's loops, unpruned
        p, q = np.stack([xs[i], ys[i]], 1), np.stack([xs[j], ys[j]], 1)
        r, s = p[1:] - p[:-1], q[1:] - q[:-1]
        denom = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
        qp = q[:-1][None] - p[:-1][:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / denom
            w = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / denom
        x0, y0, x1, y1 = region[i]
        for a, b in zip(*np.nonzero((denom != 0) & (t >= 0) & (t < 1) & (w >= 0) & (w < 1))):
            x, y = p[a] + t[a, b] * r[a]
            if x0 <= x <= x1 and y0 <= y <= y1:
                expected.append((k, int(a) * (len(p) - 1) + int(b), float(x), float(y)))
    assert len(expected) > 500
    assert found == sorted(expected)
    # on-curve: points at about the tolerance from each curve's samples
    n = batch_decide._ON_CURVE_SAMPLES
    pick = rng.integers(0, len(slots), 4000)
    u, xs, ys = batch_decide._sample(fb, slots[pick], region[pick], n)
    at = rng.integers(0, n, len(pick))
    angle = rng.uniform(0, 2 * np.pi, len(pick))
    gap = rng.uniform(2.9, 3.1, len(pick))
    x = xs[np.arange(len(pick)), at] + gap * np.cos(angle)
    y = ys[np.arange(len(pick)), at] + gap * np.sin(angle)
    near = batch_decide._on_curve(fb, slots[pick], region[pick], x, y, 3.0)
    np.testing.assert_array_equal(near, np.hypot(xs - x[:, None], ys - y[:, None]).min(axis=1) <= 3.0)
    assert 0 < near.sum() < len(near)


def test_component_bound_never_undercounts_and_specks_change_no_patch():
    image, params = case("clutter")
    binaries, _ = _binaries(image, params)
    h, w = binaries.shape[1:]
    boxes = np.array(window_boxes(w, h, params.window_width, params.window_height, params.window_stride))
    comps = [pass_components(b, params.min_patch_pixels) for b in binaries]
    clean = np.stack([c.binary for c in comps])
    bound = component_bound(clean, boxes, [c.holes for c in comps])
    whole = count_inside(boxes, [c.big for c in comps], margin=1)
    cand_pass, cand_window = np.nonzero(np.ones_like(bound, bool))
    found = find_patches(clean, boxes, cand_pass, cand_window, params)
    kept = np.bincount(found.cand[found.kept], minlength=len(cand_pass)).reshape(bound.shape)
    for p in range(len(DIRECTIONS)):
        for wi, (x0, y0, x1, y1) in enumerate(boxes):
            n_all = cv2.connectedComponents(np.ascontiguousarray(clean[p, y0:y1, x0:x1]), connectivity=8)[0] - 1
            assert bound[p, wi] >= n_all
            patches = reference.patches_in_window(binaries[p].view(bool), (x0, y0, x1, y1), params)
            assert kept[p, wi] == len(patches)  # erasing the specks lost no patch
            assert whole[p, wi] <= len(patches)  # a component inside a window is one of its patches
    assert (bound >= 2).sum() < bound.size  # and it does reject windows


def test_batch_fit_equals_make_patch():
    image, params = case("clutter")
    rec = traced("clutter")[3]  # the reference's run on it
    contours = [p.contour for d in rec.of("patches") for p in d["patches"]][:800]
    assert len(contours) > 300
    length = np.array([len(c) for c in contours])
    start = np.concatenate([[0], np.cumsum(length)[:-1]])
    fb = fit_batch(np.concatenate(contours), start, length, params)
    for i, contour in enumerate(contours):
        slow = make_patch(contour, 0, params)
        fast = fb.patch(i, 0, contour)
        np.testing.assert_array_equal(fast.midpoints, slow.midpoints)
        np.testing.assert_allclose(fast.mean, slow.mean, atol=1e-9)
        assert (fast.curve is None) == (slow.curve is None)
        if slow.curve is None:
            continue
        assert fast.curve.degree == slow.curve.degree, i
        u = np.linspace(slow.curve.u_min - 30, slow.curve.u_max + 30, 7)  # extrapolated, as decide does
        pts = slow.curve.points(u)
        mine = fast.curve.points([fast.curve.project(p) for p in pts])
        np.testing.assert_allclose(mine, pts, atol=1e-7)
