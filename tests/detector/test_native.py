"""The C pixel loops (`detector/_native.c`) give what the numpy code they replace gives, bit for
bit: each kernel on random and drawn inputs, and both methods end to end, C against numpy."""

from __future__ import annotations

import functools
import os
import shutil

import cv2
import numpy as np
import pytest

import detector
from detector import workspace
from detector.common import color, otsu
from detector.common.preprocess import prepare
from detector.paper import patches
from detector.strands import mask as strands_mask
from detector.strands import skeleton as strands_skeleton
from helpers import demo_scene, x_crossing
from tangle_viz.scenes import synth

needs_native = pytest.mark.skipif(workspace.COMPILED is None, reason="detector._native not built")


def test_native_is_built_where_a_compiler_is():
    """Without the C code the detector still works, but slower (README: Speed): a silent failed
    build must not pass for a fast one."""
    if os.environ.get("TANGLE_VIZ_NO_NATIVE", "") not in ("", "0"):
        pytest.skip("switched off by TANGLE_VIZ_NO_NATIVE")
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler: the optional build is skipped")
    assert not workspace.STALE, "detector/_native.c is newer than its build: reinstall (pip install -e .) to see why"
    assert workspace.COMPILED is not None, "detector._native was not built: reinstall (pip install -e .)"


@pytest.fixture
def numpy_only(monkeypatch):
    """Run the block with the numpy code paths."""

    def off():
        monkeypatch.setattr(workspace.DEFAULT, "lib", None)

    return off


@functools.cache
def _scenes() -> tuple[np.ndarray, ...]:
    """The demo scene, the x crossing and six synthetic photos, drawn once for the file (nine
    tests use them); read-only, as helpers' scenes are."""
    photos = [synth.make_image(np.random.default_rng([11, i]), (320, 240), True)[0] for i in range(6)]
    for img in photos:
        img.flags.writeable = False
    return (demo_scene().image, x_crossing().image, *photos)


def _random_masks(rng, n):
    for _ in range(n):
        h, w = (int(v) for v in rng.integers(3, 70, 2))
        m = rng.random((h, w)) < rng.uniform(0.2, 0.95)
        if rng.random() < 0.5:  # blobs rather than noise: thick parts for the thinning to work on
            m = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 2.0) > 0.5
        yield m


@needs_native
def test_thinning_matches_numpy():
    rng = np.random.default_rng(5)
    masks = list(_random_masks(rng, 150))
    masks += [strands_mask.strand_mask(img, detector.Params()).mask for img in _scenes()]
    masks += [np.zeros((5, 5), bool), np.ones((9, 4), bool)]
    for m in masks:
        thin = strands_skeleton.zhang_suen(m)
        assert np.array_equal(thin, strands_skeleton.zhang_suen_numpy(m))
        assert np.array_equal(strands_skeleton.remove_staircases(thin), strands_skeleton.remove_staircases_numpy(thin))
        assert np.array_equal(strands_skeleton.remove_staircases(m), strands_skeleton.remove_staircases_numpy(m))
    # the tests above must have thinned something
    assert sum(int(m.sum() - strands_skeleton.zhang_suen(m).sum()) for m in masks) > 1000


@needs_native
def test_thresholded_edge_maps_match_numpy(numpy_only):
    rng = np.random.default_rng(9)
    grays = [prepare(img, detector.Params()).blurred for img in _scenes()]
    grays += [rng.integers(0, 256, tuple(int(v) for v in rng.integers(3, 50, 2)), dtype=np.uint8) for _ in range(60)]
    grays += [np.full((6, 7), 40, np.uint8)]  # flat: no edges in any pass
    runs = []
    for g in grays:
        h, w = g.shape
        boxes = [
            (int(rng.integers(0, w)), int(rng.integers(0, h)), int(rng.integers(0, w + 4)), int(rng.integers(0, h + 4)))
            for _ in range(3)
        ]
        runs.append(
            (g, boxes, otsu.edge_histograms(g), otsu.thresholded_edge_maps(g), otsu.thresholded_edge_maps(g, boxes))
        )
    numpy_only()
    for g, boxes, hists, whole, in_boxes in runs:
        assert np.array_equal(hists, otsu.edge_histograms(g))
        for got, want in ((whole, otsu.thresholded_edge_maps(g)), (in_boxes, otsu.thresholded_edge_maps(g, boxes))):
            assert got[1] == want[1]
            assert np.array_equal(got[0], want[0])
    assert sum(int(r[3][0].sum()) for r in runs) > 10000  # edges were found


