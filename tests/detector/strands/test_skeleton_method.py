"""Method `strands`: skeleton crossings and the over/under cues, on drawn tubes with exact truth."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

import detector
from detector import Params
from detector.strands import skeleton
from detector.strands.combine import WEIGHTS, cue_weights, probability
from detector.strands.cues import (
    CUE_NAMES,
    Images,
    axis_profile_cue,
    colour_cue,
    core_shading_cue,
    edges_cue,
    frame,
    parmar_binaries,
    parmar_cue,
    shadow_cue,
)
from detector.strands.junctions import _least_squares_poly, candidates
from detector.strands.mask import strand_mask
from detector.strands.method import working_px
from detector.strands.skeleton import (
    POPCOUNT,
    RING,
    build_graph,
    cluster_labels,
    distance_to_background,
    neighbour_code,
    thin,
)
from detector.trace import Recorder
from helpers import DATA, MBEST, curved_wire, demo_scene, needs_mbest, synth_image, x_crossing
from tangle_viz.scenes import draw

SIZE = (640, 480)  # the working size: a smaller image is enlarged to it (`strands.method.working_size`)
RED, BLUE = (60, 60, 200), (200, 120, 30)


def crossing_scene(
    angles=(30.0, 125.0), colors=(RED, BLUE), first_on_top=False, widths=(16.0, 16.0), shadow=0.55, size=SIZE
):
    """Two straight tubes through the middle; `first_on_top` paints strand 0 last."""
    c = (size[0] / 2, size[1] / 2)
    strands = [draw.Strand(draw.line(c, a, 600), w, col) for a, w, col in zip(angles, widths, colors)]
    pieces = draw.pieces(strands)
    by = [[i for i, p in enumerate(pieces) if p[0] == s] for s in (0, 1)]
    order = by[1] + by[0] if first_on_top else by[0] + by[1]
    return draw.render(strands, size, (25, 25, 25), order=order, shadow_strength=shadow)


def angle_diff(a, b):
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def run(scene, params=None, mask=None):
    rec = Recorder()
    result = detector.detect(scene.image, params or Params(), rec, method="strands", mask=mask)
    return result, rec


def only_candidate(scene):
    """The single crossing candidate of a scene, the image data the cues sample, and the sign
    that turns 'A on top' scores into 'the true top strand' scores."""
    _, rec = run(scene)
    events = rec.of("cues")
    assert len(events) == 1
    cand = events[0]["candidate"]
    truth = scene.crossings[0]
    a = cand.strands[0].angle_deg(cand.u[0])
    sign = 1.0 if angle_diff(a, truth.over_angle_deg) < angle_diff(a, truth.under_angle_deg) else -1.0
    return cand, frame(cand), sign


# --- skeleton -------------------------------------------------------------------------------------


def test_thinning_gives_connected_one_pixel_lines():
    mask = np.zeros((120, 160), np.uint8)
    cv2.line(mask, (10, 20), (150, 100), 1, 15)
    skel = thin(mask.astype(bool))
    n, _ = cv2.connectedComponents(skel.view(np.uint8), connectivity=8)
    assert n == 2  # background + one line
    inner = skel.copy()
    inner[:, :20] = inner[:, 140:] = False
    # one pixel wide: along the line every pixel has exactly two neighbours
    assert (POPCOUNT[neighbour_code(skel)][inner] == 2).all()
    assert not (skel[:-1, :-1] & skel[1:, :-1] & skel[:-1, 1:] & skel[1:, 1:]).any()  # no 2x2 block
    # the centre line: every skeleton pixel lies deep inside the tube
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    assert dist[inner].min() >= 6.0


@pytest.mark.parametrize("angle", [90.0, 50.0, 30.0])
def test_an_x_of_two_bands_is_one_candidate_with_four_arms(angle):
    mask = np.zeros((200, 240), np.uint8)
    for a in (0.0, angle):
        d = np.array([math.cos(math.radians(a)), math.sin(math.radians(a))]) * 110
        cv2.line(
            mask, tuple((np.array([120, 100]) - d).astype(int)), tuple((np.array([120, 100]) + d).astype(int)), 1, 14
        )
    m = mask.astype(bool)
    graph = build_graph(thin(m))
    radius = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    found, rejected = candidates(graph, radius, Params())
    assert len(found) == 1 and not rejected
    c = found[0]
    assert len(c.arms) == 4
    assert math.hypot(c.x - 120, c.y - 100) < 2.0
    assert c.angle_deg == pytest.approx(angle, abs=3.0)
    if angle <= 30:
        assert len(c.clusters) == 2 and c.bridge_px > 0  # two forks joined by a bridge


def _u_under_a_band():
    """A blue wire running up under an orange band and back down (a U): the union's skeleton is
    the band's centre line with two 3-way junctions 40 px apart, each leg slanting 25 degrees out."""
    img = np.full((200, 260, 3), 230, np.uint8)
    for x0, dx in ((110, -1), (150, 1)):
        foot = (int(x0 + dx * 150 * math.sin(math.radians(25))), int(80 + 150 * math.cos(math.radians(25))))
        cv2.line(img, (x0, 80), foot, (200, 60, 30), 14)  # BGR: blue
    cv2.line(img, (0, 80), (259, 80), (30, 120, 240), 14)  # orange
    mask = (img != 230).any(axis=2).astype(np.uint8)
    return img, mask


