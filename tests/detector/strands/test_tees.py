"""Crossings whose wire below is lost on one side of the wire on top (detector/strands/tees.py)."""

import cv2
import numpy as np
import pytest

import detector
from detector import Params
from detector.strands import tees
from detector.trace import Recorder

FLOOR, BLUE, RED = (200, 200, 200), (200, 90, 30), (40, 40, 200)


def _tee_scene(lost=FLOOR) -> np.ndarray:
    """A blue wire on top from left to right; below it a red one from the bottom up, which is red
    below the blue wire and `lost` above it (the floor's colour: it is gone from the picture)."""
    img = np.full((480, 640, 3), FLOOR, np.uint8)
    cv2.line(img, (330, 470), (310, 10), lost, 14)
    cv2.line(img, (330, 470), (320, 240), RED, 14)
    cv2.line(img, (20, 250), (620, 230), BLUE, 16)
    return img


def _tees(img, params=None):
    rec = Recorder()
    result = detector.detect(img, params or Params(), trace=rec)
    return result, rec.of("junctions")[0]["tees"]


def _angle_gap(a, b):
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def test_a_t_junction_is_read_as_the_wire_that_runs_on_over_the_stem():
    result, (tee,) = _tees(_tee_scene(), Params(min_crossing_confidence=0.0, strands_tee_confidence=0.0))
    assert np.hypot(tee.x - 320, tee.y - 240) < 3  # where the stem's line meets the blue wire's
    assert _angle_gap(tee.over_angle_deg, 178.1) < 3 and _angle_gap(tee.under_angle_deg, 92.5) < 3
    assert tee.kept and tee.features["mid_margin"] > 0.5  # the middle is blue: the wire that runs on is on top
    assert tee.over_angle_deg == tee.runs_on_deg and 0.5 < tee.confidence <= 1.0
    (t,) = result.tangles  # reported as a tangle: the wire that runs on is on top
    assert (t.x, t.y, t.over_angle_deg, t.crossing_confidence) == (
        tee.x,
        tee.y,
        tee.over_angle_deg,
        tee.crossing_confidence,
    )
    # the stretch sought runs from the blue wire's rim up the stem's line
    (x0, y0), (x1, y1) = tee.sought
    assert 240 - 30 < y0 < 240 - 8 and y1 < y0 - 25 and abs(x1 - 320) < 6
    # ... and not reported below `min_crossing_confidence` or `strands_tee_confidence`
    result, (tee,) = _tees(_tee_scene(), Params(min_crossing_confidence=1.0, strands_tee_confidence=0.0))
    assert not tee.kept and "below min_crossing_confidence" in tee.why and result.tangles == ()
    result, (tee,) = _tees(_tee_scene(), Params(min_crossing_confidence=0.0, strands_tee_confidence=1.0))
    assert not tee.kept and "below strands_tee_confidence" in tee.why and result.tangles == ()
    assert _tees(_tee_scene(), Params(strands_tee_confidence=1.01))[1] == []  # turned off


def test_what_is_measured_beyond_the_wire_on_top_follows_how_much_of_the_lost_wire_shows():
    measured = [_tees(_tee_scene(lost))[1][0].features for lost in (FLOOR, (185, 185, 195), (150, 150, 190))]
    for name in ("beyond_floor", "beyond_edge", "edge_ratio", "swap"):  # rise as the lost wire shows
        assert measured[0][name] < measured[1][name] < measured[2][name], name
    assert measured[0]["beyond_stem"] > measured[1]["beyond_stem"] > measured[2]["beyond_stem"]
    f = measured[0]
    assert f["beyond_mask"] == 0.0 and f["inside"] == 1.0 and f["through_width_ratio"] < 0.1
    assert f["angle"] > 80 and f["bend"] < 10 and f["net"] == 0.0 and f["agreement"] == 1.0


