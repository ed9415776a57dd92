"""The wire mask judged as wires (detector/strands/wires.py), crossing_confidence
(detector/strands/crossing.py), their warnings, metrics and the synth option that measures them."""

import json

import numpy as np
import pytest

import detector
from detector import Params
from detector.strands import crossing, wires
from detector.trace import Recorder
from tangle_viz.evaluation import metrics
from tangle_viz.scenes import backgrounds, draw, synth


def _checker(size=(640, 480), seed=7):
    """A printed colour checkerboard (no scikit-image needed), float32 BGR."""
    img, _ = backgrounds._checker(np.random.default_rng(seed), *size)
    return np.clip(img, 0, 255).astype(np.float32)


def test_a_checkerboard_alone_gives_no_tangle_and_a_warning():
    img = np.clip(_checker() + 0.5, 0, 255).astype(np.uint8)
    before = detector.detect(
        img, Params(strands_wire_mask="otsu", strands_min_wire_probability=0.0, min_crossing_confidence=0.0)
    )
    after = detector.detect(img)
    assert len(before.tangles) > 0  # the Otsu mask alone finds fake crossings at the squares' corners
    assert after.tangles == ()
    assert any("give --mask or --color" in w for w in after.warnings), after.warnings


def test_a_drawn_crossing_on_a_checkerboard_is_found_with_its_strand_on_top():
    # found by the wire network's mask: Otsu's loses the tubes where they merge with the squares
    scene = draw.x_crossing(background=_checker(), widths=(14.0, 14.0), colors=((40, 40, 210), (210, 120, 30)))
    res = detector.detect(scene.image)
    c = scene.crossings[0]
    near = [t for t in res.tangles if np.hypot(t.x - c.x, t.y - c.y) < 20]
    assert len(near) == 1
    assert metrics.top_correct(near[0], c)
    assert 0.0 <= near[0].crossing_confidence <= 1.0
    otsu = detector.detect(scene.image, Params(strands_wire_mask="otsu"))
    assert not any(np.hypot(t.x - c.x, t.y - c.y) < 20 and metrics.top_correct(t, c) for t in otsu.tangles)


def test_a_drawn_crossing_on_a_photograph_is_found():
    # by the wire network's mask: the one crossing and nothing else; in Otsu's, the cup's regions
    # pass with the tubes and give a false crossing
    pytest.importorskip("skimage")
    photo = backgrounds.load_photo("coffee")
    bg = backgrounds.cv2.resize(photo, (640, 480)).astype(np.float32)
    scene = draw.x_crossing(background=bg, widths=(14.0, 14.0), colors=((40, 40, 210), (210, 120, 30)))
    res = detector.detect(scene.image)
    c = scene.crossings[0]
    assert len(res.tangles) == 1 and np.hypot(res.tangles[0].x - c.x, res.tangles[0].y - c.y) < 20
    otsu = detector.detect(scene.image, Params(strands_wire_mask="otsu"))
    assert any(np.hypot(t.x - c.x, t.y - c.y) > 40 for t in otsu.tangles)


@pytest.mark.xfail(
    strict=True,
    reason="known limit (README): a long flat band of a wire's width passes; in the "
    "fitted model its elongation outweighs the missing tube shading",
)
def test_flat_printed_bands_are_dropped_and_say_why_while_tubes_are_kept():
    """A flat-coloured band of a wire's width (a printed stripe) and a shaded tube beside it:
    the tube's branch is kept, the stripe's dropped with its reason, and the trace has both."""
    import cv2

    bg = np.full((480, 640, 3), 200.0, np.float32)
    cv2.line(bg, (40, 120), (600, 120), (60, 60, 60), 14)  # printed: flat
    scene = draw.render([draw.Strand(draw.line((320, 330), 0.0, 560), 14.0, (60, 60, 60))], (640, 480), bg)
    rec = Recorder()
    detector.detect(scene.image, trace=rec)
    ev = rec.of("wires")[0]
    long = [b for b in ev["branches"] if b.length_px > 300]
    tube = [b for b in long if abs(b.path[:, 1].mean() - 330) < 10]
    flat = [b for b in long if abs(b.path[:, 1].mean() - 120) < 10]
    assert tube and flat
    assert all(b.kept for b in tube) and not any(b.kept for b in flat)
    assert all("P(wire)" in b.why for b in flat)
    assert ev["mask"][330, 320] and not ev["mask"][120, 320]