def test_a_pairing_that_joins_two_colours_gives_way_to_one_of_one_colour_each():
    """A strand keeps its colour through a crossing: where the pairing that bends least joins the
    orange band's arm to the blue U's, the arms are paired by colour, the blue legs then bend too
    far to be one strand through, and the two 3-way junctions are no crossing candidate (they are
    left to `strands.tees`). Without the image's colours the U is one false crossing between."""
    img, mask = _u_under_a_band()
    graph = build_graph(thin(mask.astype(bool)))
    radius = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    found, rejected = candidates(graph, radius, Params())
    assert len(found) == 1 and 110 < found[0].x < 150  # the false crossing, between the legs
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    found, rejected = candidates(graph, radius, Params(), lambda: lab)
    assert not found
    assert len(rejected) == 1 and rejected[0]["why"].startswith("arms of one colour bend")
    # an X of the same two colours: each strand's arms have one colour, and it stays a crossing
    img = np.full((200, 240, 3), 230, np.uint8)
    cv2.line(img, (10, 10), (230, 190), (200, 60, 30), 14)
    cv2.line(img, (10, 190), (230, 10), (30, 120, 240), 14)
    mask = (img != 230).any(axis=2).astype(np.uint8)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    found, _ = candidates(
        build_graph(thin(mask.astype(bool))), cv2.distanceTransform(mask, cv2.DIST_L2, 5), Params(), lambda: lab
    )
    assert len(found) == 1 and math.hypot(found[0].x - 120, found[0].y - 100) < 3


def test_two_strands_each_on_one_side_of_a_bridge_are_no_crossing():
    """A strand through a crossing split over a bridge leaves from one junction of it and comes
    out of the other. Here a wire runs straight through junction A, a bridge goes down to junction
    B, and B's two arms turn up-left and down: the pairing that bends least keeps A's two arms as
    one strand and B's as the other, whose lines then meet left of A, where nothing crosses."""
    img = np.zeros((100, 120), np.uint8)
    cv2.line(img, (10, 50), (110, 50), 1, 1)  # straight through A = (60, 50)
    cv2.line(img, (60, 50), (60, 98), 1, 1)  # the bridge down to B = (60, 70), and on down
    cv2.line(img, (60, 70), (47, 57), 1, 1)  # B's arm up to the left, 45 degrees
    graph = build_graph(thin(img.astype(bool)))
    assert sorted(graph.degree(c) for c in range(len(graph.cluster_centres))) == [3, 3]
    found, rejected = candidates(graph, np.full(img.shape, 3.0, np.float32), Params())
    assert not found
    assert [r["why"] for r in rejected] == ["each strand leaves from one junction of the bridge: two wires that touch"]


def test_a_five_way_junction_is_the_crossing_of_the_two_straightest_strands():
    """Where a third wire ends at a crossing (or crosses close by), the skeleton meets in five
    branches: the crossing is the four that pair into the two straightest strands."""
    img = np.zeros((160, 160), np.uint8)
    cv2.line(img, (10, 80), (150, 80), 1, 1)
    cv2.line(img, (80, 10), (80, 150), 1, 1)
    cv2.line(img, (80, 80), (128, 44), 1, 1)  # the third wire, up to the right
    graph = build_graph(thin(img.astype(bool)))
    assert [graph.degree(c) for c in range(len(graph.cluster_centres))] == [5]
    found, rejected = candidates(graph, np.full(img.shape, 3.0, np.float32), Params())
    assert len(found) == 1 and not rejected
    c = found[0]
    assert math.hypot(c.x - 80, c.y - 80) < 1.5 and c.angle_deg == pytest.approx(90, abs=2) and max(c.bend_deg) < 2


def test_strand_fits_are_least_squares_polynomials():
    """The strands' parabolas are solved from the normal equations: numpy's lstsq answer, to
    rounding, also where the points do not pin a parabola down (left to lstsq)."""
    rng = np.random.default_rng(8)
    for i in range(400):
        deg, n = 1 + i % 2, int(rng.integers(2, 40))
        x = rng.uniform(-1, 1, n)
        x /= np.abs(x).max()
        if i % 40 == 0:
            x[:] = 1.0  # one distinct x: rank 1
        y = rng.normal(size=n) * 20
        want = np.linalg.lstsq(np.vander(x, deg + 1, increasing=True), y, rcond=None)[0]
        assert np.allclose(_least_squares_poly(x, y, deg), want, rtol=1e-8, atol=1e-8), i


def test_a_curved_wire_has_no_crossing():
    result, rec = run(curved_wire(SIZE))
    assert result.tangles == ()
    assert rec.of("junctions")[0]["candidates"] == []


def test_a_tube_end_touching_another_tube_is_no_crossing():
    # a T: three arms, not four
    strands = [
        draw.Strand(draw.line((160, 120), 0.0, 260), 16, RED),
        draw.Strand(draw.resample([[160, 120], [160, 230]]), 16, BLUE),
    ]
    result, _ = run(draw.render(strands, SIZE, (25, 25, 25)))
    assert result.tangles == ()


# --- the method end to end -------------------------------------------------------------------------


@pytest.mark.parametrize("first_on_top", [False, True])
@pytest.mark.parametrize("same_colour", [False, True])
def test_finds_the_x_crossing_with_the_right_strand_on_top(first_on_top, same_colour):
    scene = crossing_scene(colors=(RED, RED) if same_colour else (RED, BLUE), first_on_top=first_on_top)
    truth = scene.crossings[0]
    result = detector.detect(scene.image, Params(), method="strands")
    assert result.method == "strands"
    assert len(result.tangles) == 1
    t = result.tangles[0]
    assert math.hypot(t.x - truth.x, t.y - truth.y) < 3.0
    assert angle_diff(t.over_angle_deg, truth.over_angle_deg) < 5.0
    assert angle_diff(t.under_angle_deg, truth.under_angle_deg) < 5.0
    assert t.pass_name == "strands" and t.window == -1
    assert 0.9 < t.confidence <= 1.0


def test_a_shadow_gap_in_the_lower_tube_of_one_and_a_half_widths_is_bridged():
    """The lower tube is cut off 1.5 tube widths either side of the upper one (a deep shadow, a
    dark rim): bridged by default (`strands_gap_widths` 2), the crossing is found; at 0.75 it is not."""
    scene = crossing_scene(angles=(0.0, 90.0), first_on_top=True)  # the horizontal red tube on top
    img = scene.image.copy()
    top_half_width, gap = 8, 24  # tubes 16 px wide
    cy = int(round(scene.crossings[0].y))
    band = np.zeros(img.shape[:2], bool)
    band[cy - top_half_width - gap : cy + top_half_width + gap + 1] = True
    img[band & (scene.owner == 1)] = (25, 25, 25)  # the floor, where the lower tube was
    found = detector.detect(img, Params(), method="strands")
    assert len(found.tangles) == 1
    t, truth = found.tangles[0], scene.crossings[0]
    assert math.hypot(t.x - truth.x, t.y - truth.y) < 4.0
    assert angle_diff(t.over_angle_deg, truth.over_angle_deg) < 5.0
    assert detector.detect(img, Params(strands_gap_widths=0.75), method="strands").tangles == ()


