"""Section VI: where two patches' polynomials meet, and which strand is on top."""

import math

import numpy as np
import pytest

from detector import Params
from detector.paper.decide import decide
from detector.paper.fit import Patch, fit_curve
from detector.paper.intersect import crossing_angle, distance_to_curve, expand, intersect

BOX = (0, 0, 64, 64)
D_W = math.hypot(64, 64)


def _segment(p, q, n=20):
    t = np.linspace(0, 1, n)[:, None]
    return np.asarray(p, float) * (1 - t) + np.asarray(q, float) * t


def _curve(p, q):
    return fit_curve(_segment(p, q), 5, 1.0, 6)


def _patch(p, q, n=20):
    """A patch whose mid-points run straight from p to q."""
    mids = _segment(p, q, n)
    return Patch(
        pixels=3 * n,
        contour=np.zeros((0, 2), np.int32),
        midpoints=mids,
        mean=mids.mean(axis=0),
        curve=fit_curve(mids, 5, 1.0, 6),
    )


# --- intersect ---------------------------------------------------------------------------------


def test_two_straight_curves_meet_at_the_right_point():
    a = _curve((0, 10), (30, 40))  # y = x + 10
    b = _curve((60, 0), (40, 40))  # y = -2x + 120
    pts = intersect(a, b, BOX)
    assert len(pts) == 1
    x, y = pts[0]
    # x + 10 = -2x + 120  ->  x = 110 / 3
    assert x == pytest.approx(110 / 3, abs=1e-6) and y == pytest.approx(110 / 3 + 10, abs=1e-6)


def test_curves_are_extrapolated_to_meet():
    # the two segments stop well short of each other: the lines still cross at (32, 32)
    a = _curve((0, 32), (15, 32))
    b = _curve((32, 64), (32, 50))
    pts = intersect(a, b, BOX)
    assert len(pts) == 1
    assert pts[0] == pytest.approx((32.0, 32.0), abs=1e-6)


def test_parallel_curves_do_not_cross():
    a = _curve((0, 20), (64, 30))
    b = _curve((0, 35), (64, 45))
    assert intersect(a, b, BOX) == []
    assert intersect(b, a, BOX) == []


def test_intersections_far_outside_the_window_are_ignored():
    # the lines meet at (200, 32): more than 0.25 windows beyond the right border
    a = _curve((0, 32), (64, 32))
    b = _curve((56, 0), (128, 16))  # slope 2/9: it reaches y = 32 at x = 200
    assert intersect(a, b, BOX, margin=0.25) == []
    # but a margin that reaches x = 200 finds it
    pts = intersect(a, b, BOX, margin=2.5)
    assert len(pts) == 1 and pts[0] == pytest.approx((200.0, 32.0), abs=1e-6)


def test_intersection_just_outside_is_kept_within_the_margin():
    a = _curve((0, 32), (64, 32))
    b = _curve((72, 0), (72, 20))  # x = 72, 8 px right of the window, inside 0.25 * 64 = 16
    pts = intersect(a, b, BOX, margin=0.25)
    assert len(pts) == 1 and pts[0] == pytest.approx((72.0, 32.0), abs=1e-6)
    assert intersect(a, b, BOX, margin=0.1) == []  # 6.4 px margin


def test_expand_and_crossing_angle():
    assert expand((0, 0, 64, 32), 0.25) == (-16, -8, 80, 40)
    assert crossing_angle(10, 100) == 90
    assert crossing_angle(170, 10) == 20
    assert crossing_angle(30, 30 + 180) == 0


def test_distance_to_curve():
    a = _curve((0, 32), (64, 32))
    assert distance_to_curve(a, (20, 40), BOX) == pytest.approx(8.0, abs=0.5)


# --- decide ------------------------------------------------------------------------------------


def _params(**kw):
    return Params().with_updates(**kw)