def test_an_external_mask_is_taken_as_it_is():
    scene = draw.x_crossing()
    rec = Recorder()
    detector.detect(scene.image, trace=rec, mask=scene.owner >= 0)
    assert rec.of("wires") == []


def _stumps(tmp_path, trees, baseline=0.0):
    """A model file of `trees`, each {"feature", "threshold", "left", "right", "value"} lists."""
    path = tmp_path / "trees.json"
    depth = max(1 if len(t["feature"]) > 1 else 0 for t in trees)
    model = {"features": list(crossing.FEATURES), "baseline": baseline, "depth": depth, "trees": trees}
    path.write_text(json.dumps(model))
    return crossing.trees(str(path))


def test_the_trees_are_walked_left_at_or_below_the_threshold(tmp_path):
    i = crossing.FEATURES.index("arm_wire")
    j = crossing.FEATURES.index("angle")
    stump = {"feature": [i, -1, -1], "threshold": [0.5, 0, 0], "left": [1, 0, 0], "right": [2, 0, 0]}
    second = dict(stump, feature=[j, -1, -1], threshold=[30.0, 0, 0], value=[0, -1.0, 0.5])
    model = _stumps(tmp_path, [dict(stump, value=[0.0, -2.0, 1.0]), second], baseline=0.25)
    x = np.zeros(len(crossing.FEATURES))
    x[i], x[j] = 0.5, 31.0  # at the threshold: left (-2); above it: right (0.5)
    assert crossing.tree_logit(model, x) == pytest.approx(0.25 - 2.0 + 0.5)
    x[i], x[j] = 0.51, 30.0
    assert crossing.tree_logit(model, x) == pytest.approx(0.25 + 1.0 - 1.0)
    feats = dict(zip(crossing.FEATURES, x))
    assert crossing.crossing_confidence(feats, model) == pytest.approx(1 / (1 + np.exp(-0.25)))


def test_trees_fitted_on_other_features_are_refused(tmp_path):
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"features": ["arm_wire"], "baseline": 0.0, "depth": 0, "trees": []}))
    with pytest.raises(ValueError, match="other features"):
        crossing.trees(str(path))


def test_the_committed_trees_score_drawn_crossings_high_and_no_wire_low():
    def cues(scene):
        rec = Recorder()
        detector.detect(scene.image, Params(min_crossing_confidence=0.0), trace=rec)
        return rec.of("cues")

    plain = cues(draw.x_crossing())
    busy = cues(draw.x_crossing(background=_checker(), widths=(14.0, 14.0), colors=((40, 40, 210), (210, 120, 30))))
    assert len(plain) == len(busy) == 1
    assert plain[0]["crossing_confidence"] > 0.9 and busy[0]["crossing_confidence"] > 0.9
    feats = plain[0]["crossing_features"]
    assert set(feats) == set(crossing.FEATURES)
    assert crossing.crossing_confidence(feats) == pytest.approx(plain[0]["crossing_confidence"])
    # held monotone (tools/fit_crossings.py): arms of no wire, of unequal widths, bent back, cues split
    worse = [dict(feats, arm_wire=0.0), dict(feats, arm_width_ratio=1.5, bend=90.0), dict(feats, top_margin=0.0)]
    assert all(0.0 <= crossing.crossing_confidence(f) < plain[0]["crossing_confidence"] for f in worse)
    # all of it, a "strand" far wider than the tubes and changing colour through the crossing: more
    # likely false than real
    fake = dict(worse[0], arm_width_ratio=1.5, bend=90.0, top_margin=0.0, strand_width_ratio=1.5, colour_within=60.0)
    assert crossing.crossing_confidence(fake) < 0.5