@needs_native
def test_window_component_bounds_match_numpy(monkeypatch):
    """The Euler sums of the windows (`patches.component_bound`): the C rows of the quads'
    summed-area tables against OpenCV's whole tables, on random edge images of any density,
    0/1 and other levels (the quad codes saturate as cv2.add does), and the drawn scenes'."""
    from detector.paper.window import window_boxes

    rng = np.random.default_rng(13)
    cases = []
    for i in range(120):
        h, w = (int(v) for v in rng.integers(4, 120, 2))
        b = (rng.random((int(rng.integers(1, 9)), h, w)) < rng.uniform(0.01, 0.8)).astype(np.uint8)
        if i % 5 == 0:
            b *= np.uint8(rng.choice([3, 200, 255]))
        size = (int(rng.integers(2, w + 1)), int(rng.integers(2, h + 1)))
        cases.append((b, np.array(window_boxes(w, h, *size, int(rng.integers(1, 16))), np.int64)))
    for img in _scenes():
        b = otsu.thresholded_edge_maps(prepare(img, detector.Params()).blurred)[0]
        h, w = b.shape[1:]
        cases.append((b, np.array(window_boxes(w, h, 64, 64, 32), np.int64)))
    lib = workspace.DEFAULT.lib
    for b, boxes in cases:
        holes = [patches.pass_components(x.copy(), 1).holes for x in b]
        fast = patches.component_bound(b, boxes, holes)
        monkeypatch.setattr(workspace.DEFAULT, "lib", None)
        assert np.array_equal(fast, patches.component_bound(b, boxes, holes))
        monkeypatch.setattr(workspace.DEFAULT, "lib", lib)
    assert max(int(patches.component_bound(b, x, [np.zeros((0, 4), np.int64)] * len(b)).max()) for b, x in cases) > 5


@needs_native
def test_lab_tables_hold_what_converting_every_pixel_gives():
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (200, 200, 3), dtype=np.uint8)  # too many colours for a table
    images = [noise, np.full((7, 9, 3), 77, np.uint8)] + list(_scenes())
    images += [strands_mask.background(img) for img in _scenes()]  # smooth: a few hundred colours
    for img in images:
        index, table = color.lab_table(img)
        if not len(index):  # every pixel its own row
            index = np.arange(img.shape[0] * img.shape[1])
        assert np.array_equal(table[index].reshape(img.shape), cv2.cvtColor(img, cv2.COLOR_BGR2LAB))
    assert len(color.lab_table(demo_scene().image)[1]) < 10000  # converted by colour
    assert len(color.lab_table(noise)[0]) == 0  # converted whole