def test_one_per_crossing_keeps_the_surer_of_two_tangles_closer_than_the_limit():
    from detector.result import Tangle
    from detector.strands.method import one_per_crossing

    def t(x, y, pc):
        return Tangle(x, y, 0.9, 0.0, 90.0, "strands", -1, crossing_confidence=pc)

    tangles = [t(100, 100, 0.7), t(400, 50, 0.6), t(103, 101, 0.9), t(112, 100, 0.8)]
    assert one_per_crossing(tangles, 5.0) == [1, 2, 3]  # 3.2 px apart: one crossing; 9 px: two
    assert one_per_crossing(tangles, 10.0) == [1, 2]
    assert one_per_crossing([], 5.0) == []


def test_a_self_crossing_seen_as_two_junction_clusters_is_one_tangle():
    """The classic development set's image 37 (`synth --n 60 --seed 7`): two dark grey wires on
    concrete, one crossing itself at (616, 327), which the skeleton gives as two candidates 4 px
    apart; one tangle is reported there."""

    image, truth = synth_image(60, 7, 37)
    c = truth["crossings"][8]
    assert c["self"] and (round(c["x"]), round(c["y"])) == (616, 327)
    res = detector.detect(image, Params())
    assert sum(math.hypot(t.x - c["x"], t.y - c["y"]) < 10 for t in res.tangles) == 1


def test_a_wire_crossing_itself():
    # a figure of eight, open at one end: the second pass through the middle lies on top
    t = np.linspace(-0.7, math.pi + 0.7, 400)
    pts = np.stack([160 + 110 * np.sin(t), 120 + 70 * np.sin(t) * np.cos(t)], axis=1)
    scene = draw.render([draw.Strand(pts, 14.0, RED)], SIZE, (20, 20, 20))
    truth = [c for c in scene.crossings if abs(c.x - 160) < 10]
    assert len(truth) == 1 and truth[0].over == truth[0].under == 0
    result = detector.detect(scene.image, Params(), method="strands")
    near = [x for x in result.tangles if math.hypot(x.x - truth[0].x, x.y - truth[0].y) < 4.0]
    assert len(near) == 1
    assert angle_diff(near[0].over_angle_deg, truth[0].over_angle_deg) < 6.0


def test_trace_events_come_in_order_and_agree_with_the_result():
    scene = crossing_scene()
    result, rec = run(scene)
    names = [e for e, _ in rec.events]
    assert names == ["input", "strand_mask", "wires", "skeleton", "junctions", "cues", "strands", "tangles"]
    m = rec.of("strand_mask")[0]
    assert m["source"] == "otsu" and m["mask"].shape == scene.image.shape[:2]
    # the tubes (but for their darkest rims) and nothing else
    assert m["mask"][scene.owner >= 0].mean() > 0.85 and m["mask"][scene.owner < 0].mean() < 0.01
    cue = rec.of("cues")[0]
    assert set(cue["cues"]) == set(CUE_NAMES)
    p = cue["probability"]
    assert result.tangles[0].confidence == pytest.approx(max(p, 1 - p))
    assert rec.of("tangles")[0]["tangles"] == result.tangles


def test_each_candidates_cue_event_names_the_tangle_it_became():
    """The tangles are ordered by position after every candidate is decided; each `cues` event
    says which of them its candidate became (the recording's cue table names it), or None."""
    image, _ = synth_image(60, 7, 12)  # 8 candidates, 5 below min_crossing_confidence
    rec = Recorder()
    result = detector.detect(image, Params(), rec)
    events = rec.of("cues")
    became = [e["tangle"] for e in events if e["tangle"] is not None]
    assert became != sorted(became)  # the candidates' order is not the tangles'
    assert len(set(became)) == len(became)
    for e in events:
        c = e["candidate"]
        if e["tangle"] is None:  # below the threshold, a printed line, or one crossing with a likelier tangle
            assert not e["kept"] or e["line"] or any(math.hypot(t.x - c.x, t.y - c.y) < 20 for t in result.tangles)
        else:
            t = result.tangles[e["tangle"]]
            assert (t.x, t.y) == pytest.approx((c.x, c.y), abs=0.01)
            assert e["kept"] and t.crossing_confidence == pytest.approx(e["crossing_confidence"], abs=1e-4)


def test_a_tangle_on_a_printed_line_is_not_reported():
    """Classic seed 7's img0012: a thin line the mask kept crosses a wire at (373, 398), where the
    truth has no crossing; its strand is thin and unlikely a wire (`tracing.printed_lines`)."""
    image, truth = synth_image(60, 7, 12)
    assert not any(math.hypot(c["x"] - 373, c["y"] - 398) < 30 for c in truth["crossings"])

    def near(tangles):
        return [t for t in tangles if math.hypot(t.x - 373, t.y - 398) < 5]

    off = Params(strands_thin_strand_confidence=0.0)
    assert near(detector.detect(image, off).tangles)  # reported when the rule is off
    rec = Recorder()
    result = detector.detect(image, Params(), rec)
    assert not near(result.tangles) and len(result.tangles) == len(detector.detect(image, off).tangles) - 1
    (line,) = rec.of("strands")[0]["lines"]
    assert (
        math.hypot(line["x"] - 373, line["y"] - 398) < 5 and line["wire_confidence"] < 0.3 and line["width_ratio"] < 0.8
    )
    (cue,) = [e for e in rec.of("cues") if e["line"]]
    assert cue["kept"] and cue["tangle"] is None
    assert all(t.over_strand is not None for t in result.tangles)  # traced again without it