def test_a_junction_where_no_wire_runs_on_or_the_stem_runs_along_is_no_tee():
    _, (tee,) = _tees(_tee_scene(), Params(strands_max_bend_deg=2.0))
    assert not tee.kept and "no wire runs on" in tee.why
    _, (tee,) = _tees(_tee_scene(), Params(strands_min_angle_deg=89.0))
    assert not tee.kept and "the stem meets" in tee.why


def test_two_tees_of_one_crossing_are_reported_once():
    a = tees.Tee(100.0, 100.0, True, "", 0.0, 90.0, 0.9, 0.8, ((0, 0), (1, 1)), 0.0, {})
    b = tees.Tee(110.0, 100.0, True, "", 0.0, 90.0, 0.9, 0.6, ((0, 0), (1, 1)), 0.0, {})
    c = tees.Tee(200.0, 100.0, True, "", 0.0, 90.0, 0.9, 0.5, ((0, 0), (1, 1)), 0.0, {})
    out = tees._one_each([b, a, c], 20.0)
    assert [t.kept for t in out] == [False, True, True] and "likelier T-junction" in out[0].why


def test_a_tee_beside_rejected_candidates_only_is_judged_as_a_crossing():
    def beside(x, pc):
        why = "1.0 tube widths from a crossing candidate (< 2): that crossing again"
        return tees.Tee(x, 100.0, False, why, 0.0, 90.0, 0.9, pc, ((0, 0), (1, 1)), 0.0, {}, judged=False, beside=True)

    width = 10.0  # APART: 20 px
    a, b, c, d = beside(100.0, 0.8), beside(110.0, 0.9), beside(200.0, 0.4), beside(300.0, 0.9)
    away = tees.Tee(400.0, 100.0, False, "P(real crossing) = 0.90: ...", 0.0, 90.0, 0.9, 0.9, ((0, 0), (1, 1)), 0.0, {})
    out = tees.beside_rejected([a, b, c, d, away], [(310.0, 100.0)], width, Params())
    assert [t.kept for t in out] == [False, True, False, False, False]  # b before a: the likelier
    assert out[0].why == a.why and out[3].why == d.why  # a kept crossing beside them: that one again
    assert "0.40: below 0.5, and the candidates beside it too" in out[2].why
    assert out[4] is away  # not beside a candidate: as tees() judged it
    out = tees.beside_rejected([a], [], width, Params(strands_tee_confidence=0.85))
    assert not out[0].kept and "below 0.85" in out[0].why


def test_the_committed_trees_read_the_lost_wire_as_the_monotone_measurements_say():
    model = tees.trees()
    base = _tees(_tee_scene((185, 185, 195)))[1][0].features

    def p(**change):
        x = np.array([float({**base, **change}[n]) for n in tees.FEATURES])
        return tees.crossing.tree_logit(model, x)

    for name, sign in tees.MONOTONE.items():
        values = np.linspace(0, 2 * max(abs(base[name]), 1.0), 9)
        logits = [p(**{name: v}) for v in values]
        assert all(sign * (b - a) >= -1e-12 for a, b in zip(logits, logits[1:])), name


def test_trees_fitted_on_other_features_are_refused(tmp_path):
    import json

    path = tmp_path / "trees.json"
    with open(tees.TREES_PATH) as fh:
        data = json.load(fh)
    data["features"] = data["features"][:-1] + ["something else"]
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="other features"):
        tees.crossing.trees(str(path), tees.FEATURES)


def test_the_recording_shows_each_tee_and_its_verdict(tmp_path):
    from tangle_viz.viz.rrdio import read_entities
    from tangle_viz.viz.stream import write_recording

    path = tmp_path / "tee.rrd"
    write_recording(path, _tee_scene(), Params(strands_min_angle_deg=89.0), method="strands")
    ents = read_entities(path)
    labels = ents["/strands/junctions/tees"][0]["Points2D:labels"]
    assert any("T-junction: the stem meets" in label for label in labels)
    assert "/strands/junctions/tees/sought" in ents


