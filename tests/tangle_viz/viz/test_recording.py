"""The visual debugger: a recording holds every stage, and what it shows is what the JSON says."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import detector
from detector.common.compass import DIRECTIONS
from helpers import rrd_verify
from tangle_viz.viz.rrdio import has_blueprint, read_entities
from tangle_viz.viz.stream import write_recording


@pytest.fixture(scope="module")
def x_recording(tmp_path_factory, x_crossing):
    scene = x_crossing()
    path = tmp_path_factory.mktemp("rec") / "x.rrd"
    result = write_recording(path, scene.image, detector.Params(), method="paper")
    return path, result, read_entities(path), scene


def test_rrd_verify_passes(x_recording):
    path = x_recording[0]
    out = rrd_verify(path)
    assert out.returncode == 0, out.stderr


def test_no_temporary_file_left(x_recording):
    path = x_recording[0]
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_every_stage_is_logged(x_recording):
    _, _, ents, _ = x_recording
    for e in (
        "/input/image",
        "/input/filtered",
        "/input/mask",
        "/input/blurred",
        "/params",
        "/decisions",
        "/tangles/crosshair",
        "/tangles/over",
        "/tangles/under",
    ):
        assert e in ents, e
    for d in DIRECTIONS:
        for part in (
            "edges",
            "binary",
            "window/box",
            "window/patches/contours",
            "window/patches/midpoints",
            "window/patches/means",
            "window/patches/curves",
        ):
            assert f"/passes/{d}/{part}" in ents, (d, part)
        assert f"/plots/threshold/{d}" in ents
    # a crossing was decided in several passes, each with its crosshair and decision text
    decided = [d for d in DIRECTIONS if f"/passes/{d}/window/crossing/crosshair" in ents]
    assert len(decided) >= 3
    assert any(k.startswith("/plots/confidence/") for k in ents)


def test_every_window_moves_the_box(x_recording):
    """Scrubbing shows the raster scan: one box per window position, empty windows too."""
    _, _, ents, scene = x_recording
    h, w = scene.image.shape[:2]
    from detector.paper.window import window_boxes

    p = detector.Params()
    n = len(window_boxes(w, h, p.window_width, p.window_height, p.window_stride))
    for d in DIRECTIONS:
        rows = ents[f"/passes/{d}/window/box"]
        assert len(rows) == n
        assert [r["window"] for r in rows] == list(range(n))
    steps = [r["step"] for d in DIRECTIONS for r in ents[f"/passes/{d}/window/box"]]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)  # one step per window, all passes


def test_final_crosshair_is_the_json_tangle(x_recording):
    _, result, ents, scene = x_recording
    assert len(result.tangles) == 1
    t = result.tangles[0].to_json()
    strips = ents["/tangles/crosshair"][-1]["LineStrips2D:strips"]
    (hx0, hy), (hx1, _) = strips[0]
    cx, cy = (hx0 + hx1) / 2 - 0.5, hy - 0.5  # Rerun puts pixel centres at +0.5
    assert abs(cx - t["x"]) < 0.01 and abs(cy - t["y"]) < 0.01
    label = ents["/tangles/over"][-1]["LineStrips2D:labels"][0]
    assert f"{t['confidence']:.2f}" in label


def test_deciding_window_shows_what_led_there(x_recording):
    _, result, ents, _ = x_recording
    t = result.tangles[0]
    base = f"/passes/{t.pass_name}/window"

    def at(entity):
        return [r for r in ents.get(entity, []) if r["window"] == t.window]

    assert at(f"{base}/patches/contours") and at(f"{base}/patches/curves")
    cross = at(f"{base}/crossing/crosshair")
    assert cross, "the deciding window logged its intersection"
    (x0, y), (x1, _) = cross[0]["LineStrips2D:strips"][0]
    assert abs((x0 + x1) / 2 - 0.5 - t.x) < 25 and abs(y - 0.5 - t.y) < 25
    text = at(f"{base}/crossing/decision")[0]["TextDocument:text"][0]
    assert f"confidence {t.confidence:.3f}" in text
    assert len(at(f"{base}/patches/contours")[0]["LineStrips2D:strips"]) >= 2


def test_blueprint_is_embedded(x_recording):
    assert has_blueprint(x_recording[0])


def test_detect_cli_save(tmp_path, x_image_path):
    out = tmp_path / "sub" / "x.rrd"
    r = subprocess.run(
        [sys.executable, "-m", "tangle_viz.cli", "detect", str(x_image_path), "--method", "paper", "--save", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert out.exists() and "/passes/NW/edges" in read_entities(out)


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="counts threads in /proc")
def test_record_of_many_images_keeps_the_threads_bounded(tmp_path, monkeypatch, capsys):
    """`detect --record` writes a recording per image; each one's threads end with it (the SDK
    kept about 4 per recording: 500 images, 2000 threads). Each file keeps its blueprint."""
    import cv2

    from helpers import x_crossing
    from tangle_viz.cli import main

    monkeypatch.chdir(tmp_path)
    image = x_crossing((120, 100), length=80).image
    paths = []
    for i in range(30):
        paths.append(f"i{i}.png")
        cv2.imwrite(paths[-1], image)

    def threads():
        return len(list(Path("/proc/self/task").iterdir()))

    out = tmp_path / "tangles.json"  # a file of its own, not the machine's /dev/null
    assert main(["detect", *paths[:3], "--record", "--json", str(out)]) == 0
    after_three = threads()
    assert main(["detect", *paths, "--record", "--json", str(out)]) == 0
    assert threads() <= after_three + 2
    assert all(has_blueprint(tmp_path / "recordings" / f"i{i}.rrd") for i in (0, 29))


class _Logged:
    """A stand-in for a RecordingStream: what was logged where, in order."""

    def __init__(self):
        self.rows = []

    def log(self, path, obj, **_):
        self.rows.append((path.strip("/"), obj))

    def reset_time(self):
        pass

    def set_time(self, *_, **__):
        pass

    def last(self, path):
        return next((o for p, o in reversed(self.rows) if p == path), None)


def test_an_image_clears_what_it_does_not_compute():
    """In a recording of several images an image's missing maps would show the previous
    image's on the `image` timeline: the network's P(wire) where it was not asked, the wire
    stage's entities where the network's or an external mask is not judged. Those tabs say why."""
    import rerun as rr

    from tangle_viz.viz.log_strands import StrandsLogger

    mask = np.zeros((40, 60), bool)
    mask[10:20, 5:50] = True
    score = np.zeros((40, 60), np.uint8)
    for source, prob in (("otsu", None), ("net", np.full((40, 60), 0.7, np.float32)), ("mask", None)):
        rec = _Logged()
        StrandsLogger(rec, 0, 0).on_strand_mask(mask, None if source == "mask" else score, 12.0, source, prob)
        net = rec.last("strands/net_probability")
        assert isinstance(net, rr.Clear if prob is None else rr.EncodedImage), source
        assert isinstance(rec.last("strands/score"), rr.Clear if source == "mask" else rr.EncodedImage), source
        assert any(p == "strands/wires" and isinstance(o, rr.Clear) for p, o in rec.rows), source
        summary = rec.last("strands/wires/summary")
        assert isinstance(summary, rr.TextDocument), source
        text = str(summary.text.as_arrow_array()[0])
        assert "not on this image" in text
        assert ("wire network" in text) == (source == "net") and ("--mask" in text) == (source == "mask")


def test_the_bridges_labels_show_on_hover_only():
    """A bridged gap lies at a crossing's arm: its drawn label covered the tangle's label there.
    Its words are kept for the hover, its label is not drawn."""
    import rerun as rr

    from tangle_viz.viz.log_strands import StrandsLogger

    rec = _Logged()
    skeleton = np.zeros((40, 60), bool)
    skeleton[20, 5:50] = True
    StrandsLogger(rec, 0, 0).on_skeleton(skeleton, [], [(5, 20), (49, 20)], 6.0, [(20.0, 20.0, 30.0, 20.0)])
    bridges = rec.last("strands/skeleton/bridges")
    assert isinstance(bridges, rr.LineStrips2D)
    assert [str(s) for s in bridges.labels.as_arrow_array()] == ["gap bridged"]
    assert bridges.show_labels.as_arrow_array().to_pylist() == [False]


def _overlap(a, b):
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def _tangle(x, y, confidence=1.0, over=30.0, under=120.0, pass_name="strands"):
    from detector.result import Tangle

    return Tangle(x, y, confidence, over, under, pass_name, -1, (pass_name,), 1)


def _drawn_boxes(rec, base, size, k=1.0):
    from tangle_viz.viz import log

    # the viewer's sizes in screen px, k image px each
    sizes = (log.LABEL_CHAR_PX, log.LABEL_HEIGHT_PX, log.LABEL_BELOW_PX)
    LABEL_CHAR_PX, LABEL_HEIGHT_PX, LABEL_BELOW_PX = (k * v for v in sizes)
    labels = rec.last(f"{base}/labels")
    texts = [str(t) for t in labels.labels.as_arrow_array()]
    xy = labels.positions.as_arrow_array().to_pylist()
    return [
        (x - 0.5 * LABEL_CHAR_PX * len(t), y + LABEL_BELOW_PX - 0.5 * LABEL_HEIGHT_PX)
        + (x + 0.5 * LABEL_CHAR_PX * len(t), y + LABEL_BELOW_PX + 0.5 * LABEL_HEIGHT_PX)
        for (x, y), t in zip(xy, texts)
    ]


def test_a_knots_tangle_labels_do_not_cover_one_another():
    """Five tangles of a knot, 25-40 px apart (photo dev image 103): drawn where Rerun puts a line
    strip's label, their labels covered one another. Placed, no two boxes meet, none leaves the
    image and none covers another tangle's crosshair. On this 320x240 image, which the viewer
    shows enlarged, labels and marks are drawn at half their size in image px (`log.mark_scale`)."""
    from tangle_viz.viz.log import mark_scale
    from tangle_viz.viz.log_strands import StrandsLogger

    points = [(120.0, 60.0), (150.0, 85.0), (118.0, 95.0), (95.0, 110.0), (122.0, 135.0)]
    rec = _Logged()
    logger = StrandsLogger(rec, 0, 0)
    logger.image_size = (320, 240)
    logger.log_tangles("tangles", [_tangle(x, y) for x, y in points])
    assert mark_scale((320, 240)) == 0.5
    boxes = _drawn_boxes(rec, "tangles", (320, 240), k=0.5)
    assert len(boxes) == 5
    for i, a in enumerate(boxes):
        assert a[0] >= 0 and a[1] >= 0 and a[2] <= 320 and a[3] <= 240, a
        assert all(_overlap(a, b) == 0 for b in boxes[i + 1 :]), (i, boxes)
        assert all(_overlap(a, (x - 7, y - 7, x + 7, y + 7)) == 0 for x, y in points), (i, a)
    (cross,) = rec.last("tangles/crosshair").strips.as_arrow_array().to_pylist()[:1]
    assert np.hypot(*np.subtract(cross[1], cross[0])) == pytest.approx(14.0)  # 2 x 14 px, halved
    # a crossing at the image's corner gets its label inside the image
    logger.log_tangles("tangles", [_tangle(3.0, 2.0)])
    ((x0, y0, _, _),) = _drawn_boxes(rec, "tangles", (320, 240), k=0.5)
    assert x0 >= 0 and y0 >= 0
    # a 1440x1080 image is shown at about half its size: its labels take twice the image px
    logger.image_size = (1440, 1080)
    logger.log_tangles("tangles", [_tangle(2 * x, 2 * y) for x, y in points])
    boxes = _drawn_boxes(rec, "tangles", (1440, 1080), k=2.0)
    assert all(_overlap(a, b) == 0 for i, a in enumerate(boxes) for b in boxes[i + 1 :]), boxes
    assert all(_overlap(a, (2 * x - 20, 2 * y - 20, 2 * x + 20, 2 * y + 20)) == 0 for a in boxes for x, y in points)


def test_the_drawn_tangle_labels_are_placed_and_the_lines_hover_only():
    """The tangle's words are on the bold line for the hover and drawn once, beside it, with a
    leader from the crossing to the label; a `strands` tangle's label does not repeat the method."""
    import rerun as rr

    from tangle_viz.viz.log import mark_scale
    from tangle_viz.viz.log_strands import StrandsLogger

    rec = _Logged()
    logger = StrandsLogger(rec, 0, 0)
    logger.image_size = (200, 150)
    tangles = [_tangle(50.0, 60.0, 0.91), _tangle(75.0, 70.0, 0.62, 80.0, 170.0, "NE")]
    logger.log_tangles("tangles", tangles)
    over = rec.last("tangles/over")
    assert over.show_labels.as_arrow_array().to_pylist() == [False]
    labels = rec.last("tangles/labels")
    assert isinstance(labels, rr.Points2D)
    assert [str(s) for s in labels.labels.as_arrow_array()] == ["tangle 1: 0.91", "tangle 2: 0.62 (NE)"]
    assert labels.show_labels.as_arrow_array().to_pylist() == [True]
    leaders = rec.last("tangles/leaders").strips.as_arrow_array().to_pylist()
    assert [tuple(s[0]) for s in leaders] == [(50.5, 60.5), (75.5, 70.5)]  # from each crossing
    ring = 15 * mark_scale(logger.image_size)  # the marks of a 200x150 image are drawn smaller
    for s in leaders:  # to its label, a ring away
        assert ring < np.hypot(s[1][0] - s[0][0], s[1][1] - s[0][1]) < 120


