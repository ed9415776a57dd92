"""One tangle per crossing: merging the window decisions of the eight passes."""

import random

import numpy as np
import pytest

from detector.common.compass import DIRECTIONS
from detector.paper.merge import Vote, merge
from detector.result import Tangle


def _vote(x, y, conf=0.9, d="N", window=0, over=30.0, under=120.0):
    return Vote(float(x), float(y), conf, over, under, d, window)


def _around(cx, cy, passes, spread=6.0, seed=0):
    rng = np.random.default_rng(seed)
    votes = []
    for k, d in enumerate(passes):
        for j in range(3):
            dx, dy = rng.uniform(-spread, spread, 2)
            votes.append(
                _vote(cx + dx, cy + dy, float(rng.uniform(0.5, 0.95)), d, 10 * k + j, over=30.0 + k, under=120.0 - k)
            )
    return votes


def test_votes_around_one_crossing_merge_to_one_tangle():
    votes = _around(100, 80, ("E", "N", "SW", "N"))
    (t,) = merge(votes, radius=24, min_passes=1, order=DIRECTIONS)
    assert isinstance(t, Tangle)
    assert t.passes == ("N", "E", "SW")  # each pass once, in the order of the eight passes
    assert t.votes == len(votes)
    best = max(votes, key=lambda v: v.confidence)
    assert (t.confidence, t.pass_name, t.window) == (best.confidence, best.pass_name, best.window)
    assert (t.over_angle_deg, t.under_angle_deg) == (best.over_angle_deg, best.under_angle_deg)
    w = np.array([v.confidence for v in votes])
    xy = np.array([(v.x, v.y) for v in votes])
    assert (t.x, t.y) == pytest.approx(tuple((xy * w[:, None]).sum(0) / w.sum()))
    assert abs(t.x - 100) < 6 and abs(t.y - 80) < 6


def test_two_distant_crossings_stay_apart_sorted_top_to_bottom():
    votes = _around(300, 300, ("N", "E", "S"), seed=1) + _around(100, 50, ("NE", "W", "NW"), seed=2)
    a, b = merge(votes, radius=24, min_passes=1, order=DIRECTIONS)
    assert (round(a.x), round(a.y)) == pytest.approx((100, 50), abs=6)
    assert (round(b.x), round(b.y)) == pytest.approx((300, 300), abs=6)
    assert a.passes == ("NE", "W", "NW") and b.passes == ("N", "E", "S")
    assert a.votes == b.votes == 9


def test_single_linkage_chains_neighbours():
    votes = [_vote(0, 0, d="N"), _vote(20, 0, d="E"), _vote(40, 0, d="S")]  # ends 40 apart
    assert len(merge(votes, radius=24, order=DIRECTIONS)) == 1
    assert len(merge(votes, radius=19, order=DIRECTIONS)) == 3


def test_min_passes_drops_groups_seen_by_too_few_passes():
    crossing = _around(200, 200, ("N", "NE", "E"))
    fluke = [_vote(50, 50, 0.99, "W", 1), _vote(52, 51, 0.98, "W", 2), _vote(49, 53, 0.97, "W", 3)]
    kept = merge(crossing + fluke, radius=24, min_passes=2, order=DIRECTIONS)
    assert len(kept) == 1 and kept[0].passes == ("N", "NE", "E")
    assert len(merge(crossing + fluke, radius=24, min_passes=1, order=DIRECTIONS)) == 2
    assert merge(crossing + fluke, radius=24, min_passes=4, order=DIRECTIONS) == ()


def test_no_votes_no_tangles():
    assert merge([], radius=24, min_passes=1, order=DIRECTIONS) == ()


def test_deterministic_and_independent_of_vote_order():
    votes = _around(100, 80, ("N", "E", "S"), seed=4) + _around(400, 90, ("SE", "W", "NW"), seed=5)
    first = merge(votes, radius=24, min_passes=2, order=DIRECTIONS)
    assert merge(list(votes), radius=24, min_passes=2, order=DIRECTIONS) == first
    shuffled = list(votes)
    random.Random(7).shuffle(shuffled)
    again = merge(shuffled, radius=24, min_passes=2, order=DIRECTIONS)
    assert len(again) == len(first) == 2
    for a, b in zip(first, again):
        assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-9)
        assert (a.confidence, a.pass_name, a.window, a.passes, a.votes) == (
            b.confidence,
            b.pass_name,
            b.window,
            b.passes,
            b.votes,
        )


def test_ties_go_to_the_earliest_decision():
    votes = [_vote(10, 10, 0.8, "E", 5, over=1.0), _vote(12, 10, 0.8, "N", 9, over=2.0)]
    (t,) = merge(votes, radius=24, order=DIRECTIONS)
    assert (t.pass_name, t.window, t.over_angle_deg) == ("E", 5, 1.0)
    assert (t.x, t.y) == pytest.approx((11.0, 10.0))


def test_tangle_json_names_the_pass():
    (t,) = merge(_around(10, 10, ("N", "S")), radius=24, order=DIRECTIONS)
    j = t.to_json()
    assert j["pass"] == t.pass_name and "pass_name" not in j
    assert j["passes"] == ["N", "S"]