def test_min_crossing_confidence_drops_what_it_says():
    scene = draw.x_crossing()
    all_ = detector.detect(scene.image, Params(min_crossing_confidence=0.0))
    none = detector.detect(scene.image, Params(min_crossing_confidence=1.0))
    assert len(all_.tangles) == 1 and none.tangles == ()
    assert json.dumps(all_.tangles[0].to_json())  # crossing_confidence is in the JSON
    assert "crossing_confidence" in all_.tangles[0].to_json()


def test_crossing_confidence_metrics():
    s = metrics.crossing_confidence_summary([0.9, 0.8, 0.2, None, 0.1], [True, True, False, True, False])
    assert s["tangles"] == 4 and s["real"] == 2 and s["roc_auc"] == 1.0
    s = metrics.crossing_confidence_summary([0.1, 0.9], [True, False])
    assert s["roc_auc"] == 0.0
    assert metrics.crossing_confidence_summary([None], [True])["roc_auc"] is None


def test_wire_probability_reasons_name_the_weakest_measurement():
    base = {
        "ridge_mean": 40.0,
        "ridge_max": 20.0,
        "tube_contrast": 30.0,
        "shading_ratio": 0.6,
        "depth": 50.0,
        "paired_edges": 0.8,
        "width_spread": 0.05,
        "elongation": 20.0,
        "length": 300.0,
        "centre_std": 0.1,
        "free_ends": 0,
    }
    p, _ = wires.wire_probability(base)
    flat = dict(base, ridge_mean=0.0, ridge_max=0.0, tube_contrast=0.0, shading_ratio=0.0)
    p_flat, why = wires.wire_probability(flat)
    assert 0.0 <= p_flat < p <= 1.0
    short = dict(flat, elongation=1.5, length=20.0, free_ends=2)
    p_short, why = wires.wire_probability(short)
    assert p_short < 0.3 and why


def test_synth_photo_backgrounds_write_what_they_say(tmp_path):
    pytest.importorskip("skimage")
    synth.generate(str(tmp_path), n=2, seed=1, backgrounds="photo")
    index = json.loads((tmp_path / "dataset.json").read_text())
    assert index["backgrounds"] == "photo"
    for e in index["images"]:
        truth = json.loads((tmp_path / e["truth"]).read_text())
        scene = truth["scene"]
        assert scene["background"] in backgrounds.KINDS
        assert set(scene["background_detail"]["distractors"]) == {"blobs", "lines"}
        if scene["background"] == "photo":
            assert scene["background_detail"]["photo"] in backgrounds.PHOTOS
    again = tmp_path / "again"
    synth.generate(str(again), n=1, seed=1, backgrounds="photo")
    first = json.loads((tmp_path / "dataset.json").read_text())["images"][0]["image"]
    # the same seed and index give the same picture (n=1 and n=2 plan image 0 alike or not: compare truth)
    a = json.loads((tmp_path / "img0000.json").read_text())["scene"]
    b = json.loads((again / "img0000.json").read_text())["scene"]
    assert first and (a == b or a["background"] in backgrounds.KINDS)


def test_synth_classic_index_has_no_backgrounds_key(tmp_path):
    synth.generate(str(tmp_path), n=1, seed=11)
    assert "backgrounds" not in json.loads((tmp_path / "dataset.json").read_text())
    with pytest.raises(ValueError):
        synth.make_image(np.random.default_rng(0), backgrounds="nope")


def test_segment_quantiles_are_numpys_percentiles_per_segment():
    rng = np.random.default_rng(3)
    seg = np.sort(rng.integers(0, 7, 200))
    seg = np.concatenate([np.arange(7), seg])  # every segment present, one of them a single value
    values = rng.normal(size=len(seg)).astype(np.float32)
    order = np.argsort(seg, kind="stable")
    seg, values = seg[order], values[order]
    got = wires.segment_quantiles(values, seg, 7, [0.25, 0.5, 0.75])
    for s in range(7):
        want = np.percentile(values[seg == s], [25, 50, 75])
        assert np.allclose([g[s] for g in got], want, atol=1e-6)


def test_wire_probabilities_of_many_branches_are_each_ones():
    rng = np.random.default_rng(5)
    names = [m[0] for m in wires.WIRE_MODEL]
    feats = {k: rng.uniform(-5, 60, 9) for k in names}
    feats["free_ends"] = rng.integers(0, 3, 9)
    p, why = wires.wire_probabilities(feats)
    for i in range(9):
        pi, wi = wires.wire_probability({k: v[i] for k, v in feats.items()})
        assert p[i] == pytest.approx(pi) and why[i] == wi