def test_a_small_images_stages_are_drawn_on_it(tmp_path, x_crossing):
    """A 320x240 image is found enlarged to 640x480 (`strands.method.working_size`): the
    stages' entities are at that size, and `strands` scales them back onto the image, where
    the tangles are drawn in its own pixels; a 640x480 image's are not scaled."""
    for size, scale in (((320, 240), 0.5), ((640, 480), 1.0)):
        scene = x_crossing(size, length=min(size) - 10)
        path = tmp_path / f"{size[0]}.rrd"
        result = write_recording(path, scene.image, detector.Params())
        entities = read_entities(path)
        (row,) = entities["/strands"]
        assert row["Transform3D:scale"] == [[scale, scale, 1.0]]
        mask = entities["/strands/mask"][0]["EncodedImage:blob"]
        png = cv2.imdecode(np.array(mask[0], np.uint8), cv2.IMREAD_UNCHANGED)
        assert png.shape == (480, 640)
        (t,) = result.tangles
        assert abs(t.x - size[0] / 2) < 2 and abs(t.y - size[1] / 2) < 2
        (strip,) = entities["/tangles/crosshair"][0]["LineStrips2D:strips"][:1]
        assert np.mean(strip, axis=0) == pytest.approx((t.x + 0.5, t.y + 0.5), abs=0.01)
        info = str(entities["/strands/mask_info"][0]["TextDocument:text"])
        assert ("enlarged to 640x480" in info) == (scale != 1.0)
        cues = str(entities["/strands/cues/summary"][0]["TextDocument:text"])
        assert f"candidate #0 at ({t.x:.1f}, {t.y:.1f})" in cues  # the JSON's pixels
        assert "reported as **tangle 1** (JSON index 0)" in cues  # as the overlay labels it
        log = str(entities["/decisions"][0]["TextLog:text"])
        assert f"strands candidate #0 ({t.x:.1f}, {t.y:.1f}), reported as tangle 1 (JSON index 0):" in log
        width = str(entities["/strands/skeleton/width"][0]["TextDocument:text"])
        image_px = float(width.split()[3])
        assert ("at the working size" in width) == (scale != 1.0)
        if scale != 1.0:  # the working size's width, twice the image's
            assert float(width.split("(")[1].split()[0]) == pytest.approx(2 * image_px, abs=0.11)
