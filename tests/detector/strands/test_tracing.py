"""Strands traced through their crossings (`detector.strands.tracing`), on drawn tubes with exact truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import detector
from detector import Params
from detector.result import Tangle
from detector.strands.skeleton import build_graph, distance_to_background
from detector.strands.tracing import (
    STEP_PX,
    STRAND_FEATURES,
    Strand,
    nearest_candidates,
    printed_lines,
    trace_strands,
    wire_confidence,
)
from detector.trace import Recorder
from helpers import demo_scene, synth_image, x_crossing
from tangle_viz.report import result_record
from tangle_viz.scenes import knots


def _direction_at(strand, arc):
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(strand.points, axis=0).T))])
    i = int(np.argmin(np.abs(s - arc)))
    d = strand.points[min(i + 3, len(s) - 1)] - strand.points[max(i - 3, 0)]
    return math.degrees(math.atan2(d[1], d[0])) % 180.0


def _angle_gap(a, b):
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


@pytest.fixture(scope="module")
def x_result():
    return detector.detect(x_crossing().image)


def test_two_straight_tubes_give_two_strands_with_the_right_one_on_top(x_result):
    scene = x_crossing()
    (t,) = x_result.tangles
    assert len(x_result.strands) == 2
    assert {t.over_strand, t.under_strand} == {0, 1}
    over = x_result.strands[t.over_strand]
    ((ti, on_top, arc),) = over.crossings
    assert ti == 0 and on_top
    # the strand named on top runs along the drawn top strand's direction
    assert _angle_gap(_direction_at(over, arc), scene.crossings[0].over_angle_deg) < 10
    for s in x_result.strands:
        assert not s.closed and len(s.ends) == 2
        assert s.length_px == pytest.approx(360, abs=40)  # the drawn length, less the rounded tips
        gaps = np.hypot(*np.diff(s.points, axis=0).T)
        assert gaps.max() <= STEP_PX + 0.01 and gaps.min() > 0.5 * STEP_PX


def test_every_tangle_is_on_both_its_strands_once_over_once_under():
    r = detector.detect(demo_scene().image)
    assert len(r.strands) == 3
    for ti, t in enumerate(r.tangles):
        assert t.over_strand != t.under_strand
        assert (ti, True) in [(c, o) for c, o, _ in r.strands[t.over_strand].crossings]
        assert (ti, False) in [(c, o) for c, o, _ in r.strands[t.under_strand].crossings]
    for s in r.strands:  # in order along the strand
        arcs = [a for _, _, a in s.crossings]
        assert arcs == sorted(arcs)


def test_a_strand_crossing_itself_passes_its_crossing_twice():
    scene, _ = knots.scene("curl")
    r = detector.detect(scene.image)
    (t,) = r.tangles
    (s,) = r.strands
    assert t.over_strand == t.under_strand == 0
    assert sorted(o for _, o, _ in s.crossings) == [False, True]
    assert [c for c, _, _ in s.crossings] == [0, 0]
    arc_over = next(a for _, o, a in s.crossings if o)
    assert _angle_gap(_direction_at(s, arc_over), scene.crossings[0].over_angle_deg) < 12


def test_a_closed_ring_has_no_ends_and_the_line_over_it_is_on_top_twice():
    scene, _ = knots.scene("ring_and_line")
    r = detector.detect(scene.image)
    ring = [s for s in r.strands if s.closed]
    line = [s for s in r.strands if not s.closed]
    assert len(ring) == 1 and len(line) == 1 and ring[0].ends == ()
    assert ring[0].length_px == pytest.approx(2 * math.pi * 110, rel=0.1)
    assert len(r.tangles) == 2
    assert all(t.over_strand == line[0].id and t.under_strand == ring[0].id for t in r.tangles)


def test_a_gap_the_skeleton_left_is_jumped_when_the_ends_face_each_other():
    mask = np.zeros((120, 300), bool)
    cv2.line(mask.view(np.uint8), (20, 60), (130, 60), 1, 9)
    cv2.line(mask.view(np.uint8), (160, 60), (280, 60), 1, 9)  # a 30 px gap, about 3 tube widths
    cv2.line(mask.view(np.uint8), (20, 10), (120, 10), 1, 9)  # parallel, not facing anything
    radius = distance_to_background(mask)
    skel = np.zeros_like(mask)
    skel[60, 20:131] = skel[60, 160:281] = skel[10, 20:121] = True
    tr = trace_strands(build_graph(skel), [], {}, radius, 9.0, Params())
    lengths = sorted(round(s.length_px) for s in tr.strands)
    assert lengths == [100, 260]  # the two pieces joined across the gap (and its 30 px), the other alone
    assert len(tr.gaps) == 1


def _two_pieces():
    """A long tube (260 px) and a short one (60 px), 9 px wide, apart: mask, skeleton, radius."""
    mask = np.zeros((200, 300), bool)
    cv2.line(mask.view(np.uint8), (20, 60), (280, 60), 1, 9)
    cv2.line(mask.view(np.uint8), (120, 150), (180, 150), 1, 9)
    skel = np.zeros_like(mask)
    skel[60, 20:281] = skel[150, 120:181] = True
    return mask, skel, distance_to_background(mask)


def test_a_strand_crossing_nothing_is_not_reported_where_it_is_unlikely_a_wire():
    mask, skel, radius = _two_pieces()
    prob = np.zeros(mask.shape, np.float32)
    prob[40:80] = 0.95  # the long tube: the network sure it is a wire; the short one: 0
    tr = trace_strands(build_graph(skel), [], {}, radius, 9.0, Params(), prob=prob)
    ((kept,), (gone,)) = tr.strands, tr.dropped
    assert round(kept.length_px) == 260 and kept.id == 0 and kept.wire_confidence > 0.9
    assert round(gone.length_px) == 60 and gone.id == -1 and gone.wire_confidence < 0.05
    assert set(gone.features) == set(STRAND_FEATURES) and gone.features["p_wire"] == 0.0
    assert gone.wire_confidence == wire_confidence(gone.features)
    # at 0 every strand is reported; with no P(wire) (an external mask) every strand is a wire
    every = trace_strands(build_graph(skel), [], {}, radius, 9.0, Params(strands_min_strand_confidence=0.0), prob=prob)
    assert len(every.strands) == 2 and every.dropped == ()
    blind = trace_strands(build_graph(skel), [], {}, radius, 9.0, Params())
    assert [s.wire_confidence for s in blind.strands] == [1.0, 1.0] and blind.dropped == ()


def test_a_longer_and_surer_strand_is_likelier_a_wire():
    base = {"p_wire": 0.7, "log_widths": math.log(10.0), "width_ratio": 1.0, "width_spread": 0.2}
    p = wire_confidence(base)
    assert wire_confidence({**base, "p_wire": 0.9}) > p
    assert wire_confidence({**base, "log_widths": math.log(30.0)}) > p
    assert wire_confidence({**base, "width_ratio": 0.3}) < p  # much thinner than the tubes: a printed line
    assert wire_confidence({**base, "width_spread": 1.0}) < p  # its width all over the place


def test_a_printed_line_on_a_photo_floor_is_traced_but_not_reported():
    # photo development image 4 (seed 1): two wires on a foliage print, and a thin white printed
    # line crossing the floor, which the mask keeps in three pieces; before round 27 of issue 16
    # they were three more strands (five for two wires)
    pytest.importorskip("skimage")  # `synth --backgrounds photo` draws from its photographs too
    img, truth = synth_image(60, 1, 4, backgrounds="photo")
    rec = Recorder()
    r = detector.detect(img, trace=rec)
    (ev,) = rec.of("strands")
    assert len(r.strands) == len(truth["strands"]) == 2 and all(s.wire_confidence > 0.9 for s in r.strands)
    assert len(ev["dropped"]) == 3 and all(s.wire_confidence < 0.2 and not s.crossings for s in ev["dropped"])
    every = detector.detect(img, Params(strands_min_strand_confidence=0.0))
    assert len(every.strands) == 5
    assert [(t.x, t.y, t.confidence) for t in every.tangles] == [(t.x, t.y, t.confidence) for t in r.tangles]


def test_with_an_external_mask_every_strand_is_taken_as_a_wire():
    scene = x_crossing()
    r = detector.detect(scene.image, mask=scene.owner >= 0)
    assert len(r.strands) == 2 and [s.wire_confidence for s in r.strands] == [1.0, 1.0]


def test_paper_tangles_are_attached_to_the_nearest_traced_crossing():
    r = detector.detect(x_crossing().image, method="paper")
    assert len(r.strands) == 2
    attached = [t for t in r.tangles if t.over_strand is not None]
    assert attached and all({t.over_strand, t.under_strand} == {0, 1} for t in attached)


def test_nearest_candidates_take_the_strand_nearer_the_over_angle():
    class Axis:
        def __init__(self, a):
            self.a = a

        def angle_deg(self, u):
            return self.a

    class Cand:
        def __init__(self, x, y, a, b):
            self.x, self.y, self.strands, self.u = x, y, (Axis(a), Axis(b)), (0.0, 0.0)

    tangles = [Tangle(10, 10, 0.9, 95, 5, "N", 0), Tangle(200, 10, 0.9, 0, 90, "N", 0)]
    cands = [Cand(12, 9, 0, 90), Cand(100, 100, 0, 90)]
    assert nearest_candidates(tangles, cands, 20) == {0: (0, 1)}  # the far tangle has no candidate


def test_the_json_gains_strands_groups_and_each_tangle_its_strands(x_result):
    rec = result_record("x.png", x_result, Params(), 1.0)
    (t,) = rec["tangles"]
    assert {"x", "y", "confidence", "over_angle_deg", "pass", "window"} <= set(t)  # the old keys stay
    assert (t["over_strand"], t["under_strand"]) in ((0, 1), (1, 0))
    s = rec["strands"][0]
    assert set(s) == {"id", "points", "length_px", "ends", "crossings", "wire_confidence"}
    assert 0.5 < s["wire_confidence"] <= 1.0
    assert s["crossings"][0]["tangle"] == 0 and isinstance(s["crossings"][0]["over"], bool)
    (g,) = rec["groups"]
    assert g["strands"] == [0, 1] and g["crossings"] == 1


def test_results_with_strands_compare_by_value(x_result):
    again = detector.detect(x_crossing().image)
    assert again == x_result  # the strands' point arrays are compared as arrays
    moved = detector.detect(np.ascontiguousarray(x_crossing().image[:, ::-1]))
    assert moved.strands != x_result.strands


def test_a_printed_line_is_a_thin_strand_unlikely_a_wire():
    def strand(sid, pc, width_ratio):
        f = {} if width_ratio is None else {"width_ratio": width_ratio}
        return Strand(sid, np.zeros((2, 2)), 50.0, False, (), pc, f)

    strands = [
        strand(0, 0.2, 0.5),
        strand(1, 0.6, 0.5),
        strand(2, 0.2, 1.0),
        strand(3, 0.2, None),
        strand(4, 0.29, 0.79),
    ]
    assert printed_lines(strands, Params()) == {0, 4}  # thin and unsure; not a sure one, a wide one, or with no P(wire)
    assert printed_lines(strands, Params(strands_thin_strand_confidence=0.7)) == {0, 1, 4}
    assert printed_lines(strands, Params(strands_thin_strand_confidence=0.0)) == set()