def test_decide_takes_the_patch_with_the_least_d_j_as_the_one_on_top():
    # horizontal strand runs through the crossing at (32, 32); the vertical one stops short
    over = _patch((14, 32), (54, 32))  # mean (34, 32): d = 2
    under_top = _patch((32, 0), (32, 20))  # mean (32, 10): d = 22
    under_bottom = _patch((32, 44), (32, 64))  # mean (32, 54): d = 22
    patches = [under_top, over, under_bottom]
    dec = decide(patches, BOX, _params(), (640, 480))
    assert dec is not None
    assert (dec.x, dec.y) == pytest.approx((32.0, 32.0), abs=1e-6)
    assert dec.over == 1
    assert dec.under in (0, 2)
    assert dec.distances == pytest.approx((22.0, 2.0, 22.0), abs=1e-6)
    assert dec.d_w == pytest.approx(D_W)
    assert dec.confidence == pytest.approx((D_W - 2.0) / D_W)
    assert dec.over_angle_deg == pytest.approx(0.0, abs=1e-6)
    assert dec.under_angle_deg == pytest.approx(90.0, abs=1e-6)


def test_decide_follows_the_distances_not_the_order_or_orientation():
    # now the vertical strand runs through and the horizontal one stops short
    patches = [_patch((0, 32), (18, 32)), _patch((32, 10), (32, 60))]  # d = 23, d = 3
    dec = decide(patches, BOX, _params(), (640, 480))
    assert dec.over == 1 and dec.under == 0
    assert dec.confidence == pytest.approx((D_W - 3.0) / D_W)
    assert dec.over_angle_deg == pytest.approx(90.0, abs=1e-6)


def test_confidence_falls_as_the_top_patch_moves_away():
    near = decide([_patch((20, 32), (50, 32)), _patch((32, 0), (32, 10))], BOX, _params(), (640, 480))
    far = decide([_patch((40, 32), (64, 32)), _patch((32, 0), (32, 10))], BOX, _params(), (640, 480))
    assert near.over == far.over == 0
    assert near.confidence > far.confidence
    assert far.confidence == pytest.approx((D_W - 20.0) / D_W)


def test_a_close_patch_whose_curve_misses_the_crossing_is_not_on_top():
    a = _patch((40, 32), (64, 32))  # through (32, 32), mean (52, 32): d = 20
    b = _patch((32, 0), (32, 20))  # through (32, 32), mean (32, 10): d = 22
    c = _patch((24, 38), (40, 38))  # parallel to a, 6 px off: mean (32, 38), d = 6, but not through it
    dec = decide([a, b, c], BOX, _params(on_curve_tolerance_px=3.0), (640, 480))
    assert (dec.x, dec.y) == pytest.approx((32.0, 32.0), abs=1e-6)  # the meeting nearest the centre
    assert dec.distances[2] == pytest.approx(6.0, abs=1e-6)
    assert dec.over == 0 and dec.under == 1


def test_no_decision_without_a_crossing():
    p = _params()
    assert decide([_patch((0, 20), (64, 20))], BOX, p, (640, 480)) is None  # one patch
    assert decide([_patch((0, 20), (64, 20)), _patch((0, 40), (64, 44))], BOX, p, (640, 480)) is None  # ~parallel
    # two edges of one strand that meet at a shallow angle are one strand
    shallow = [_patch((0, 30), (30, 30)), _patch((34, 32), (64, 36))]
    assert decide(shallow, BOX, _params(min_crossing_angle_deg=20), (640, 480)) is None


def test_unfitted_patches_take_no_part():
    few = Patch(4, np.zeros((0, 2), np.int32), np.array([[32.0, 31.0], [32.0, 33.0]]), np.array([32.0, 32.0]), None)
    patches = [few, _patch((14, 32), (54, 32)), _patch((32, 0), (32, 20))]
    dec = decide(patches, BOX, _params(), (640, 480))
    assert dec.over == 1  # the unfitted patch's mean sits on the crossing, but it has no curve
    assert dec.distances[0] == math.inf


def test_a_crossing_outside_the_image_is_not_one():
    patches = [_patch((0, 32), (60, 32)), _patch((62, 0), (62, 20))]
    box = (0, 0, 64, 64)
    assert decide(patches, box, _params(), (640, 480)) is not None
    assert decide(patches, box, _params(), (60, 480)) is None  # image only 60 px wide
