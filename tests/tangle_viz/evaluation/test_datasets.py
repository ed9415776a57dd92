"""The data set loader and the crossings it derives from instance labels."""

import math
import pathlib

import cv2
import numpy as np
import pytest

from helpers import MBEST, needs_mbest
from tangle_viz.evaluation import datasets
from tangle_viz.scenes import synth


def _line(labels, p, q, sid, width):
    cv2.line(labels, tuple(int(v) for v in p), tuple(int(v) for v in q), int(sid), int(width), cv2.LINE_8)


def _angle_diff(a, b):
    d = abs(a - b) % 180
    return min(d, 180 - d)


def _alpha_loop(centre, scale, n=400):
    """The nodal cubic x = t^2 - 1, y = t (t^2 - 1): one loop crossing itself at a right angle
    at the origin (t = -1 and t = 1, directions -45 and 45 degrees)."""
    t = np.linspace(-1.35, 1.35, n)
    x, y = t * t - 1, t * (t * t - 1)
    return np.stack([centre[0] + scale * x, centre[1] + scale * y], 1)


# --- skeletons --------------------------------------------------------------------------------


def test_skeleton_of_a_bar_is_one_pixel_line():
    mask = np.zeros((60, 200), bool)
    mask[20:34, 10:190] = True
    skel = datasets.skeletonize(mask)
    cols = skel[:, 30:170].sum(axis=0)
    assert (cols == 1).all()  # exactly one pixel per column along the bar
    rows = np.nonzero(skel[:, 30:170])[0]
    assert abs(rows.mean() - 26.5) < 1.0  # on the middle of the bar
    assert not skel[~mask].any()


def test_skeleton_of_a_ring_is_closed_and_thin():
    mask = np.zeros((200, 200), np.uint8)
    cv2.circle(mask, (100, 100), 60, 1, 12)
    skel = datasets.skeletonize(mask.astype(bool))
    ys, xs = np.nonzero(skel)
    r = np.hypot(xs - 100, ys - 100)
    assert np.abs(r - 60).max() < 2.5
    # closed: no pixel has fewer than two skeleton neighbours; thin: none has more than two
    nb = cv2.filter2D(skel.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT) - 1
    assert set(np.unique(nb[skel])) == {2}


# --- crossings from labels --------------------------------------------------------------------


@pytest.mark.parametrize("top", [1, 2])
def test_two_strands_the_one_with_the_gap_is_below(top):
    labels = np.zeros((300, 400), np.uint8)
    a = ((40, 150), (360, 150))  # strand 1, horizontal
    b = (
        (200 - 100 * math.cos(math.radians(60)), 150 - 100 * math.sin(math.radians(60))),
        (200 + 100 * math.cos(math.radians(60)), 150 + 100 * math.sin(math.radians(60))),
    )  # strand 2, 60 deg
    first, second = (a, b) if top == 2 else (b, a)
    ids = (1, 2) if top == 2 else (2, 1)
    _line(labels, *first, ids[0], 14)
    _line(labels, *second, ids[1], 12)  # drawn last: on top, the other one has a gap
    found = datasets.crossings_from_labels(labels)
    assert len(found) == 1
    c = found[0]
    assert (c.over, c.under) == (top, 3 - top)
    assert not c.self_crossing
    assert math.hypot(c.x - 200, c.y - 150) < 3
    over_dir, under_dir = (60.0, 0.0) if top == 2 else (0.0, 60.0)
    assert _angle_diff(c.over_angle_deg, over_dir) < 5
    assert _angle_diff(c.under_angle_deg, under_dir) < 5
    assert c.to_json()["over"] == top and c.to_json()["self"] is False


def test_self_crossing_loop_is_found_but_over_is_unknown():
    labels = np.zeros((400, 400), np.uint8)
    pts = _alpha_loop((200, 200), 90)
    cv2.polylines(labels, [pts.round().astype(np.int32)], False, 1, 12)
    found = datasets.crossings_from_labels(labels)
    assert len(found) == 1
    c = found[0]
    assert c.self_crossing and c.over is None and c.under is None and c.strands == (1,)
    assert math.hypot(c.x - 200, c.y - 200) < 4
    a, b = sorted(c.branch_angles_deg)
    assert _angle_diff(a, 45) < 8 and _angle_diff(b, 135) < 8
    assert c.to_json()["self"] is True and c.to_json()["over"] is None


