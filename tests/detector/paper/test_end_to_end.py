"""The whole `paper` pipeline on drawn tubes whose crossings are known exactly.

`tangle_viz.scenes.draw` paints shaded tubes, the upper one casting a soft shadow on the lower one,
and returns the true crossing: position, which strand is on top and both strands' directions.
"""

import dataclasses
import functools
import math
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

import detector
from detector import Params
from detector.common.convert import as_bgr8
from detector.paper.window import window_boxes
from detector.trace import Recorder
from helpers import REPO, curved_wire, straight_wire, x_crossing
from tangle_viz.scenes import draw

POSITION_TOLERANCE_PX = 5.0
ANGLE_TOLERANCE_DEG = 12.0


def angle_error(a: float, b: float) -> float:
    """Difference of two undirected directions, 0..90 degrees."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def rot90_point(x: float, y: float, width: int) -> tuple[float, float]:
    """Where pixel (x, y) of a `width`-wide image lands after np.rot90 (a quarter turn
    counter-clockwise on screen): column y, row width - 1 - x."""
    return y, width - 1 - x


def rot90_angle(a: float) -> float:
    """A direction after np.rot90: (dx, dy) becomes (dy, -dx), i.e. 90 degrees less."""
    return (a - 90.0) % 180.0


def detect(image, params=None, trace=None, **kw):
    """These are the `paper` method's tests, whatever the default method is."""
    kw.setdefault("method", "paper")
    return detector.detect(image, params, trace, **kw)


def scene(kind: str):
    if kind == "x":
        return x_crossing()
    if kind == "x_swapped":  # the same two tubes, the other one on top
        return x_crossing(angles=(125.0, 30.0))
    if kind == "vertical_over_horizontal":
        return x_crossing(angles=(0.0, 90.0))
    if kind == "horizontal_over_vertical":
        return x_crossing(angles=(90.0, 0.0))
    if kind == "straight":
        return straight_wire(width=16.0, color=(40, 160, 220))
    if kind == "curved":
        return curved_wire()
    raise KeyError(kind)


@functools.cache
def detected(kind: str):
    return detect(scene(kind).image)


def assert_matches(tangle, truth, what=""):
    """`tangle` is within tolerance of the true crossing, with the right strand on top."""
    d = math.hypot(tangle.x - truth.x, tangle.y - truth.y)
    over_err = angle_error(tangle.over_angle_deg, truth.over_angle_deg)
    swapped_err = angle_error(tangle.over_angle_deg, truth.under_angle_deg)
    info = (
        f"{what}: tangle at ({tangle.x:.1f}, {tangle.y:.1f}) over {tangle.over_angle_deg:.1f} "
        f"under {tangle.under_angle_deg:.1f}; truth ({truth.x:.1f}, {truth.y:.1f}) over "
        f"{truth.over_angle_deg:.1f} under {truth.under_angle_deg:.1f}"
    )
    assert d <= POSITION_TOLERANCE_PX, f"{d:.1f} px off. {info}"
    assert over_err <= ANGLE_TOLERANCE_DEG, f"over angle {over_err:.1f} deg off. {info}"
    assert over_err < swapped_err, f"the strand below was taken for the one on top. {info}"
    assert 0.0 < tangle.confidence <= 1.0


# --- crossings and non-crossings ----------------------------------------------------------------


@pytest.mark.parametrize("kind", ["x", "x_swapped"])
def test_one_x_crossing_gives_one_tangle_with_the_right_strand_on_top(kind):
    sc = scene(kind)
    (truth,) = sc.crossings
    result = detected(kind)
    assert (result.width, result.height, result.method) == (640, 480, "paper")
    assert len(result.tangles) == 1, result.tangles
    assert_matches(result.tangles[0], truth, kind)
    t = result.tangles[0]
    assert len(t.passes) >= Params().min_passes and t.pass_name in t.passes
    assert 0 <= t.over_angle_deg < 180 and 0 <= t.under_angle_deg < 180


def test_the_two_orders_put_different_strands_on_top():
    a, b = detected("x").tangles[0], detected("x_swapped").tangles[0]
    # the drawings differ only in which tube is painted last: the answer must follow it
    assert angle_error(a.over_angle_deg, 125.0) < angle_error(a.over_angle_deg, 30.0)
    assert angle_error(b.over_angle_deg, 30.0) < angle_error(b.over_angle_deg, 125.0)


@pytest.mark.parametrize("kind", ["straight", "curved"])
def test_a_single_wire_gives_no_tangle(kind):
    assert scene(kind).crossings == []
    assert detected(kind).tangles == ()


