"""Each metric of tangle_viz.evaluation.metrics on small hand-made cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from detector import Tangle
from tangle_viz.evaluation import metrics as M


def tangle(x, y, over=0.0, under=90.0, confidence=0.9):
    return Tangle(x, y, confidence, over, under, "N", 0)


def truth(x, y, over_angle=0.0, under_angle=90.0, over=1, under=2):
    return {
        "x": x,
        "y": y,
        "over": over,
        "under": under,
        "over_angle_deg": over_angle,
        "under_angle_deg": under_angle,
        "self": over == under,
    }


# --- matching -----------------------------------------------------------------------------------


def test_radius_scales_with_the_image_diagonal():
    assert M.match_radius_px(640, 480) == pytest.approx(20.0)
    assert M.match_radius_px(1280, 960) == pytest.approx(40.0)
    assert M.match_radius_px(1280, 720, 20.0) == pytest.approx(20.0 * math.hypot(1280, 720) / 800)
    assert M.match_radius_px(640, 480, 5.0) == pytest.approx(5.0)


def test_assignment_is_optimal_on_random_matrices():
    rng = np.random.default_rng(7)
    for _ in range(60):
        n, m = (int(v) for v in rng.integers(1, 5, 2))
        cost = rng.integers(0, 30, (n, m)).astype(float)
        pairs = M.assign(cost)
        assert len(pairs) == min(n, m)
        assert len({i for i, _ in pairs}) == len({j for _, j in pairs}) == len(pairs)
        if n <= m:
            best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(m), n))
        else:
            best = min(sum(cost[p[j], j] for j in range(m)) for p in itertools.permutations(range(n), m))
        assert sum(cost[i, j] for i, j in pairs) == pytest.approx(best)


def test_matching_finds_more_pairs_than_greedy_would():
    # greedy-by-distance would pair truth 1 with tangle 0 (4 px) and leave truth 0 with
    # tangle 1 20 px away, beyond the radius: one pair. The optimal matching has two.
    truths = [(0.0, 0.0), (12.0, 0.0)]
    tangles = [(8.0, 0.0), (20.0, 0.0)]
    got = M.match(truths, tangles, radius=10.0)
    assert [(m.truth, m.tangle) for m in got] == [(0, 0), (1, 1)]
    assert [m.distance for m in got] == pytest.approx([8.0, 8.0])


def test_matching_is_one_to_one_and_respects_the_radius():
    truths = [(100.0, 100.0)]
    two_near = [(103.0, 100.0), (100.0, 105.0)]
    got = M.match(truths, two_near, radius=10.0)
    assert len(got) == 1 and got[0].tangle == 0  # the nearer one
    assert M.match(truths, [(110.0, 100.0)], radius=10.0)[0].distance == pytest.approx(10.0)  # on the rim
    assert M.match(truths, [(110.5, 100.0)], radius=10.0) == []
    assert M.match([], two_near, 10.0) == [] and M.match(truths, [], 10.0) == []


# --- over / under -------------------------------------------------------------------------------


def test_angle_difference_is_modulo_180():
    assert M.angle_diff_deg(10, 170) == pytest.approx(20)
    assert M.angle_diff_deg(0, 90) == pytest.approx(90)
    assert M.angle_diff_deg(5, 185) == pytest.approx(0)


def test_top_correct_compares_the_over_angle_with_both_true_angles():
    c = truth(0, 0, over_angle=30.0, under_angle=120.0)
    assert M.top_correct(tangle(0, 0, over=35.0, under=125.0), c) is True
    assert M.top_correct(tangle(0, 0, over=118.0, under=28.0), c) is False
    assert M.top_correct(tangle(0, 0, over=208.0, under=0.0), c) is True  # 208 = 28 mod 180
    # the over angle is halfway (75 deg from both): the under angle decides
    assert M.top_correct(tangle(0, 0, over=75.0, under=118.0), c) is True
    assert M.top_correct(tangle(0, 0, over=75.0, under=32.0), c) is False


def test_top_is_unknown_for_unlabelled_self_crossings():
    c = {"x": 0, "y": 0, "over": None, "under": None, "over_angle_deg": None, "under_angle_deg": None, "self": True}
    assert M.top_correct(tangle(0, 0), c) is None
    assert not M.top_known(c)


# --- counts -------------------------------------------------------------------------------------


def test_eq6_reproduces_the_papers_table_2():
    c = M.Counts(tp=479, tn=270, fp=175, fn=75)
    assert c.accuracy == pytest.approx(0.749, abs=1e-3)  # the table sums to 0.999
    assert c.precision == pytest.approx(479 / 654)
    assert c.recall == pytest.approx(479 / 554)
    assert c.f1 == pytest.approx(2 * 479 / (2 * 479 + 175 + 75))
    j = c.to_json()
    assert j["fractions"]["tp"] == pytest.approx(0.4795, abs=1e-4)
    assert M.Counts().accuracy is None and M.Counts().f1 is None


def test_window_counts_on_a_two_by_two_grid():
    boxes = [(0, 0, 10, 10), (10, 0, 20, 10), (0, 10, 10, 20), (10, 10, 20, 20)]
    truths = [(5, 5), (15, 15)]
    tangles = [(6, 4), (15, 5)]
    c = M.window_counts(truths, tangles, boxes)
    # (0,0): both -> TP; (10,0): tangle only -> FP; (0,10): none -> TN; (10,10): truth only -> FN
    assert (c.tp, c.fp, c.tn, c.fn) == (1, 1, 1, 1)
    # a point on a shared border belongs to the window it starts (half-open boxes)
    c = M.window_counts([(10, 5)], [], boxes)
    assert (c.tp, c.fn, c.tn) == (0, 1, 3)
    overlapping = [(0, 0, 20, 20), (5, 5, 25, 25)]
    assert M.window_counts([(10, 10)], [(10, 10)], overlapping).tp == 2


# --- one image ----------------------------------------------------------------------------------


def test_score_image_counts_hits_misses_false_tangles_and_wrong_tops():
    truths = [truth(100, 100, 0, 90), truth(300, 100, 45, 135), truth(500, 400, 10, 80)]
    tangles = [
        tangle(104, 97, over=2, under=88, confidence=0.9),  # hit, right top, 5 px off
        tangle(300, 110, over=130, under=40, confidence=0.6),  # hit, wrong top, 10 px off
        tangle(50, 400, confidence=0.3),  # false
    ]
    s = M.score_image(truths, tangles, 640, 480, 20.0)
    assert [(m.truth, m.tangle) for m in s.matches] == [(0, 0), (1, 1)]
    assert s.missed == [2] and s.false == [2]
    assert s.tops == [True, False]
    assert [m.truth for m in s.wrong_top] == [1]
    assert s.position_errors == pytest.approx([5.0, 10.0])
    c = s.crossing
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 1, 0)
    strict = s.crossing_with_top
    assert (strict.tp, strict.fp, strict.fn) == (1, 2, 2)
    assert (s.image.tp, s.image.tn) == (1, 0)
    assert s.errors == 3
    assert s.right == [True, False, False]
    assert s.confidences == pytest.approx([0.9, 0.6, 0.3])


def test_radius_grows_on_large_images():
    truths = [truth(100, 100)]
    far = [tangle(130, 100)]  # 30 px: beyond 20 px at 640x480, within 36.7 px at 1280x720
    assert M.score_image(truths, far, 640, 480).matches == []
    assert len(M.score_image(truths, far, 1280, 720).matches) == 1


def test_clean_image_is_a_true_negative_and_false_alarm_is_not():
    clean = M.score_image([], [], 640, 480)
    assert (clean.crossing.tn, clean.crossing.total) == (1, 1)
    assert (clean.image.tn, clean.image.total) == (1, 1)
    alarm = M.score_image([], [tangle(10, 10)], 640, 480)
    assert (alarm.crossing.tn, alarm.crossing.fp) == (0, 1)
    assert (alarm.image.fp, alarm.image.tn) == (1, 0)
    missed = M.score_image([truth(10, 10)], [], 640, 480)
    assert (missed.image.fn, missed.crossing.fn, missed.crossing.tn) == (1, 1, 0)


# --- confidence ---------------------------------------------------------------------------------


def test_calibration_bins_hold_the_fraction_right():
    conf = [0.05, 0.15, 0.15, 0.95, 1.0]
    right = [False, True, False, True, True]
    rows = M.calibration(conf, right, [0.0, 0.1, 0.2, 1.0])
    assert [r["n"] for r in rows] == [1, 2, 2]  # 1.0 falls in the last, closed bin
    assert [r["right"] for r in rows] == [0.0, 0.5, 1.0]
    assert rows[1]["mean_confidence"] == pytest.approx(0.15)
    # |0 - .05| * 1 + |.5 - .15| * 2 + |1 - .975| * 2, over 5
    assert M.expected_calibration_error(rows) == pytest.approx((0.05 + 0.7 + 0.05) / 5)


def test_roc_auc_says_whether_confidence_separates_right_from_wrong():
    assert M.roc_auc([0.9, 0.8, 0.2, 0.1], [True, True, False, False]) == pytest.approx(1.0)
    assert M.roc_auc([0.1, 0.2, 0.8, 0.9], [True, True, False, False]) == pytest.approx(0.0)
    assert M.roc_auc([0.5, 0.5], [True, False]) == pytest.approx(0.5)
    # right at .9 and .3 vs wrong at .5: one of two pairs ordered right
    assert M.roc_auc([0.9, 0.3, 0.5], [True, True, False]) == pytest.approx(0.5)
    assert M.roc_auc([0.9], [True]) is None


def test_quantile_edges_split_into_equal_counts():
    edges = M.quantile_edges([0.1, 0.2, 0.3, 0.4], 2)
    assert edges == pytest.approx([0.1, 0.25, 0.4])
    assert M.quantile_edges([0.7, 0.7], 4) == pytest.approx([0.7, 0.7])
    assert [r["n"] for r in M.calibration([0.7, 0.7], [1, 0], [0.7, 0.7])] == [2]


# --- totals -------------------------------------------------------------------------------------


def test_summarize_adds_images_up():
    a = M.score_image(
        [truth(100, 100), truth(300, 300, 45, 135)],
        [tangle(102, 100), tangle(300, 303, over=135, under=45)],
        640,
        480,
        boxes=[(0, 0, 200, 200), (200, 200, 400, 400), (400, 0, 600, 200)],
    )
    b = M.score_image([], [], 640, 480, boxes=[(0, 0, 200, 200)])
    c = M.score_image(
        [truth(50, 50, over=None, under=None, over_angle=None, under_angle=None)],
        [tangle(55, 50), tangle(400, 400, confidence=0.1)],
        640,
        480,
    )
    s = M.summarize([a, b, c])
    assert (s["images"], s["true_crossings"], s["tangles"]) == (3, 3, 4)
    pc = s["per_crossing"]
    assert (pc["tp"], pc["tn"], pc["fp"], pc["fn"]) == (3, 1, 1, 0)
    assert pc["accuracy"] == pytest.approx(4 / 5)
    assert s["over_under"] == {"matched_with_known_top": 2, "correct": 1, "accuracy": 0.5}
    assert s["per_crossing_with_top"]["tp"] == 2  # the unknown top still counts
    pw = s["per_window"]
    assert (pw["tp"], pw["tn"]) == (2, 2)
    assert s["per_image"]["tp"] == 2 and s["per_image"]["tn"] == 1
    assert s["position_error_px"]["median"] == pytest.approx(3.0)
    assert s["confidence"]["tangles"] == 4 and s["confidence"]["right"] == 2
    assert sum(r["n"] for r in s["confidence"]["bins"]) == 4