def test_a_scene_with_gaps_loops_and_label_specks():
    """Strand 3 passes under strands 1 and 2; strand 1 also crosses itself. Stray pixels of
    another id (label noise) must not add crossings."""
    labels = np.zeros((480, 640), np.uint8)
    _line(labels, (30, 380), (610, 380), 3, 12)  # strand 3 at the bottom of the pile
    loop = _alpha_loop((180, 250), 80)
    loop = np.vstack([loop, [loop[-1][0], 460]])  # strand 1 goes on down, over strand 3
    cv2.polylines(labels, [loop.round().astype(np.int32)], False, 1, 12)
    _line(labels, (470, 60), (470, 460), 2, 14)  # strand 2 over strand 3
    for x, y in ((100, 100), (300, 300), (468, 250)):
        labels[y, x] = 3  # specks
    found = datasets.crossings_from_labels(labels)
    pairs = sorted((c.over, c.under) for c in found if not c.self_crossing)
    assert pairs == [(1, 3), (2, 3)]
    selfs = [c for c in found if c.self_crossing]
    assert len(selfs) == 1 and math.hypot(selfs[0].x - 180, selfs[0].y - 250) < 5
    at = {(c.over, c.under): c for c in found if not c.self_crossing}
    assert abs(at[(2, 3)].x - 470) < 3 and abs(at[(2, 3)].y - 380) < 3
    assert abs(at[(1, 3)].x - loop[-2][0]) < 3 and abs(at[(1, 3)].y - 380) < 3


def test_strands_that_do_not_cross_give_nothing():
    labels = np.zeros((300, 400), np.uint8)
    _line(labels, (20, 100), (380, 80), 1, 12)
    _line(labels, (20, 200), (380, 230), 2, 12)
    cv2.circle(labels, (200, 150), 20, 1, -1)  # a blob on strand 1's way: no strand under it
    assert datasets.crossings_from_labels(labels) == []


def test_a_strand_ending_at_another_is_not_a_crossing():
    labels = np.zeros((300, 400), np.uint8)
    _line(labels, (200, 20), (200, 280), 1, 14)
    _line(labels, (40, 150), (193, 150), 2, 12)  # runs up to strand 1 and stops
    assert datasets.crossings_from_labels(labels) == []


# --- loading ----------------------------------------------------------------------------------


def test_label_set_layout_numeric_order_and_missing_label(tmp_path):
    for stem, top in (("img10", 1), ("img2", 2)):
        labels = np.zeros((200, 300), np.uint8)
        first, second = ((30, 100), (270, 100)), ((150, 20), (150, 180))
        ids = (2, 1) if top == 1 else (1, 2)
        _line(labels, *first, ids[0], 12)
        _line(labels, *second, ids[1], 12)
        (tmp_path / "S" / "images").mkdir(parents=True, exist_ok=True)
        (tmp_path / "S" / "labels").mkdir(exist_ok=True)
        cv2.imwrite(str(tmp_path / "S" / "images" / f"{stem}.jpg"), np.zeros((200, 300, 3), np.uint8))
        cv2.imwrite(str(tmp_path / "S" / "labels" / f"{stem}.png"), labels)
    samples = datasets.load_dataset(tmp_path / "S")
    assert [pathlib.Path(s.image_path).name for s in samples] == ["img2.jpg", "img10.jpg"]
    assert [s.truth.crossings[0].over for s in samples] == [2, 1]
    assert samples[0].truth.source == "labels" and samples[0].truth.strand_ids == (1, 2)
    assert (samples[0].truth.width, samples[0].truth.height) == (300, 200)
    # a folder of label sets loads them all
    assert len(datasets.load_dataset(tmp_path)) == 2
    (tmp_path / "S" / "labels" / "img2.png").unlink()
    with pytest.raises(ValueError, match="without a label"):
        datasets.load_dataset(tmp_path / "S")


def test_not_a_data_set(tmp_path):
    with pytest.raises(ValueError):
        datasets.load_dataset(tmp_path / "missing")
    with pytest.raises(ValueError):
        datasets.load_dataset(tmp_path)
    (tmp_path / "img0000.json").write_text('{"image": "img0000.png", "width": 10}')
    with pytest.raises(ValueError, match="img0000.json"):
        datasets.load_dataset(tmp_path)
    (tmp_path / "dataset.json").write_text("{not json")
    with pytest.raises(ValueError, match="dataset.json"):
        datasets.load_dataset(tmp_path)