def test_x_rotated_by_90_degrees_gives_the_rotated_answer():
    sc = scene("x")
    (truth,) = sc.crossings
    width = sc.image.shape[1]
    rotated = np.rot90(sc.image)  # a view with negative strides: the detector must cope
    result = detect(rotated)
    assert (result.width, result.height) == (sc.image.shape[0], sc.image.shape[1])
    assert len(result.tangles) == 1, result.tangles
    x, y = rot90_point(truth.x, truth.y, width)
    truth_r = draw.Crossing(
        x, y, truth.over, truth.under, rot90_angle(truth.over_angle_deg), rot90_angle(truth.under_angle_deg)
    )
    got = result.tangles[0]
    assert_matches(got, truth_r, "rotated")
    assert angle_error(got.under_angle_deg, truth_r.under_angle_deg) <= ANGLE_TOLERANCE_DEG
    # Not bit-for-bit the unrotated answer rotated: edge maps, thresholds and (here, 640 and 480
    # being multiples of the stride) the window grid rotate exactly (see test_compass), but each
    # contour starts at its patch's first pixel in raster order, which a rotation moves, so the
    # mid-point pairs and the votes differ by a few px.


@pytest.mark.parametrize(
    "kind",
    [
        # Known limit of the paper's method, kept visible: axis-aligned strands are each seen by
        # only the four diagonal passes, whose intersections sit on one side of the crossing, so
        # the position comes out 5.2 px off (the strand on top is right). README: "Known limits".
        pytest.param("vertical_over_horizontal", marks=pytest.mark.xfail(strict=True, reason="position 5.2 px off")),
        "horizontal_over_vertical",
    ],
)
def test_vertical_strand_crossing_a_horizontal_one(kind):
    sc = scene(kind)
    (truth,) = sc.crossings
    result = detected(kind)
    assert len(result.tangles) == 1, result.tangles
    assert_matches(result.tangles[0], truth, kind)


@pytest.mark.parametrize("colors", [("red", "#1e78c8"), ("red", "blue")], ids=["exact-hex", "named"])
def test_x_with_both_wires_selected_by_colour_gives_the_same_single_tangle(colors):
    # #1e78c8 is the drawn blue tube's own colour; "blue" is what a person would type
    sc = scene("x")
    (truth,) = sc.crossings
    result = detect(sc.image, Params(colors=colors))
    assert len(result.tangles) == 1, [(round(t.x), round(t.y)) for t in result.tangles]
    assert_matches(result.tangles[0], truth, f"colours {colors}")


def test_windows_the_colour_filter_passes_whole_are_not_decided():
    # the bench's cliff: orange wires on a salmon wood floor, which the filter lets through,
    # so that every window is full of grain edges (max_window_wire_fraction)
    from tangle_viz.evaluation.bench import clutter_scene

    img, params = clutter_scene((320, 240)), Params(colors=("orange",))
    n = len(window_boxes(320, 240, params.window_width, params.window_height, params.window_stride))
    rec = Recorder()
    result = detect(img, params, trace=rec)
    assert result.tangles == ()
    assert result.warnings[0].startswith("the wire filter passed")
    assert result.warnings[1:] == (f"{n} of {n} windows skipped: the wire filter passed them whole",)
    # the windows' patches are still found and traced, but no window is decided
    assert rec.of("patches") and not rec.of("crossing")
    # with the rule off, the grain gives decisions (and tangles) and the warning is the filter's only
    off = detect(img, params.with_updates(max_window_wire_fraction=1.0))
    assert off.tangles and off.warnings == result.warnings[:1]
    # without a filter every window is "passed whole": the rule does not apply
    assert detect(img, Params(max_window_wire_fraction=0.0)) == detect(img)


# --- input formats ---------------------------------------------------------------------------------


def test_grayscale_bgra_and_uint16_versions_give_the_same_tangles():
    img = scene("x").image
    reference = detected("x").tangles
    assert reference
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    alpha = np.random.default_rng(0).integers(0, 256, img.shape[:2], dtype=np.uint8)  # ignored
    # with no colour the detector works on the grey image, so the grey version loses nothing
    for name, version in {"gray": gray, "BGRA": np.dstack([img, alpha]), "uint16": img.astype(np.uint16) * 257}.items():
        assert detect(version).tangles == reference, name
    # the other layouts convert to exactly the same input (cheaper to check than to run)
    np.testing.assert_array_equal(as_bgr8(gray[:, :, None]), as_bgr8(gray))
    np.testing.assert_array_equal(as_bgr8(gray.astype(np.uint16) * 257), as_bgr8(gray))
    near = np.minimum(img.astype(np.int64) * 257 + 100, 65535).astype(np.uint16)
    np.testing.assert_array_equal(as_bgr8(near), img)  # 16-bit levels round to the nearest 8-bit one
    np.testing.assert_array_equal(as_bgr8(img[:, ::-1])[:, ::-1], img)
    assert as_bgr8(img[:, ::-1]).flags.c_contiguous