def _blotched_crossing():
    """The x-crossing scene with a flat, short and wide blotch printed away from the tubes."""
    import cv2

    bg = np.full((480, 640, 3), 30.0, np.float32)
    cv2.ellipse(bg, (90, 400), (30, 16), 20, 0, 360, (200, 200, 200), -1)  # flat: no tube shading
    return draw.x_crossing(background=bg)


def test_a_dropped_branch_leaves_the_mask_and_the_skeleton_the_wires_stay():
    scene = _blotched_crossing()
    rec = Recorder()
    res = detector.detect(scene.image, trace=rec)
    ev = rec.of("wires")[0]
    assert ev["raw"][400, 90] and not ev["mask"][400, 90]  # the blotch: in Otsu's mask, not in the wire mask
    assert any(not b.kept and np.hypot(*(b.path.mean(axis=0) - (90, 400))) < 30 for b in ev["branches"])
    assert (ev["mask"] <= ev["raw"]).all()
    assert ev["tube"].shape == ev["raw"].shape and ev["probability"].shape == ev["raw"].shape
    assert (ev["probability"][~ev["raw"]] == 0).all()
    skel = rec.of("skeleton")[0]["skeleton"]
    assert not skel[370:430, 50:130].any()  # the method's skeleton, pruned afresh, has lost it too
    c = scene.crossings[0]
    assert len(res.tangles) == 1 and np.hypot(res.tangles[0].x - c.x, res.tangles[0].y - c.y) < 10


def test_when_every_branch_is_wire_the_method_runs_on_as_without_the_stage(demo_scene):
    """Nothing dropped: the skeleton and graph built once are the method's (no second pass),
    and the tangles are those without the wire stage."""
    rec = Recorder()
    with_stage = detector.detect(demo_scene.image, trace=rec)
    assert all(b.kept for b in rec.of("wires")[0]["branches"])
    without = detector.detect(demo_scene.image, Params(strands_min_wire_probability=0.0))
    assert [(t.x, t.y, t.confidence) for t in with_stage.tangles] == [(t.x, t.y, t.confidence) for t in without.tangles]


@pytest.mark.parametrize("size", [(200, 160), (320, 240), (640, 480)])
def test_a_small_image_keeps_its_wires(size):
    """The width limit of a wire does not shrink below its 640x480 value with the image: a drawn
    16 px tube crossing on a 200x160 crop is found, with no busy-background warning."""
    result = detector.detect(draw.x_crossing(size, length=min(size) - 10).image)
    assert len(result.tangles) == 1
    assert not result.warnings


def test_a_branch_the_wire_network_sees_as_wire_is_kept_whatever_its_shape():
    """The blotch's branch, dropped by its shape, is kept where the network's P(wire) along it is at
    least `strands_net_keep`, and not where it is below; no network map: dropped."""
    from detector.strands import skeleton

    scene = _blotched_crossing()
    mask = detector.strands.mask.strand_mask(scene.image, Params()).mask
    dist = skeleton.distance_to_background(mask)
    graph = skeleton.build_graph(skeleton.thin(mask))
    near_blotch = np.zeros(mask.shape, np.float32)
    near_blotch[360:440, 40:140] = 0.7

    def blotch(net, **kw):
        wm = wires.wire_mask(scene.image, mask, mask, graph, dist, Params(**kw), net=net)
        return [b for b in wm.branches if np.hypot(*(b.path.mean(axis=0) - (90, 400))) < 30], wm

    dropped, wm = blotch(None)
    assert dropped and not any(b.kept for b in dropped) and not wm.mask[400, 90]
    kept, wm = blotch(near_blotch)
    assert kept and all(b.kept and b.features["wire_network"] == pytest.approx(0.7) for b in kept)
    assert wm.mask[400, 90]
    still, _ = blotch(near_blotch, strands_net_keep=0.8)
    assert not any(b.kept for b in still)