def test_synthetic_set_loads_with_exact_truth_and_its_labels_agree(tmp_path):
    """The synthetic labels follow the mBEST convention, so the label reader can be checked
    against the drawn truth: it finds nearly all crossings and never gets over/under wrong."""
    synth.generate(str(tmp_path), n=4, seed=21)
    samples = datasets.load_dataset(tmp_path)
    assert len(samples) == 4 and datasets.load_dataset(tmp_path / "dataset.json") == samples
    matched = total = 0
    for s in samples:
        assert pathlib.Path(s.image_path).is_file() and s.truth.source == "synth"
        derived = datasets.crossings_from_labels(datasets.read_labels(s.truth.label_path))
        widths = {st["id"]: st["thickness"] for st in s.truth.extra["strands"]}
        for g in s.truth.crossings:
            total += 1
            tol = max(10.0, 0.75 * max(widths[i] for i in g.strands))
            hits = [c for c in derived if c.self_crossing == g.self_crossing and math.hypot(c.x - g.x, c.y - g.y) < tol]
            if hits:
                matched += 1
                if not g.self_crossing:
                    assert (hits[0].over, hits[0].under) == (g.over, g.under)
        assert len(derived) <= len(s.truth.crossings) + 1
    assert total > 0 and matched >= 0.8 * total


@needs_mbest
def test_mbest_smoke():
    two = datasets.load_dataset(MBEST / "S3", limit=2)
    assert len(two) == 2
    for s in two:
        labels = datasets.read_labels(s.truth.label_path)
        assert (s.truth.width, s.truth.height) == (labels.shape[1], labels.shape[0])
        pairs = [c for c in s.truth.crossings if not c.self_crossing]
        assert len(pairs) >= 3
        for c in pairs:
            assert c.over != c.under and {c.over, c.under} <= set(s.truth.strand_ids)
            assert labels[int(round(c.y)), int(round(c.x))] == c.over  # the top strand covers it
    one = datasets.load_dataset(MBEST / "S1", limit=1)[0]  # img0: a single tube, one loop
    assert len(one.truth.crossings) == 1
    assert one.truth.crossings[0].self_crossing and one.truth.crossings[0].over is None


def test_synthetic_truths_keep_no_centre_lines(tmp_path):
    # an evaluation holds every truth: the strands' points (about 100 KB an image as Python
    # floats) are not needed for scoring and are left in the file
    synth.generate(str(tmp_path), n=2, seed=5)
    for s in datasets.load_dataset(tmp_path):
        strands = s.truth.extra["strands"]
        assert strands and all("points" not in st and {"id", "color", "thickness"} <= set(st) for st in strands)


def test_a_wire_that_leaves_the_picture_and_comes_back_is_two_pieces():
    w, h = 200, 100
    straight = [[x, 50.0] for x in range(10, 190, 4)]
    out_and_back = [[x, 20.0] for x in range(100, 260, 4)] + [[x, 80.0] for x in range(260, 100, -4)]
    corner = [[x, 96.0 + (x - 186)] for x in range(186, 240, 2)]  # 11 px of it by the corner
    along_the_edge = [[x, -2.0 + 3.0 * (x % 8 == 0)] for x in range(10, 190, 4)]  # in and out by 2 px
    ring = [[100 + 40 * math.cos(a), 50 + 40 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 80)]
    # from x 150 to 230, starting inside at (150, 50): the right edge cuts it twice
    cut_ring = [[190 + 40 * math.cos(a), 50 + 40 * math.sin(a)] for a in np.linspace(math.pi, 3 * math.pi, 80)]
    assert datasets.pieces_in_frame(straight, 10.0, w, h) == 1
    assert datasets.pieces_in_frame(out_and_back, 10.0, w, h) == 2
    assert datasets.pieces_in_frame(corner, 10.0, w, h) == 0  # shorter than two widths
    assert datasets.pieces_in_frame(along_the_edge, 10.0, w, h) == 1  # half the tube shows all along
    assert datasets.pieces_in_frame(ring, 10.0, w, h) == 1
    assert datasets.pieces_in_frame(cut_ring, 10.0, w, h) == 1  # one arc inside, through its first point