@pytest.mark.parametrize(
    "bad,why",
    [
        ([[0, 1], [2, 3]], "numpy array"),
        (np.zeros(100, np.uint8), "shape"),
        (np.zeros((40, 40, 2), np.uint8), "shape"),
        (np.zeros((40, 40, 5), np.uint8), "shape"),
        (np.zeros((4, 40, 40, 3), np.uint8), "shape"),
        (np.zeros((0, 40, 3), np.uint8), "empty"),
        (np.zeros((2, 40, 3), np.uint8), "thin"),
        (np.zeros((40, 40, 3), np.float32), "dtype"),
        (np.zeros((40, 40, 3), np.int32), "dtype"),
        (np.zeros((40, 40), np.int64), "dtype"),
    ],
)
def test_bad_arrays_raise_value_error(bad, why):
    with pytest.raises(ValueError, match=why):
        detect(bad)


def test_too_large_image_unknown_method_and_wrong_mask_raise_value_error():
    img = np.zeros((200, 200, 3), np.uint8)
    with pytest.raises(ValueError, match="max_megapixels|Mpx"):
        detect(img, Params(max_megapixels=0.01))
    with pytest.raises(ValueError, match="unknown method"):
        detect(img, method="nosuch")
    with pytest.raises(ValueError, match="mask"):
        detect(img, mask=np.ones((10, 10), np.uint8))


def test_external_mask_selects_the_wires():
    sc = scene("x")
    result = detect(sc.image, mask=(sc.owner >= 0).astype(np.uint8) * 255)
    (truth,) = sc.crossings
    assert len(result.tangles) == 1
    assert math.hypot(result.tangles[0].x - truth.x, result.tangles[0].y - truth.y) <= POSITION_TOLERANCE_PX
    # an empty mask leaves nothing to find
    assert detect(sc.image, mask=np.zeros(sc.image.shape[:2], bool)).tangles == ()


def test_flat_and_tiny_images_give_no_tangles():
    assert detect(np.full((120, 160, 3), 90, np.uint8)).tangles == ()
    assert detect(np.full((3, 3), 200, np.uint8)).tangles == ()
    strip = scene("x").image[225:255]  # lower than one window: one clipped row of windows
    assert detect(strip).width == 640


# --- no rerun, and the trace --------------------------------------------------------------------------


def test_detector_never_imports_rerun(tmp_path):
    np.save(tmp_path / "x.npy", scene("x").image)
    code = (
        "import sys, numpy as np, detector\n"
        "from detector.trace import Recorder\n"
        f"img = np.load({str(tmp_path / 'x.npy')!r})\n"
        "r = detector.detect(img, method='paper')\n"
        "detector.detect(img[200:280, 280:360], trace=Recorder())\n"
        "assert r.tangles, 'nothing found'\n"
        "bad = sorted(m for m in sys.modules if m == 'rerun' or m.startswith(('rerun.', 'rerun_')))\n"
        "assert not bad, bad\n"
        "print('ok')\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def _documented_events() -> list[str]:
    """The `paper` method's events: the list before another method's section begins."""
    doc = (REPO / "detector" / "trace.py").read_text().split("\nMethod `")[0]
    return re.findall(r"^- `(\w+)`", doc, flags=re.M)


def test_trace_sees_every_event_and_changes_nothing():
    img = scene("x").image
    rec = Recorder()
    with_trace = detect(img, trace=rec)
    assert with_trace == detected("x")  # same tangles, warnings, size: tracing changes nothing
    kinds = [e for e, _ in rec.events]
    documented = _documented_events()
    assert len(documented) >= 9
    assert set(kinds) == set(documented)
    # in the documented order, once per image / per pass / per window position
    assert kinds[0] == "input" and kinds[-1] == "tangles"
    first = {k: kinds.index(k) for k in documented}
    assert [first[k] for k in documented[:5]] == sorted(first[k] for k in documented[:5])
    n_windows = len(window_boxes(640, 480, Params().window_width, Params().window_height, Params().window_stride))
    assert kinds.count("pass_begin") == kinds.count("edges") == 8
    assert kinds.count("window") == 8 * n_windows
    # the traced tangles are the paper's, before the strands' tracing names their strands
    assert rec.of("tangles")[0]["tangles"] == tuple(
        dataclasses.replace(t, over_strand=None, under_strand=None) for t in with_trace.tangles
    )
    edges = rec.of("edges")
    assert [e["direction"] for e in edges] == list(detector.paper.method.DIRECTIONS)
    assert all(e["binary"].shape == img.shape[:2] and e["binary"].dtype == bool for e in edges)
    # every decision that made the final tangle was traced
    t = with_trace.tangles[0]
    decisions = [(c["pass_index"], c["window_index"]) for c in rec.of("crossing")]
    assert (detector.paper.method.DIRECTIONS.index(t.pass_name), t.window) in decisions