def test_a_t_junctions_crossing_is_traced_on_both_strands():
    result, (tee,) = _tees(_tee_scene(), Params(min_crossing_confidence=0.0, strands_tee_confidence=0.0))
    (t,) = result.tangles
    by_id = {s.id: s for s in result.strands}
    top, stem = by_id[t.over_strand], by_id[t.under_strand]  # the blue wire runs on, on top
    assert top.id != stem.id and top.crossings[0][:2] == (0, True) and len(top.crossings) == 1
    assert abs(top.points[0, 1] - 250) < 6 and abs(top.points[-1, 1] - 230) < 6  # from left to right
    # the red stem ends at the crossing, under: its first end (the one further left), arc 0
    ((ti, over, arc),) = stem.crossings
    assert (ti, over, arc) == (0, False, 0.0) and stem.length_px > 220
    assert np.hypot(*(stem.points[0] - (tee.x, tee.y))) < 1 and stem.points[-1, 1] > 450
    (group,) = result.groups
    assert group.gauss == {top.id: "O0", stem.id: "U0"}


def test_a_t_junctions_crossing_moves_onto_the_gap_where_the_stem_goes_on_past_the_top_wire():
    from detector.strands.skeleton import build_graph, distance_to_background
    from detector.strands.tracing import trace_strands

    mask = np.zeros((200, 300), np.uint8)
    cv2.line(mask, (20, 100), (280, 100), 1, 15)  # the wire on top
    cv2.line(mask, (150, 190), (150, 100), 1, 9)  # the stem, from below up to it
    cv2.line(mask, (150, 80), (150, 10), 1, 9)  # the wire below seen again past it, 20 px on
    skel = np.zeros((200, 300), bool)
    skel[100, 20:281] = skel[101:191, 150] = skel[10:81, 150] = True
    graph = build_graph(skel)
    (c,) = [i for i in range(len(graph.cluster_centres)) if graph.degree(i) == 3]
    at = {}  # the junction's three branches: which end of each lies at it
    for bi, b in enumerate(graph.branches):
        for from_end, end in ((False, b.start), (True, b.end)):
            if end == c:
                at[bi] = from_end
    (stem,) = [bi for bi in at if graph.branches[bi].path[:, 0].min() == 150]
    left, right = sorted((bi for bi in at if bi != stem), key=lambda bi: graph.branches[bi].path[:, 0].min())
    tee = tees.Tee(
        150.0,
        100.0,
        True,
        "",
        0.0,
        90.0,
        0.9,
        0.8,
        ((0, 0), (1, 1)),
        0.0,
        {},
        c,
        ((left, at[left]), (right, at[right]), (stem, at[stem])),
    )
    tr = trace_strands(
        graph, [], {("tee", 0): (0, 0)}, distance_to_background(mask > 0), 9.0, Params(), {("tee", 0): tee}
    )
    by_len = sorted(tr.strands, key=lambda s: s.length_px)
    below, top = by_len
    assert [x[:2] for x in top.crossings] == [(0, True)] and [x[:2] for x in below.crossings] == [(0, False)]
    assert 80 < below.crossings[0][2] < 100 and below.length_px > 170  # joined across the gap, the crossing on it
    assert tr.slots == {("tee", 0): (top.id, below.id)} and len(tr.gaps) == 1


def test_only_a_t_junction_that_passes_the_geometric_tests_is_judged():
    _, (tee,) = _tees(_tee_scene(), Params(strands_max_bend_deg=2.0))
    assert not tee.judged
    _, (tee,) = _tees(_tee_scene(), Params(strands_min_angle_deg=89.0))
    assert not tee.judged
    _, (tee,) = _tees(_tee_scene(), Params(min_crossing_confidence=1.0, strands_tee_confidence=0.0))
    assert tee.judged and not tee.kept  # judged, and not likely enough
