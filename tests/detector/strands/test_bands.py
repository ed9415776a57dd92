"""Crossings inside a band two wires share (detector/strands/bands.py)."""

import math

import cv2
import numpy as np

import detector
from detector import Params
from detector.strands.bands import BAND_CROSSING_CONFIDENCE, busy_confidence, shared_bands
from detector.strands.method import wire_graph
from detector.trace import Recorder
from detector.workspace import DEFAULT

RED, BLUE = (40, 40, 200), (200, 90, 30)


def _shared_band(swapped: bool) -> np.ndarray:
    """A red and a blue wire side by side from the bottom up to (320, 240), where they part: the
    red one to the upper right (they cross: swap sides) or to the upper left (they only touch)."""
    img = np.full((480, 640, 3), 235, np.uint8)
    cv2.line(img, (312, 470), (312, 240), RED, 16)
    cv2.line(img, (328, 470), (328, 240), BLUE, 16)
    left, right = (BLUE, RED) if swapped else (RED, BLUE)
    cv2.line(img, (314, 240), (180, 20), left, 16)
    cv2.line(img, (326, 240), (460, 20), right, 16)
    return img


def test_wires_that_swap_sides_in_a_shared_band_cross_and_those_that_keep_them_touch():
    rec = Recorder()
    crossed = detector.detect(_shared_band(True), trace=rec)
    (band,) = rec.of("junctions")[0]["bands"]
    assert band.kept and band.swap > Params().strands_band_swap
    assert len(crossed.tangles) == 1
    t = crossed.tangles[0]
    assert np.hypot(t.x - 320, t.y - 240) < 20
    assert t.crossing_confidence == BAND_CROSSING_CONFIDENCE and 0.5 <= t.confidence <= 1.0
    rec = Recorder()
    touching = detector.detect(_shared_band(False), trace=rec)
    (band,) = rec.of("junctions")[0]["bands"]
    assert not band.kept and "touch" in band.why and band.swap < 0
    assert touching.tangles == ()
    assert detector.detect(_shared_band(True), Params(strands_band_swap=2.01)).tangles == ()  # turned off


def test_a_band_on_a_busy_floor_is_as_likely_a_crossing_as_its_colours_swap():
    img = _shared_band(True)
    g = wire_graph(img, Params(), None, DEFAULT)
    used = {c for cand in g.candidates for c in cand.clusters}
    (plain,) = shared_bands(img, g.graph, g.radius_map, g.width, used, Params())
    # the wire network asked (a busy floor), and sure of both wires: the same verdict, P by the swap
    (busy,) = shared_bands(img, g.graph, g.radius_map, g.width, used, Params(), np.ones(img.shape[:2], np.float32))
    assert plain.kept and busy.kept and (busy.x, busy.y, busy.swap) == (plain.x, plain.y, plain.swap)
    assert plain.crossing_confidence == BAND_CROSSING_CONFIDENCE >= Params().min_crossing_confidence
    assert busy.crossing_confidence == busy_confidence(busy.swap)
    # the method reports a band where its crossing_confidence reaches min_crossing_confidence
    assert len(detector.detect(img, Params(min_crossing_confidence=BAND_CROSSING_CONFIDENCE)).tangles) == 1
    assert detector.detect(img, Params(min_crossing_confidence=BAND_CROSSING_CONFIDENCE + 0.01)).tangles == ()


def test_a_busy_floors_band_is_likelier_a_crossing_the_more_its_colours_swap():
    swaps = np.linspace(0.3, 2.0, 18)
    p = [busy_confidence(s) for s in swaps]
    assert all(0 < a < b < 1 for a, b in zip(p, p[1:]))
    assert p[0] < Params().min_crossing_confidence < p[-1]  # a barely swapping band is not reported


def test_the_recording_shows_each_shared_band_and_its_verdict(tmp_path):
    from tangle_viz.viz.rrdio import read_entities
    from tangle_viz.viz.stream import write_recording

    path = tmp_path / "band.rrd"
    write_recording(path, _shared_band(False), Params(), method="strands")
    ents = read_entities(path)
    labels = ents["/strands/junctions/bands"][0]["Points2D:labels"]
    assert any("touch, not cross" in label for label in labels)


def test_a_shared_bands_crossing_is_traced_on_both_wires():
    r = detector.detect(_shared_band(True))
    (t,) = r.tangles
    by_id = {s.id: s for s in r.strands}
    assert t.over_strand is not None and t.under_strand is not None and t.over_strand != t.under_strand
    on, ending = sorted((by_id[t.over_strand], by_id[t.under_strand]), key=lambda s: -s.length_px)
    assert on.points[:, 1].max() > 450 and on.points[:, 1].min() < 40  # from the top on down the band
    ((ti, over, arc),) = ending.crossings  # the other wire's strand ends at the crossing
    assert ti == 0 and over == (ending.id == t.over_strand) and min(arc, ending.length_px - arc) < 1e-6
    assert min(np.hypot(*(ending.points[[0, -1]] - (t.x, t.y)).T)) < 1
    # the strand named on top leaves the crossing upwards in the direction named on top
    top = by_id[t.over_strand].points
    far = top[np.argmin(np.abs(np.hypot(*(top - (t.x, t.y)).T) - 80) + 1000 * (top[:, 1] > t.y))]
    d = math.degrees(math.atan2(far[1] - t.y, far[0] - t.x)) % 180.0
    assert min(abs(d - t.over_angle_deg), 180 - abs(d - t.over_angle_deg)) < 12