@needs_native
def test_foreground_distance_matches_numpy():
    rng = np.random.default_rng(2)
    pairs = [
        (rng.integers(0, 256, (31, 45, 3), dtype=np.uint8), rng.integers(0, 256, (31, 45, 3), dtype=np.uint8))
        for _ in range(20)
    ]
    for a, b in pairs:
        (ia, la), (ib, lb) = color.lab_table(a), color.lab_table(b)
        got = np.empty(a.shape[:2], np.float32)
        workspace.COMPILED.foreground_distance_indexed(ia, la, len(la), ib, lb, len(lb), got.size, got)
        want = strands_mask._distance_numpy(cv2.cvtColor(a, cv2.COLOR_BGR2LAB), cv2.cvtColor(b, cv2.COLOR_BGR2LAB))
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    # as the mask stage calls it: the image by its table, its background estimate (Lab) whole
    for img in _scenes():
        (ia, la), floor = color.lab_table(img), strands_mask.background(img)
        n = floor.shape[0] * floor.shape[1]
        got = np.empty(img.shape[:2], np.float32)
        whole = np.zeros(0, np.uint16)  # no index: a row per pixel
        workspace.COMPILED.foreground_distance_indexed(ia, la, len(la), whole, floor.reshape(n, 3), n, n, got)
        want = strands_mask._distance_numpy(cv2.cvtColor(img, cv2.COLOR_BGR2LAB), floor)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


@needs_native
def test_foreground_score_gives_what_the_numpy_code_gives():
    for img in _scenes():
        fast = strands_mask.foreground_score(img)
        assert np.array_equal(fast, strands_mask.foreground_score(img, ws=workspace.Workspace(native=False)))
        assert fast.max() > 3 * np.median(fast)  # the wires stand out


@needs_native
def test_colour_filter_on_distinct_colours_is_the_whole_images(numpy_only):
    """color_mask's hue test run on each distinct colour and looked up per pixel gives what it
    gives on every pixel (also where the image has too many colours for a table)."""
    from detector.common.color import color_mask

    rng = np.random.default_rng(9)
    images = list(_scenes()) + [
        rng.integers(0, 256, (120, 160, 3), dtype=np.uint8),  # more colours than a table
        (rng.integers(0, 8, (50, 70, 3)) * 32).astype(np.uint8),
    ]
    specs = [("red",), ("orange", "gray"), ("#1e78c8", "white", "black"), ("yellow", "green", "brown")]
    params = [detector.Params(hue_tolerance_deg=t, min_chroma=c) for t, c in ((25.0, 18.0), (40.0, 8.0))]
    cases = [(img, c, p) for img in images for c in specs for p in params]
    by_table = [color_mask(img, c, p) for img, c, p in cases]
    numpy_only()
    for (img, c, p), got in zip(cases, by_table):
        assert np.array_equal(got, color_mask(img, c, p)), c
    assert sum(int(m.sum()) for m in by_table) > 10000


@needs_native
@pytest.mark.parametrize("method", ["strands", "paper"])
def test_both_methods_find_the_same_tangles_with_and_without_c(method):
    numpy = detector.Workspace(native=False)
    assert numpy.lib is None and detector.Workspace().lib is workspace.COMPILED
    found = 0
    for i, img in enumerate(_scenes()):
        params = detector.Params(colors=("red", "blue", "yellow", "green") if method == "paper" and i % 2 else ())
        with_c = detector.detect(img, params, method=method)
        without = detector.detect(img, params, method=method, workspace=numpy)
        assert with_c.tangles == without.tangles
        assert with_c.warnings == without.warnings
        found += len(with_c.tangles)
    assert found >= 4


@needs_native
def test_bad_buffers_raise_value_errors():
    img = np.zeros((5, 6), np.uint8)
    with pytest.raises(ValueError):
        workspace.COMPILED.zhang_suen(img, 6, 6, bytes(256), bytes(256), 10)
    with pytest.raises(ValueError):
        workspace.COMPILED.remove_staircases(img, 5, 6, bytes(255))
    with pytest.raises(ValueError):
        workspace.COMPILED.compass_binaries(
            img, 5, 6, otsu._MASKS_C, np.ones(8, np.int32), np.zeros((8, 5, 6), np.uint8), 0, 0, 7, 5
        )
    table, out = np.zeros((2, 3), np.uint8), np.zeros(4, np.float32)
    with pytest.raises(ValueError):  # an index beyond its table
        workspace.COMPILED.foreground_distance_indexed(
            np.array([0, 1, 2, 0], np.uint16), table, 2, np.zeros(4, np.uint16), table, 2, 4, out
        )
    with pytest.raises(ValueError):
        workspace.COMPILED.colour_index(
            np.zeros((2, 2, 3), np.uint8), 4, np.zeros(3, np.uint16), np.zeros((4, 3), np.uint8), 4
        )
    sat = np.zeros((1, 2, 6), np.int32)
    for rows in ([3, 1], [0, 5]):  # not increasing; beyond the image
        with pytest.raises(ValueError):
            workspace.COMPILED.quad_sum_rows(img, 1, 5, 6, bytes(256), np.array(rows, np.int64), 2, sat)
    with pytest.raises(ValueError):  # out too small
        workspace.COMPILED.quad_sum_rows(img, 1, 5, 6, bytes(256), np.array([0, 1, 2], np.int64), 3, sat)