def test_crowded_crossings_of_touching_wires_are_each_found():
    """Classic seed 7's img0037: a dark wire crosses a green and an orange one within three tube
    widths of each other, and a bridged candidate there paired each strand's two arms at one of its
    junctions (two wires that touch, `junctions.candidates`): taken for a crossing, it stood for
    two real ones. Every one of the nine crossings is found, one tangle each."""
    from tangle_viz.evaluation import metrics

    image, truth = synth_image(60, 7, 37)
    tangles = detector.detect(image, Params()).tangles
    radius = metrics.match_radius_px(image.shape[1], image.shape[0])
    at = [(c["x"], c["y"]) for c in truth["crossings"]]
    matches = metrics.match(at, [(t.x, t.y) for t in tangles], radius)
    assert len(at) == 9 and len(matches) == 9 and len(tangles) == 9


def test_centre_lines_that_meet_off_the_mask_are_no_crossing():
    """Photo seed 11's img0128: two wires pass a tube width apart, a short link in the skeleton
    joins them, and the two 3-way junctions paired across it give centre lines that meet on the
    floor between the wires, at (452, 104): two wires cross where both are, on the mask."""
    image, truth = synth_image(150, 11, 128, backgrounds="photo")
    rec = Recorder()
    tangles = detector.detect(image, Params(), rec).tangles
    (off,) = [
        r for r in rec.of("junctions")[0]["rejected"] if r["why"] == "the two centre lines meet off the wire mask"
    ]
    assert math.hypot(off["x"] - 452, off["y"] - 104) < 10
    assert not [t for t in tangles if math.hypot(t.x - 452, t.y - 104) < 20]
    assert len(tangles) == len(truth["crossings"]) == 7


def test_colour_hint_replaces_otsu():
    scene = crossing_scene()
    params = Params(colors=("#1e78c8",))  # the blue tube's colour (RGB of BGR (200, 120, 30))
    result, rec = run(scene, params)
    m = rec.of("strand_mask")[0]
    assert m["source"] == "color"
    blue = scene.owner == 1
    assert m["mask"][blue].mean() > 0.85 and m["mask"][scene.owner == 0].mean() < 0.05
    assert result.tangles == ()  # one tube alone crosses nothing


def test_a_floor_of_the_wires_colour_is_reported():
    """The bench's cliff: orange wires on a salmon wood floor. The colour filter passes most of
    the image; the result says so, and a colour that only the wires have does not."""
    from tangle_viz.evaluation.bench import clutter_scene

    img = clutter_scene((320, 240))
    result = detector.detect(img, Params(colors=("orange",)), method="strands")
    assert any(w.startswith("the colour filter passed") for w in result.warnings), result.warnings
    scene = crossing_scene(angles=(0.0, 90.0), colors=(RED, RED))
    plain = detector.detect(scene.image, Params(colors=("red",)), method="strands")
    assert not any(w.startswith("the colour filter passed") for w in plain.warnings)
    assert len(plain.tangles) == 1


@pytest.mark.parametrize("first_on_top", [False, True])
def test_a_small_image_is_found_enlarged_and_mapped_back(first_on_top):
    """A 320x240 image is found at 640x480 (`working_size`): two tubes 4 px wide cross at its
    centre, in its own pixels, with the right strand on top. The trace's stages are of the
    enlarged image; its strands and tangles, like the result, of the image given."""
    small = (320, 240)
    scene = crossing_scene(angles=(30.0, 125.0), widths=(4.0, 4.0), first_on_top=first_on_top, size=small)
    result, rec = run(scene)
    assert rec.of("working_size") == [{"width": 640, "height": 480}]
    assert rec.of("strand_mask")[0]["mask"].shape == (480, 640)
    assert (result.width, result.height) == small
    (t,) = result.tangles
    assert math.hypot(t.x - small[0] / 2, t.y - small[1] / 2) < 2
    assert angle_diff(t.over_angle_deg, 30.0 if first_on_top else 125.0) < 10
    assert rec.of("tangles")[0]["tangles"] == result.tangles
    assert rec.of("strands")[0]["strands"] == result.strands
    # the trace's candidate, in working pixels, is the tangle taken there (`working_px`, for the fit tools)
    (cue,) = rec.of("cues")
    assert working_px(t.x, t.y, (240, 320)) == pytest.approx((cue["candidate"].x, cue["candidate"].y))
    # the two tubes run across the image: their traced strands lie in it, chords of it
    assert len(result.strands) == 2
    for st in result.strands:
        assert (st.points >= -1).all() and (st.points <= np.array(small) + 1).all()
        assert small[1] - 20 < st.length_px < math.hypot(*small) + 5
        assert np.hypot(*(st.points[0] - st.points[-1])) > small[1] - 20
        chord = np.hypot(*(st.points[0] - (t.x, t.y)))
        assert st.crossings[0][2] == pytest.approx(chord, rel=0.1)  # an arc, near its chord


@pytest.mark.parametrize("first_on_top", [False, True])
def test_thin_tubes_of_a_small_image_keep_their_mask(first_on_top, monkeypatch):
    """On a 320x240 image the mask's pixel knobs are halved (`mask.pixel_scale`; `--method paper`
    traces its tangles' strands at the image's size): two tubes 4 px wide survive the opening
    that removes thinner parts. At the full knobs (5 px) the opening erases them."""
    from detector.strands import mask as mask_module

    scene = crossing_scene(angles=(30.0, 125.0), widths=(4.0, 4.0), first_on_top=first_on_top, size=(320, 240))
    assert mask_module.pixel_scale(scene.image.shape) == 0.5
    tubes = scene.owner >= 0
    assert strand_mask(scene.image, Params()).mask[tubes].mean() > 0.85
    monkeypatch.setattr(mask_module, "PIXEL_KNOBS_AT_PX", 1)  # the knobs unscaled
    assert strand_mask(scene.image, Params()).mask[tubes].mean() < 0.65


