"""The strand measurements of `tangle_viz.evaluation.metrics` (issue 17) on hand-made results."""

from __future__ import annotations

import numpy as np

from tangle_viz.evaluation import metrics as M


def _strand(sid, points):
    return {"id": sid, "points": points}


def test_strands_map_to_the_wire_most_of_their_points_lie_on():
    labels = np.zeros((50, 100), np.uint8)
    labels[10, :] = 1
    labels[30, :] = 2
    strands = [
        _strand(0, [[x, 10] for x in range(0, 100, 5)]),
        _strand(1, [[x, 30] for x in range(0, 60, 5)] + [[70, 10]]),
    ]
    assert M.strand_labels(strands, labels) == {0: 1, 1: 2}


def test_identity_at_crossings_counts_same_or_two_the_pair_and_the_top():
    truth = [
        {"x": 10, "y": 10, "over": 1, "under": 2, "strands": (1, 2), "self": False},
        {"x": 50, "y": 10, "over": None, "under": None, "strands": (1,), "self": True},
        {"x": 90, "y": 10, "over": 2, "under": 1, "strands": (2, 1), "self": False},
    ]
    tangles = [
        {"x": 11, "y": 10, "over_strand": 0, "under_strand": 1},  # right: 0 is wire 1, on top
        {"x": 50, "y": 11, "over_strand": 0, "under_strand": 0},  # right: a self-crossing
        {"x": 90, "y": 9, "over_strand": 0, "under_strand": 1},  # the right pair, the wrong one on top
    ]
    got = M.strand_identity(truth, tangles, {0: 1, 1: 2}, radius=5)
    assert got == dict(crossings=3, matched=3, same_or_two=3, pair=3, top=1, top_known=2)
    tangles[1] = {"x": 50, "y": 11, "over_strand": 0, "under_strand": 1}  # split a self-crossing in two
    assert M.strand_identity(truth, tangles, {0: 1, 1: 2}, radius=5)["same_or_two"] == 2


def test_a_strand_that_switches_wires_is_not_traced_end_to_end():
    owner = np.zeros((50, 200), np.uint8)
    owner[10, :] = 1
    owner[30, :] = 2
    straight = _strand(0, [[x, 10] for x in range(0, 200, 5)])
    switch = _strand(1, [[x, 10] for x in range(0, 100, 5)] + [[x, 30] for x in range(100, 200, 5)])
    crossing = _strand(2, [[x, 30] for x in range(0, 200, 5) if not 80 <= x < 100] + [[90, 10]] * 4)
    assert M.strands_end_to_end([straight, switch, crossing], owner) == (2, 3)


def test_verdicts_need_one_group_with_the_truth_s_verdict_and_knot():
    trefoil = {"verdict": "knotted", "knot": "trefoil"}
    assert M.verdict_right([{"crossings": 3, "verdict": "knotted", "knot": "trefoil"}], trefoil)
    assert not M.verdict_right([{"crossings": 3, "verdict": "unknotted", "knot": None}], trefoil)
    assert not M.verdict_right([{"crossings": 2, "verdict": "knotted", "knot": "trefoil"}] * 2, trefoil)
    assert M.verdict_right([{"crossings": 0, "verdict": "free", "knot": None}], {"verdict": "free"})


def test_strand_totals_add_up_the_rows():
    rows = [
        {
            "strands": {
                "n_strands": 2,
                "n_wires": 2,
                "matched": 1,
                "same_or_two": 1,
                "pair": 1,
                "top": 1,
                "top_known": 1,
                "end_to_end": 2,
                "verdict_right": True,
            }
        },
        {
            "strands": {
                "n_strands": 3,
                "n_wires": 2,
                "matched": 2,
                "same_or_two": 1,
                "pair": 0,
                "top": 0,
                "top_known": 2,
                "end_to_end": 2,
                "verdict_right": False,
            }
        },
        {"error": "unreadable"},
    ]
    t = M.strand_totals(rows)
    assert (t["images"], t["count_right"], t["count_rate"]) == (2, 1, 0.5)
    # the second image's wires show three pieces (one leaves the picture and comes back): right too
    rows[1]["strands"]["n_pieces"] = 3
    assert M.strand_totals(rows)["count_right"] == 2
    assert (t["same_or_two_rate"], t["pair_rate"], t["top_rate"]) == (round(2 / 3, 4), round(1 / 3, 4), round(1 / 3, 4))
    assert (t["end_to_end"], t["strands"], t["verdict_rate"]) == (4, 5, 0.5)


def test_a_plan_move_is_allowed_when_the_truth_has_its_crossing_nearest_that_end():
    truth = [{"x": 10, "y": 0}, {"x": 20, "y": 0}, {"x": 30, "y": 0}]
    tangles = [{"x": 30, "y": 0}, {"x": 10, "y": 0}, {"x": 20, "y": 0}]  # tangle k -> truth (2, 0, 1)[k]
    truth_gauss = {"1": "O0 U1 O2 U0 O1 U2"}  # an overhand knot, from wire 1's first point
    # traced the other way round: tangle codes reversed against the truth's
    group = {"gauss": {0: "U0 O2 U1 O0 U2 O1"}, "plan": [{"strand": 0, "end": 1, "crossing": 1}]}
    assert M.plan_moves_valid([group], tangles, {0: 1}, truth, truth_gauss, 3) == (1, 1)  # its last = truth's first
    group["plan"] = [{"strand": 0, "end": 0, "crossing": 1}]  # truth crossing 0 is not nearest that end
    assert M.plan_moves_valid([group], tangles, {0: 1}, truth, truth_gauss, 3) == (0, 1)
    group["plan"] = [{"strand": 0, "end": 1, "crossing": 1}, {"strand": 0, "end": 1, "crossing": 2}]
    assert M.plan_moves_valid([group], tangles, {0: 1}, truth, truth_gauss, 3) == (2, 2)  # then truth 1