@needs_native
def test_compass_kernels_take_any_masks():
    """The C code has a faster sum for Robinson's masks; other masks take the general one."""
    rng = np.random.default_rng(6)
    gray = rng.integers(0, 256, (23, 31), dtype=np.uint8)
    others = np.stack([rng.permutation([1, 1, 2, 0, -1, -1, -2, 0, 0]).reshape(3, 3) for _ in range(4)])
    for masks in (otsu._MASKS_C, others.astype(np.int32)):
        masks = np.ascontiguousarray(masks)
        hists = np.zeros((8, 256), np.int64)
        workspace.COMPILED.compass_histograms(gray, 23, 31, masks, hists)
        want = np.zeros((8, 256), np.int64)
        for d in range(4):
            r = cv2.filter2D(gray, cv2.CV_32F, masks[d].astype(np.float32), borderType=cv2.BORDER_REPLICATE)
            for k, v in ((d, r), (d + 4, -r)):
                levels = (np.maximum(v, 0) // 4).astype(np.int64).ravel()
                want[k] = np.bincount(levels[levels > 0], minlength=256)[:256]
        assert np.array_equal(hists, want)
    with pytest.raises(ValueError):  # levels beyond 255
        workspace.COMPILED.compass_histograms(gray, 23, 31, np.full((4, 3, 3), 1, np.int32), hists)


class _Spy:
    """The compiled module, recording which kernels were called through it."""

    def __init__(self, lib):
        self._lib, self.called = lib, set()

    def __getattr__(self, name):
        self.called.add(name)
        return getattr(self._lib, name)


STRANDS_KERNELS = {"zhang_suen", "remove_staircases", "colour_index", "foreground_distance_indexed"}
# the paper's Section VI in a window at each crossing: its compass edge maps and decisions
PARMAR_KERNELS = {"compass_histograms", "compass_binaries", "fit_patches", "decide_windows"}


@needs_native
@pytest.mark.parametrize(
    "method, updates, kernels",
    [
        ("strands", {}, STRANDS_KERNELS),  # the Parmar cue not asked: no compass edge maps made
        ("strands", {"strands_parmar_weight": 1.0}, STRANDS_KERNELS | PARMAR_KERNELS),
        (
            "paper",
            {"colors": ("red", "blue")},
            # the strands' tracing its tangles are attached to: the wire mask and skeleton
            PARMAR_KERNELS | {"quad_sum_rows"} | STRANDS_KERNELS,
        ),
    ],
)
def test_every_kernel_is_called_through_the_callers_workspace(method, updates, kernels, monkeypatch):
    """The workspace a caller passes reaches every stage: each kernel the method uses is called
    through it, and none through the default workspace (which would ignore `native=False`)."""
    monkeypatch.setattr(workspace.DEFAULT, "lib", _Spy(workspace.COMPILED))
    ws = detector.Workspace()
    ws.lib = _Spy(workspace.COMPILED)
    result = detector.detect(demo_scene().image, detector.Params(**updates), method=method, workspace=ws)
    assert result.tangles
    assert ws.lib.called == kernels
    assert workspace.DEFAULT.lib.called == set()