def test_a_tube_wide_for_a_small_image_is_still_a_wire(monkeypatch):
    """Enlarged, a small image keeps its widest wire as wide in its own pixels as before
    (`strands_max_wire_width_px`, never below its 640x480 value): the 16 px tubes of a 200x150
    image, 51 px at the working size, cross; with the limit not carried over, they are dropped."""
    import detector.strands.method as method

    scene = crossing_scene(widths=(16.0, 16.0), size=(200, 150))
    assert len(run(scene)[0].tangles) == 1
    monkeypatch.setattr(method, "_at_working_size", lambda params, f: params)
    assert run(scene)[0].tangles == ()


def test_a_small_images_mask_is_enlarged_with_it():
    """With `--mask` a small image's mask is enlarged with it, its staircase smoothed
    (`enlarge_mask`): the tubes' crossing is found at its centre with the right strand on top;
    a mask of the wrong size is refused in the image's own size."""
    from detector.strands.method import enlarge_mask

    scene = crossing_scene(angles=(30.0, 125.0), widths=(6.0, 6.0), first_on_top=True, size=(240, 180))
    result, rec = run(scene, mask=(scene.owner >= 0).astype(np.uint8))
    assert rec.of("strand_mask")[0]["source"] == "mask" and rec.of("strand_mask")[0]["mask"].shape == (480, 640)
    (t,) = result.tangles
    assert math.hypot(t.x - 120, t.y - 90) < 2 and angle_diff(t.over_angle_deg, 30.0) < 10
    with pytest.raises(ValueError, match="mask is 100x100 but the image is 240x180"):
        detector.detect(scene.image, mask=np.ones((100, 100), np.uint8))
    square = np.zeros((30, 40), bool)
    square[10:20, 10:30] = True
    big = enlarge_mask(square, (120, 90))
    assert big.shape == (90, 120) and abs(np.count_nonzero(big) / (9 * 200) - 1) < 0.05


def test_the_working_size_enlarges_small_images_only_within_bounds():
    """Enlarged to a shorter side of 480 px, at most 8 times; a long strip no further than 4 Mpx
    and 8192 px a side (30x6000 px would have been 96000x480); 480 px and more as it is."""
    from detector.strands.method import WORKING_MAX_MEGAPIXELS, WORKING_MAX_SIDE_PX, working_size

    assert working_size((240, 320)) == (640, 480) and working_size((224, 168)) == (480, 640)
    assert working_size((480, 640)) == (640, 480) and working_size((896, 672)) == (672, 896)
    assert working_size((30, 40)) == (320, 240)  # at most 8 times
    w, h = working_size((30, 6000))
    assert w == WORKING_MAX_SIDE_PX and h == round(30 * WORKING_MAX_SIDE_PX / 6000)
    w, h = working_size((200, 4000))
    assert w * h <= WORKING_MAX_MEGAPIXELS * 1e6 * 1.001 and w > 4000
    strip = np.zeros((30, 6000, 3), np.uint8)
    strip[10:20] = 200
    assert detector.detect(strip).tangles == ()  # runs, at 8192x41


