"""tangle_viz.annotate: the picture of a result (detect --draw) and its label placement."""

import numpy as np
import pytest

from detector import Result, Tangle
from tangle_viz import annotate, palette


def _overlap(a, b):
    return min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])


def _cluster(n=14, seed=0):
    rng = np.random.default_rng(seed)
    return tuple(
        Tangle(
            300 + 35 * rng.standard_normal(),
            240 + 35 * rng.standard_normal(),
            rng.random(),
            180 * rng.random(),
            180 * rng.random(),
            "strands",
            -1,
        )  # fmt: skip
        for _ in range(n)
    )


def test_labels_of_a_dense_cluster_overlap_neither_each_other_nor_the_bands():
    anchors = [(t.x, t.y) for t in _cluster()] + [(635, 3), (2, 478)]  # two in corners
    sizes = [(90, 18)] * len(anchors)
    bands = [(0, 0, 640, 30), (0, 440, 640, 480)]
    boxes = annotate.place_labels(anchors, sizes, (480, 640), reserved=bands)
    for i, a in enumerate(boxes):
        assert 0 <= a[0] and 0 <= a[1] and a[2] <= 640 and a[3] <= 480, a
        for b in boxes[i + 1 :] + bands:
            assert not _overlap(a, b), (a, b)
        assert (a[2] - a[0], a[3] - a[1]) == (90, 18)


def test_labels_stay_near_their_crossing_when_there_is_room():
    (box,) = annotate.place_labels([(320, 240)], [(80, 16)], (480, 640))
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    assert np.hypot(cx - 320, cy - 240) < 80


def _count(img, rgb, tol=10):
    return int((np.abs(img.astype(int) - np.array(palette.bgr(rgb))) <= tol).all(axis=2).sum())


def test_the_picture_shows_over_bold_under_thin_and_the_warnings():
    image = np.full((480, 640, 3), 120, np.uint8)
    t = Tangle(320, 240, 0.93, 0.0, 90.0, "strands", -1)
    plain = annotate.draw_result(image, Result(640, 480, "strands", (t,)))
    warned = annotate.draw_result(image, Result(640, 480, "strands", (t,), ("the background is busy",)))
    assert plain.shape == image.shape and plain.dtype == np.uint8
    over, under = _count(plain, palette.OVER), _count(plain, palette.UNDER)
    assert over > 1.5 * under > 0  # the strand on top is drawn bolder
    # the over mark is horizontal (0 deg), the under mark vertical
    assert _count(plain[235:246, 280:300], palette.OVER) > 20 and _count(plain[200:220, 315:326], palette.UNDER) > 5
    bottom = warned[-40:]
    assert _count(bottom, palette.WARNING, 40) > 50 and _count(plain[-40:], palette.WARNING, 40) == 0


def test_no_tangles_still_draws_a_header_and_any_image_kind():
    gray16 = np.full((240, 320), 30000, np.uint16)
    pic = annotate.draw_result(gray16, Result(320, 240, "paper"))
    assert pic.shape == (480, 640, 3) and pic[:40].std() > 0  # the header, on the image enlarged


def test_a_small_image_is_drawn_enlarged_with_its_tangles_where_they_are():
    """A 160x120 image is drawn at 640x480 (a diagonal of `DRAW_MIN_DIAGONAL_PX`): its tangle at
    (40, 90), drawn at four times that, with the over mark horizontal; an 800x600 one as it is."""
    image = np.full((120, 160, 3), 120, np.uint8)
    t = Tangle(40.0, 90.0, 0.93, 0.0, 90.0, "strands", -1)
    pic = annotate.draw_result(image, Result(160, 120, "strands", (t,)))
    assert pic.shape == (480, 640, 3)
    x, y = (40.5 * 4 - 0.5, 90.5 * 4 - 0.5)
    near = pic[int(y) - 6 : int(y) + 7, int(x) - 60 : int(x) + 61]
    assert _count(near, palette.OVER) > 200 and _count(pic[: int(y) - 40], palette.OVER) == 0
    assert annotate.draw_result(np.zeros((600, 800, 3), np.uint8), Result(800, 600, "strands")).shape == (600, 800, 3)


def test_summary_line_is_one_line():
    r = Result(640, 480, "strands", _cluster(9), ("w1", "w2"))
    line = annotate.summary_line("a.jpg", r)
    assert "\n" not in line and line.startswith("a.jpg: 9 tangles: #1 (") and "3 more" in line
    assert line.endswith("; 2 warnings")
    assert annotate.summary_line("b.png", Result(3, 3, "paper")) == "b.png: 0 tangles"


def test_write_picture_refuses_other_suffixes_and_is_atomic(tmp_path):
    with pytest.raises(ValueError, match="must end in"):
        annotate.write_picture(tmp_path / "a.gif", np.zeros((4, 4, 3), np.uint8))
    annotate.write_picture(tmp_path / "a.jpg", np.zeros((4, 4, 3), np.uint8))
    assert [p.name for p in tmp_path.iterdir()] == ["a.jpg"]


def test_a_small_images_failure_picture_is_drawn_enlarged_with_its_rings_where_they_are():
    """eval --review's picture of a 160x120 image: each half at 640x480, as `draw_result` draws it;
    the missed crossing at (40, 90) ringed at four times that, with four times the match radius."""
    from types import SimpleNamespace

    image = np.full((120, 160, 3), 120, np.uint8)
    truth = [{"x": 40.0, "y": 90.0, "over": None, "branch_angles_deg": [0.0, 90.0]}]
    score = SimpleNamespace(radius_px=5.0, missed=[0], false=[], wrong_top=[])
    pic = annotate.failure_picture(image, truth, (), score)
    assert pic.shape[0] == 480 and pic.shape[1] > 2 * 640
    x, y, ring = 40.5 * 4 - 0.5, 90.5 * 4 - 0.5, 5.0 * 4 * 1.2
    ys, xs = np.nonzero((np.abs(pic[:, :640].astype(int) - palette.bgr(palette.MISSED)) <= 10).all(axis=2))
    assert len(xs) > 300 and np.abs(np.hypot(xs - x, ys - y) - ring).max() <= 4  # on the ring, and only there