def test_a_small_image_is_said_to_be_small():
    """Under `SMALL_IMAGE_PX` on the shorter side the JSON warnings say so (what else warned
    there blamed the floor); at 320x240 they do not."""
    from detector.strands.method import SMALL_IMAGE_PX

    scene = crossing_scene(angles=(30.0, 125.0), widths=(4.0, 4.0), size=(320, 240))
    assert not any("the image is only" in w for w in run(scene)[0].warnings)
    side = SMALL_IMAGE_PX - 10
    small = cv2.resize(scene.image, (side * 4 // 3, side), interpolation=cv2.INTER_AREA)
    result = detector.detect(small, Params(), method="strands")
    assert (
        f"the image is only {side * 4 // 3}x{side} px: at this size thin wires are lost and the strand on top is"
        " often wrong; give a larger image"
    ) in result.warnings


def test_pixel_knobs_are_scaled_only_below_their_size():
    from detector.strands.mask import PIXEL_KNOBS_AT_PX, pixel_scale

    assert pixel_scale((480, 640)) == pixel_scale((896, 672)) == pixel_scale((720, 1280)) == 1.0
    assert pixel_scale((240, 320)) == pytest.approx(240 / PIXEL_KNOBS_AT_PX)
    assert pixel_scale((640, 120)) == pytest.approx(120 / PIXEL_KNOBS_AT_PX)


def test_external_mask_wins():
    scene = crossing_scene()
    result, rec = run(scene, mask=(scene.owner >= 0).astype(np.uint8))
    assert rec.of("strand_mask")[0]["source"] == "mask"
    assert len(result.tangles) == 1


def test_an_external_masks_small_holes_are_filled_and_its_large_ones_kept():
    # instance labels leave a seam of unlabelled pixels where one tube hides another
    scene = crossing_scene()
    tubes = scene.owner >= 0
    cx, cy = SIZE[0] // 2, SIZE[1] // 2
    deep = cv2.erode(tubes.view(np.uint8), np.ones((9, 9), np.uint8)) > 0
    ys, xs = np.nonzero(deep)
    far = np.argmax(np.hypot(xs - cx, ys - cy) * (xs > 40) * (xs < SIZE[0] - 40))
    holes = np.zeros_like(tubes)
    for x, y in ((cx, cy), (xs[far], ys[far])):
        assert deep[y, x]
        holes[y - 1 : y + 2, x - 1 : x + 2] = True  # 9 px each
    floor = np.zeros_like(tubes)
    floor[2:32, 2:32] = True  # 900 px of floor a ring of wire encloses
    ring = np.zeros_like(tubes)
    ring[0:34, 0:34] = True
    mask = (tubes | ring) & ~holes & ~floor
    got = strand_mask(scene.image, Params(), mask=mask.astype(np.uint8)).mask
    assert (got == (mask | holes)).all()
    assert not got[floor].any()


# --- the cues, one by one (score > 0 must mean the true top strand) ------------------------------


@pytest.fixture(scope="module")
def same_colour_crossings():
    """A same-colour crossing with each strand on top once, as (image data, frame, sign)."""
    out = []
    for first_on_top in (False, True):
        scene = crossing_scene(angles=(20.0, 105.0), colors=(RED, RED), first_on_top=first_on_top)
        cand, f, sign = only_candidate(scene)
        out.append((Images(scene.image), f, sign))
    return out


def test_colour_cue_decides_between_two_colours():
    for first_on_top in (False, True):
        scene = crossing_scene(first_on_top=first_on_top)
        _, f, sign = only_candidate(scene)
        assert sign * colour_cue(Images(scene.image), f, 8.0).score > 0.8


def test_colour_cue_says_nothing_when_the_colours_are_the_same(same_colour_crossings):
    for im, f, _ in same_colour_crossings:
        assert abs(colour_cue(im, f, 8.0).score) < 0.2


@pytest.mark.parametrize("cue", [core_shading_cue, axis_profile_cue, edges_cue, shadow_cue])
def test_shape_and_shading_cues_find_the_top_of_a_same_colour_crossing(cue, same_colour_crossings):
    for im, f, sign in same_colour_crossings:
        assert sign * cue(im, f).score > 0.05


def test_core_shading_compares_derivatives_along_the_two_strands(same_colour_crossings):
    im, f, sign = same_colour_crossings[0]
    d = core_shading_cue(im, f).detail
    top, below = ("along_a", "along_b") if sign > 0 else ("along_b", "along_a")
    assert d[top] < 0.2 * d[below]  # along the upper tube's axis its surface hardly changes


def test_edges_cue_sees_the_upper_outline_run_on(same_colour_crossings):
    im, f, sign = same_colour_crossings[0]
    d = edges_cue(im, f).detail
    top, below = ("a", "b") if sign > 0 else ("b", "a")
    assert d[top]["ratio"] > 2 * d[below]["ratio"]


def test_shadow_cue_needs_a_shadow():
    scores = {}
    for strength in (0.0, 0.6):
        scene = crossing_scene(angles=(0.0, 90.0), colors=(RED, RED), shadow=strength)
        _, f, sign = only_candidate(scene)
        scores[strength] = sign * shadow_cue(Images(scene.image), f).score
    assert scores[0.6] > scores[0.0] + 0.1


def test_parmar_nearest_patch_cue_votes_for_the_top():
    params = Params()
    for first_on_top in (False, True):
        scene = crossing_scene(angles=(0.0, 90.0), first_on_top=first_on_top)
        _, f, sign = only_candidate(scene)
        im = Images(scene.image, parmar_binaries(scene.image, params))
        res = parmar_cue(im, f, params)
        assert res.detail["votes"]  # some passes decided
        assert sign * res.score > 0


def test_the_parmar_cue_is_asked_only_when_it_has_a_weight():
    """By default the method makes no compass edge maps: the Parmar cue scores 0 and says why,
    and P(A on top) is the other five cues'. With `strands_parmar_weight` it votes, and its
    score enters P(A on top) at that many times its fitted weight."""
    scene = crossing_scene(angles=(0.0, 90.0), first_on_top=True)
    rec = Recorder()
    detector.detect(scene.image, Params(), method="strands", trace=rec)
    (c,) = rec.of("cues")
    assert c["cues"]["parmar"].score == 0.0 and "not asked" in c["cues"]["parmar"].detail["why"]
    for weight in (1.0, 2.5):
        params = Params(strands_parmar_weight=weight)
        rec = Recorder()
        detector.detect(scene.image, params, method="strands", trace=rec)
        (c,) = rec.of("cues")
        parmar = c["cues"]["parmar"]
        assert parmar.detail["votes"] and parmar.score != 0.0
        scores = {k: r.score for k, r in c["cues"].items()}
        assert cue_weights(params)["parmar"] == pytest.approx(weight * WEIGHTS["parmar"])
        assert c["probability"] == pytest.approx(probability(scores, cue_weights(params)))
        assert c["probability"] != pytest.approx(probability(scores, cue_weights(Params())))


def test_lazy_tiles_sample_what_the_whole_images_hold():
    """`Images` computes its images tile by tile where samples fall; they must read what the
    images computed whole would give, bit for bit, wherever the points are (outside the
    image too: the border is replicated), in any order of requests."""
    scene = demo_scene((200, 150))
    whole = Images(scene.image)
    whole._ensure("lum", 0, 0, 200, 150)
    whole._ensure("lab", 0, 0, 200, 150)
    rng = np.random.default_rng(4)
    lazy = Images(scene.image)
    for _ in range(40):
        centre = rng.uniform([-60, -60], [260, 210])
        pts = centre + rng.normal(0, 6, (25, 2))
        for name in ("gray", "gx", "gy", "lab"):
            assert np.array_equal(lazy.sample(name, pts), whole.sample(name, pts)), (name, centre)
    # points remap may read anywhere (NaN, far off): made in full before they are read
    for odd in (np.nan, np.inf, 3e7, -3e7):
        fresh = Images(scene.image)
        pts = np.array([[100.0, 70.0], [odd, 80.0], [120.0, odd]])
        for name in ("gray", "gx", "gy", "lab"):
            assert np.array_equal(fresh.sample(name, pts), whole.sample(name, pts), equal_nan=True), (name, odd)


# --- the combination -------------------------------------------------------------------------------


def test_probability_is_odd_and_monotone():
    scores = {"colour": 0.3, "core_shading": 1.2, "axis_profile": -0.1, "edges": 0.4, "shadow": 0.05, "parmar": 0.2}
    p = probability(scores)
    assert probability({k: -v for k, v in scores.items()}) == pytest.approx(1 - p)
    assert probability({k: 0.0 for k in scores}) == pytest.approx(0.5)
    for k in scores:
        if WEIGHTS[k] > 0:
            assert probability({**scores, k: scores[k] + 0.5}) > p


# --- the recording -----------------------------------------------------------------------------------


def test_recording_shows_the_strands_cues(tmp_path):
    from tangle_viz.viz.rrdio import read_entities
    from tangle_viz.viz.stream import write_recording

    scene = crossing_scene(colors=(RED, RED), first_on_top=True)
    path = tmp_path / "strands.rrd"
    result = write_recording(path, scene.image, Params(), method="strands")
    ents = read_entities(path)
    for entity in (
        "/strands/mask",
        "/strands/skeleton",
        "/strands/junctions/clusters",
        "/strands/junctions/candidates",
        "/strands/junctions/arms",
        "/strands/cues/axes",
        "/strands/cues/core",
        "/strands/cues/summary",
        "/tangles/over",
    ):
        assert entity in ents, entity
    text = ents["/strands/cues/summary"][0]["TextDocument:text"][0]
    assert all(name in text for name in CUE_NAMES)
    labels = ents["/strands/cues/axes"][0]["LineStrips2D:labels"]
    on_top = [label for label in labels if "on top" in label]
    assert len(on_top) == 1 and f"strand **{on_top[0][0]}** on top" in text
    assert len(result.tangles) == 1
    for name in CUE_NAMES:
        if name == "parmar":  # not asked by default: its row says so, and no score is plotted
            assert f"/plots/strands/{name}" not in ents and "| parmar | not asked" in text
        else:
            assert len(ents[f"/plots/strands/{name}"]) == 1
    asked = tmp_path / "asked.rrd"
    write_recording(asked, scene.image, Params(strands_parmar_weight=1.0), method="strands")
    ents = read_entities(asked)
    assert len(ents["/plots/strands/parmar"]) == 1
    assert "not asked" not in ents["/strands/cues/summary"][0]["TextDocument:text"][0]


# --- real photographs: the hand labels of mBEST S1 ------------------------------------------------

LABELS = DATA / "s1_over_labels.json"
MBEST_S1 = MBEST / "S1"


def test_hand_labels_are_well_formed():
    doc = json.loads(LABELS.read_text())
    assert doc["how_judged"] and doc["angles"]
    crossings = doc["crossings"]
    assert len(crossings) >= 100
    for c in crossings:
        assert c["image"].startswith("img") and c["image"].endswith(".jpg")
        assert 0 <= c["x"] < 672 and 0 <= c["y"] < 896
        assert 0 <= c["over_angle_deg"] < 180 and 0 <= c["under_angle_deg"] < 180
        assert angle_diff(c["over_angle_deg"], c["under_angle_deg"]) > 10
        assert c["certainty"] in ("clear", "unsure")


@needs_mbest
def test_strand_on_top_of_a_tube_crossing_itself_in_photographs():
    from tangle_viz.imageio import read_image

    labelled = [c for c in json.loads(LABELS.read_text())["crossings"] if int(c["image"][3:-4]) < 12]
    found = right = 0
    for name in sorted({c["image"] for c in labelled}):
        tangles = detector.detect(read_image(str(MBEST_S1 / "images" / name)), Params(), method="strands").tangles
        for c in (c for c in labelled if c["image"] == name):
            near = [t for t in tangles if math.hypot(t.x - c["x"], t.y - c["y"]) < 20]
            if near:
                found += 1
                right += angle_diff(near[0].over_angle_deg, c["over_angle_deg"]) < angle_diff(
                    near[0].over_angle_deg, c["under_angle_deg"]
                )
    assert found >= 0.95 * len(labelled)
    assert right >= 0.95 * found


@needs_mbest
def test_a_photograph_with_its_own_instance_labels_as_the_mask_finds_every_crossing():
    # S3 img20: its labels' seams at two of the nine crossings made rings in the skeleton there
    from tangle_viz.evaluation.datasets import crossings_from_labels, read_labels
    from tangle_viz.evaluation.metrics import match
    from tangle_viz.imageio import read_image

    labels = read_labels(str(MBEST / "S3" / "labels" / "img20.png"))
    truth = [(c.x, c.y) for c in crossings_from_labels(labels)]
    tangles = detector.detect(read_image(str(MBEST / "S3" / "images" / "img20.jpg")), Params(), mask=labels > 0).tangles
    assert len(truth) == 9
    assert len(match(truth, [(t.x, t.y) for t in tangles], 20.0)) == len(tangles) == 9


def test_distance_over_the_bounding_box_is_the_whole_images():
    rng = np.random.default_rng(8)
    masks = [strand_mask(img, Params()).mask for img in (demo_scene().image, x_crossing().image)]
    masks += [cv2.GaussianBlur((rng.random((40, 50)) < 0.5).astype(np.float32), (0, 0), 2.0) > 0.5 for _ in range(50)]
    masks += [np.zeros((6, 6), bool), np.ones((5, 8), bool)]
    for m in masks:
        if rng.random() < 0.5:  # off the image's edges too
            m = np.pad(m, ((int(rng.integers(0, 9)), int(rng.integers(0, 9))), (int(rng.integers(0, 9)), 0)))
        want = cv2.distanceTransform(m.view(np.uint8), cv2.DIST_L2, 5)
        assert np.array_equal(distance_to_background(m), want)


def test_branches_come_in_the_order_opencv_labels_them(monkeypatch):
    """build_graph orders branches by their first 2x2 block in raster order, which is the order
    of OpenCV's 8-connected labels (the order earlier versions took from a labelling), before
    it joins the branches through pass-through clusters (tested on its own below)."""
    monkeypatch.setattr(skeleton, "_pass_through", lambda starts, ends, n: {})
    rng = np.random.default_rng(12)
    for _ in range(60):
        mask = cv2.GaussianBlur((rng.random((60, 70)) < 0.5).astype(np.float32), (0, 0), 2.0) > 0.5
        graph = build_graph(thin(mask))
        paths = [b.path for b in graph.branches]
        if len(paths) < 2:
            continue
        rest = np.zeros(mask.shape, np.uint8)
        for p in paths:
            rest[p[:, 1], p[:, 0]] = 1
        _, labels = cv2.connectedComponents(rest, connectivity=8)
        firsts = [int(labels[p[0, 1], p[0, 0]]) for p in paths]
        assert firsts == sorted(firsts)


def test_junction_clusters_are_numbered_as_opencv_labels_them():
    """cluster_labels labels the junction pixels themselves; the labels must be OpenCV's
    8-connected labels of an image of those pixels (the order the clusters had before)."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(4, 80, 2))
        img = (rng.random((h, w)) < rng.uniform(0.02, 0.5)).astype(np.uint8)
        stride = w + 2
        ys, xs = np.nonzero(img)
        region = (ys + 1) * stride + xs + 1  # raster order: ascending
        labels = cluster_labels(region, xs, ys, [dy * stride + dx for dy, dx in RING], w)
        assert np.array_equal(labels, cv2.connectedComponents(img, connectivity=8)[1][ys, xs])
    for _ in range(30):  # and in build_graph, on skeletons
        mask = cv2.GaussianBlur((rng.random((60, 70)) < 0.5).astype(np.float32), (0, 0), 2.0) > 0.5
        graph = build_graph(thin(mask))
        ref = cv2.connectedComponents((graph.cluster_labels > 0).astype(np.uint8), connectivity=8)[1]
        assert np.array_equal(graph.cluster_labels, ref)


def test_a_closed_loop_is_no_crossing():
    # a rubber band: its skeleton is a ring with no end and no junction (this once raised an
    # IndexError from an empty branch)
    img = np.full((240, 320, 3), 230, np.uint8)
    cv2.circle(img, (160, 120), 70, (40, 40, 200), 12)
    skel = thin(strand_mask(img, Params()).mask)
    assert skel.sum() > 300 and build_graph(skel).branches == []
    assert detector.detect(img).tangles == ()


def test_kept_cue_arrays_are_lent_and_never_read_stale():
    """With Workspace(keep_buffers=True) (the command line's setting) the cues' arrays are kept
    for the next image of the same size: lent to one `Images` at a time, and what an earlier
    image left in them is never read (the samples equal a fresh whole computation)."""
    import gc

    from detector import Workspace

    ws = Workspace(keep_buffers=True)
    a_img = demo_scene((200, 150)).image
    b_img = np.ascontiguousarray(a_img[::-1, ::-1])  # other content, same size
    rng = np.random.default_rng(5)
    first = Images(a_img, ws=ws)
    for _ in range(20):
        first.sample("lab", rng.uniform([0, 0], [200, 150], (9, 2)))
        first.sample("gray", rng.uniform([0, 0], [200, 150], (9, 2)))
    second = Images(b_img, ws=ws)  # while the first lives: arrays of its own
    assert all(second._arrays[n] is not first._arrays[n] for n in Images.GROUPS)
    kept = {n: first._arrays[n] for n in Images.GROUPS}
    del second  # given back first, then replaced by the first's (the last given back stays)
    gc.collect()
    del first
    gc.collect()
    third = Images(b_img, ws=ws)  # the first's arrays back, full of the other image's tiles
    assert any(third._arrays[n] is kept[n] for n in Images.GROUPS)
    whole = Images(b_img)  # the default workspace keeps nothing
    whole._ensure("lum", 0, 0, 200, 150)
    whole._ensure("lab", 0, 0, 200, 150)
    for _ in range(30):
        pts = rng.uniform([-20, -20], [220, 170], (12, 2))
        for name in ("gray", "gx", "gy", "lab"):
            assert np.array_equal(third.sample(name, pts), whole.sample(name, pts)), name
    assert Images(b_img)._arrays["gray"] is not Images(b_img)._arrays["gray"]  # not kept: fresh each time


def _shallow_crossing_skeleton(stub: bool) -> np.ndarray:
    """Two lines crossing at a shallow angle as thinning draws them: two three-way junctions
    joined by a short bridge; `stub`: a one-pixel bump on the bridge (the thinning's answer to
    a corner of the crossing's band)."""
    img = np.zeros((100, 120), np.uint8)
    for a, b in (((4, 30), (44, 50)), ((4, 70), (44, 50)), ((62, 50), (116, 30)), ((62, 50), (116, 70))):
        cv2.line(img, a, b, 1, 1)
    cv2.line(img, (44, 50), (62, 50), 1, 1)
    skel = thin(img.astype(bool))
    if stub:
        skel[49, 53] = True
    return skel


def test_a_cluster_two_branches_pass_through_is_no_junction():
    """A fork whose third line lies inside the junction cluster leaves two branch ends there: the
    two branches are joined into one through it, the stub leaves the skeleton, and the other
    clusters keep their ids in order."""
    line = np.zeros((30, 40), bool)
    line[15, 3:37] = True
    line[14, 20] = True  # a one-pixel bump
    g = build_graph(line)
    assert len(g.cluster_centres) == 0 and len(g.junction_pixels) == 0
    assert len(g.branches) == 1
    b = g.branches[0]
    assert (b.start, b.end) == (-1, -1) and len(b.path) == 34
    assert np.abs(np.diff(b.path, axis=0)).max() == 1  # 8-connected, no jump
    assert set(b.path[:, 1].tolist()) == {15}  # straight through, not over the bump
    assert not g.skeleton[14, 20] and line[14, 20]  # the stub is off the skeleton, the input untouched

    plain, bumped = (build_graph(_shallow_crossing_skeleton(s)) for s in (False, True))
    assert sorted(plain.degree(c) for c in range(len(plain.cluster_centres))) == [3, 3]
    assert sorted(bumped.degree(c) for c in range(len(bumped.cluster_centres))) == [3, 3]
    np.testing.assert_allclose(bumped.cluster_centres, plain.cluster_centres, atol=0.5)
    for b in bumped.branches:  # every end's cluster id is a real cluster
        assert all(-1 <= c < len(bumped.cluster_centres) for c in (b.start, b.end))


def test_a_stub_on_a_crossings_bridge_leaves_the_crossing_found():
    """The bridge of a shallow crossing with a stub on it was two branches through a cluster of
    two ends, and the crossing was not found (photo development set: 0089#1, 0040#2)."""
    for stub in (False, True):
        skel = _shallow_crossing_skeleton(stub)
        found, rejected = candidates(build_graph(skel), np.full(skel.shape, 3.0, np.float32), Params())
        assert len(found) == 1, (stub, rejected)
        assert abs(found[0].x - 53) < 3 and abs(found[0].y - 50) < 3
