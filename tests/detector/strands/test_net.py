"""The wire network (detector/strands/net.py): its working size, what it says of drawn wires and of
a printed pattern, and how it is loaded."""

import threading

import cv2
import numpy as np
import pytest

import detector
from detector import Params, Workspace
from detector.strands import mask as mask_module
from detector.strands import net
from detector.strands.mask import CLEAN_SPLIT, strand_mask
from helpers import synth_image
from tangle_viz.scenes import backgrounds


def test_working_size_is_even_and_scaled_to_the_shorter_side():
    assert net.WORKING_PX == 240 and net.MULTIPLE == 2
    assert net.working_size((480, 640)) == (320, 240)
    assert net.working_size((720, 1280)) == (426, 240)
    assert net.working_size((896, 672)) == (240, 320)
    assert net.working_size((81, 101)) == (100, 80)  # small: its own size, made even


def test_p_wire_is_the_larger_of_the_two_working_sizes(monkeypatch):
    img = np.full((720, 960, 3), 170, np.uint8)
    cv2.polylines(img, [np.array([[40, 600], [300, 200], [620, 520], [920, 120]], np.int32)], False, (60, 60, 60), 5)
    both = net.wire_probability(img)
    alone = []
    for scale in net.SCALES:
        monkeypatch.setattr(net, "SCALES", (scale,))
        alone.append(net.wire_probability(img))
    assert net.working_size(img.shape) == (320, 240) and net.working_size(img.shape, 1.5) == (480, 360)
    np.testing.assert_allclose(both, np.maximum(*alone), atol=1e-6)
    assert not np.allclose(alone[0], alone[1], atol=0.05)  # the two sizes do see it differently


def _checkerboard() -> np.ndarray:
    """A printed colour checkerboard, 640x480 BGR uint8 (no scikit-image needed)."""
    img, _ = backgrounds._checker(np.random.default_rng(7), 640, 480)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def test_drawn_wires_are_wire_and_their_floor_is_not(demo_scene):
    p = net.wire_probability(demo_scene.image)
    assert p.shape == demo_scene.image.shape[:2] and p.dtype == np.float32
    wire = demo_scene.owner >= 0
    assert float(np.median(p[wire])) > 0.8
    assert float(np.mean(p[~wire] >= 0.5)) < 0.02


def test_a_printed_checkerboard_is_not_wire():
    img = _checkerboard()
    otsu = strand_mask(img, Params(strands_wire_mask="otsu")).mask
    mask = strand_mask(img, Params()).mask
    assert otsu.mean() > 0.2  # Otsu passes the squares of one colour
    assert mask.mean() < 0.02


def test_otsu_where_it_looks_like_wires_the_network_on_a_busy_floor(demo_scene):
    plain = strand_mask(demo_scene.image, Params())
    assert plain.source == "otsu" and plain.agreement is None  # Otsu's mask covers little: the network is not asked
    busy_img = _checkerboard()
    busy = strand_mask(busy_img, Params())
    assert busy.source == "net" and busy.agreement < Params().strands_net_agreement
    otsu = strand_mask(busy_img, Params(strands_wire_mask="otsu"))
    assert otsu.source == "otsu" and otsu.agreement is None and otsu.probability is None
    assert strand_mask(demo_scene.image, Params(colors=("red",))).source == "color"  # colours: Otsu and the filter


def _blotched(image: np.ndarray, amplitude: float = 20.0) -> np.ndarray:
    """`image` on a floor of soft colour blotches (an eighth of its size, blurred)."""
    h, w = image.shape[:2]
    rng = np.random.default_rng(0)
    b = cv2.GaussianBlur(rng.normal(0, 1, (h // 8, w // 8, 3)).astype(np.float32), (0, 0), 1.5)
    b = cv2.resize(b, (w, h))
    return np.clip(image.astype(np.float32) + amplitude * b / b.std(), 0, 255).astype(np.uint8)


def test_the_network_where_otsus_threshold_splits_poorly_though_its_mask_agrees(demo_scene):
    p = Params()
    img = _blotched(demo_scene.image, 30.0)
    sm = strand_mask(img, p)
    assert np.count_nonzero(sm.score >= sm.threshold) > 0.08 * sm.score.size  # the network is asked
    assert sm.agreement >= p.strands_net_agreement  # and agrees: Otsu's mask would be kept for that
    assert sm.separability < p.strands_otsu_separability and sm.source == "net"
    assert strand_mask(demo_scene.image, p).separability > 0.9  # the plain floor: split cleanly
    off = strand_mask(img, Params(strands_otsu_separability=0.0))
    assert off.source == "otsu" and off.agreement == sm.agreement
    r = detector.detect(img)
    assert any("splits the wires from it poorly" in w and "give --mask or --color" in w for w in r.warnings)
    # the demo scene's crossings, found on the network's mask, well within the evaluation's 20 px
    # (the left one, where the red tube passes under the blue at a shallow angle, 10.9 px off with
    # round 10's network, 6.8 px with round 9's; the other under 1 px with both)
    assert len(r.tangles) == len(demo_scene.crossings) == 2
    errors = sorted(
        np.hypot(t.x - c.x, t.y - c.y)
        for t, c in zip(sorted(r.tangles, key=lambda t: t.x), sorted(demo_scene.crossings, key=lambda c: c.x))
    )
    assert errors[0] < 2 and errors[1] < 12


def test_a_split_not_quite_clean_where_otsus_mask_is_small_asks_the_network_only_to_add_wires(demo_scene):
    img = _blotched(demo_scene.image, 12.0)
    sm = strand_mask(img, Params())
    assert np.count_nonzero(sm.score >= sm.threshold) < 0.08 * sm.score.size
    assert Params().strands_otsu_separability <= sm.separability < CLEAN_SPLIT
    assert sm.source == "otsu" and sm.probability is not None  # asked, but Otsu's mask stays
    otsu = strand_mask(img, Params(strands_wire_mask="otsu"))
    assert otsu.probability is None and not (otsu.mask & ~sm.mask).any()


def test_a_poor_split_uses_the_networks_mask_even_where_otsus_mask_is_small(demo_scene):
    img = _blotched(demo_scene.image, 20.0)
    sm = strand_mask(img, Params())
    assert np.count_nonzero(sm.score >= sm.threshold) < 0.08 * sm.score.size
    assert sm.separability < Params().strands_otsu_separability and sm.source == "net"
    assert len(detector.detect(img).tangles) == len(demo_scene.crossings) == 2


def test_thin_wires_on_a_checkerboard_print_are_found_by_the_networks_mask():
    # photo development image 27: Otsu's mask is small (6%) but splits the print poorly (0.64) and
    # breaks the thin orange and green wires; with it and the network's additions 9 of the 17
    # crossings were found (issue 16, round 10)
    pytest.importorskip("skimage")  # `synth --backgrounds photo` draws from its photographs too
    img, truth = synth_image(60, 1, 27, backgrounds="photo")
    sm = strand_mask(img, Params())
    assert np.count_nonzero(sm.score >= sm.threshold) < 0.08 * sm.score.size
    assert sm.separability < Params().strands_otsu_separability and sm.source == "net"
    tangles = detector.detect(img).tangles
    found = sum(any(np.hypot(t.x - c["x"], t.y - c["y"]) < 30 for t in tangles) for c in truth["crossings"])
    assert len(truth["crossings"]) == 17 and found >= 11


def test_a_clean_split_where_otsus_mask_is_small_does_not_ask_the_network(demo_scene):
    sm = strand_mask(demo_scene.image, Params())
    assert sm.separability >= CLEAN_SPLIT and sm.probability is None and sm.source == "otsu"


def test_a_split_under_strands_otsu_separability_uses_the_network_even_above_clean_split(demo_scene):
    # the knob's meaning holds where it is set above CLEAN_SPLIT: Otsu's mask is kept only where
    # it splits at least that cleanly
    p = Params(strands_otsu_separability=0.99)
    sm = strand_mask(demo_scene.image, p)
    assert CLEAN_SPLIT <= sm.separability < 0.99 and sm.source == "net"


def test_a_thick_flat_band_on_a_plain_floor_keeps_otsus_mask():
    thick = np.full((240, 320, 3), 230, np.uint8)  # 12% of the image
    cv2.line(thick, (20, 120), (300, 120), (40, 40, 200), 34)
    asked = strand_mask(thick, Params())
    # no wire to the network (far wider than its training scenes' wires), but split cleanly
    assert asked.probability is not None and asked.agreement < Params().strands_net_agreement
    assert asked.separability >= CLEAN_SPLIT and asked.source == "otsu"


def test_a_busy_floor_is_said_in_the_warnings():
    r = detector.detect(_checkerboard())
    assert any("background is busy" in w and "give --mask or --color" in w for w in r.warnings), r.warnings


def test_the_network_is_loaded_once_per_workspace_and_thread(demo_scene):
    ws = Workspace()
    loads = []

    def load(path):
        loads.append(path)
        return object()

    first = ws.model("x", load)
    assert ws.model("x", load) is first and len(loads) == 1
    other = []
    t = threading.Thread(target=lambda: other.append(ws.model("x", load)))
    t.start()
    t.join()
    assert other[0] is not first and len(loads) == 2
    assert Workspace().model("x", load) is not first


def test_the_default_method_still_finds_the_demo_crossings(demo_scene):
    r = detector.detect(demo_scene.image)
    assert len(r.tangles) == len(demo_scene.crossings)


def test_the_onnx_file_is_what_the_training_script_writes():
    onnx = pytest.importorskip("onnx")
    from onnx import numpy_helper

    model = onnx.load(net.PATH)
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    weights = {op[1]: (inits[f"{op[1]}.w"], inits[f"{op[1]}.b"]) for op in net.CONVS}
    for _, name, _, cin, cout, k, *_ in net.CONVS:
        assert weights[name][0].shape == (cout, cin, k, k) and weights[name][1].shape == (cout,), name
    assert net.onnx_model(weights).graph == model.graph


def test_missing_wires_are_the_networks_wires_apart_from_otsus_not_its_rims():
    """Otsu's mask has one wire; the network sees it a little wider and a second wire crossing it:
    the second is added, up to the first, and the network's rim along the first (a working pixel,
    2 px here) is not."""
    from detector.strands.mask import missing_wires

    otsu = np.zeros((480, 640), np.uint8)
    cv2.line(otsu, (20, 240), (620, 240), 1, 12)
    net_map = np.zeros_like(otsu)
    cv2.line(net_map, (20, 240), (620, 240), 1, 16)  # 2 px of rim on either side
    cv2.line(net_map, (320, 20), (320, 460), 1, 10)  # a wire Otsu misses
    added = missing_wires(net_map.view(bool), otsu.view(bool), 300)
    assert added[100, 320] and added[380, 320]  # the missed wire, on both sides of the first
    assert added[240 - 7, 320] and added[240 + 7, 320]  # grown back to the first one's edge
    assert not added[240 - 7, 100] and not added[240 + 7, 100]  # the rim along Otsu's wire stays out
    small = np.zeros_like(otsu)
    cv2.circle(small, (100, 100), 6, 1, -1)  # a speck of the network's: under the area
    assert not missing_wires(small.view(bool), otsu.view(bool), 300).any()


def test_a_faint_thin_wire_otsus_mask_breaks_into_dashes_is_joined_from_the_network():
    """Otsu's mask has a thin faint wire (4 px) only in dashes of 10 px every 35 px, which the
    network sees whole: the gaps between the dashes are added (none of them two working pixels
    from Otsu's mask over a whole `min_area_px`), so the wire is one piece again."""
    from detector.strands.mask import missing_wires

    net_map = np.zeros((480, 640), np.uint8)
    cv2.line(net_map, (320, 20), (320, 460), 1, 4)
    otsu = np.zeros_like(net_map)
    for y in range(20, 460, 35):
        otsu[y : y + 10] = net_map[y : y + 10]
    added = missing_wires(net_map.view(bool), otsu.view(bool), 300)
    gaps = [y + 22 for y in range(20, 420, 35)]
    assert all(added[y, 320] for y in gaps)
    n, _ = cv2.connectedComponents((added | otsu.view(bool)).view(np.uint8))
    assert n == 2  # the floor and one wire


def test_the_pale_rope_otsus_mask_misses_is_joined_from_the_network(tmp_path):
    """The classic development set's image 14 (`synth --n 60 --seed 7`): a pale rope on a woven floor,
    missing from Otsu's mask, crosses three wires. The network's wire is joined to Otsu's mask, its
    crossings are found (4 of the 5, 2 with Otsu's mask alone), and the recording outlines what
    was joined."""
    from tangle_viz.viz.rrdio import read_entities
    from tangle_viz.viz.stream import write_recording

    image, truth = synth_image(60, 7, 14)
    sm = strand_mask(image, Params())
    assert sm.source == "otsu" and sm.added is not None and sm.added.mean() > 0.01

    def found(res):
        return sum(any(np.hypot(t.x - c["x"], t.y - c["y"]) < 20 for t in res.tangles) for c in truth["crossings"])

    assert len(truth["crossings"]) == 5
    assert found(detector.detect(image, Params(strands_wire_mask="otsu"))) == 2
    path = tmp_path / "pale.rrd"
    res = write_recording(path, image, Params(), method="strands")
    assert found(res) >= 4
    ents = read_entities(path)
    assert "/strands/net_added" in ents
    assert "joined to it" in ents["/strands/mask_info"][0]["TextDocument:text"][0]


def test_shadows_are_darker_than_the_floor_in_its_colour_where_the_network_sees_no_wire():
    """A brown floor with a band of its colour a third darker (a shadow), a deeper shadow whose
    colour fades with its light, a dark blue band (a dark wire the network misses) and a red wire:
    only the two shadow bands are shadows; the wires are not, and neither is the shadow where the
    network sees a wire."""
    img = np.full((240, 320, 3), (100, 120, 150), np.uint8)
    img[60:72] = (66, 80, 100)  # the shadow: the floor's colour, darker (a and b within 6 of it)
    img[90:102] = (45, 52, 62)  # a deep shadow, greyer: a and b 15 from the floor's
    img[120:132] = (90, 40, 20)  # dark blue
    img[180:192] = (30, 30, 200)  # red
    prob = np.zeros(img.shape[:2], np.float32)
    prob[180:192] = 0.9
    prob[60:72, 250:] = 0.9  # a wire the network sees there
    sh = mask_module.shadows(img, prob)
    assert sh[62:70, 20:240].all() and not sh[62:70, 260:].any()
    assert sh[92:100].all()
    assert not sh[120:132].any() and not sh[180:192].any()
    assert not sh[:50].any() and not sh[200:].any()  # the floor


def test_a_ropes_shadow_leaves_otsus_mask_and_the_crossing_beside_it_is_found(tmp_path, monkeypatch):
    """The classic development set's image 35 (`synth --n 60 --seed 7`): a white rope and its soft
    shadow cross a green one on concrete; Otsu's mask (split 0.84: the network is asked) takes the
    shadow in, which joins the crossing to the floor. Without the shadow the crossing is found, and
    the recording outlines what was dropped and says why. (With the shadow left in, a
    T-junction of the rope's skeleton finds it too: `strands.tees`, turned off here.)"""
    from tangle_viz.viz.rrdio import read_entities
    from tangle_viz.viz.stream import write_recording

    image, truth = synth_image(60, 7, 35)
    c = truth["crossings"][0]
    assert (round(c["x"]), round(c["y"])) == (1226, 459)

    def found(res):
        return any(np.hypot(t.x - c["x"], t.y - c["y"]) < 20 for t in res.tangles)

    no_tees = Params(strands_tee_confidence=1.01)
    sm = strand_mask(image, Params())
    assert sm.source == "otsu" and sm.shadow is not None and sm.shadow.mean() > 0.01
    path = tmp_path / "shadow.rrd"
    assert found(write_recording(path, image, no_tees, method="strands"))
    ents = read_entities(path)
    assert "/strands/net_shadow" in ents
    assert "a wire's shadow" in ents["/strands/mask_info"][0]["TextDocument:text"][0]
    monkeypatch.setattr(mask_module, "SHADOW_P", 0.0)  # no shadows
    assert not found(detector.detect(image, no_tees))


def test_the_deep_shadows_between_two_ropes_leave_the_mask_and_every_crossing_is_found():
    """The classic development set's image 35 (`synth --n 60 --seed 7`): ropes on concrete whose
    deep shadows, greyer than the floor, join two of them beside a crossing (`mask.shadows`: a and
    b within 24 of the floor's; within 8 the shadow stayed and the crossing was lost, issue 16
    round 34). All eight crossings are found, none false."""
    from tangle_viz.evaluation import metrics

    image, truth = synth_image(60, 7, 35)
    res = detector.detect(image, Params())
    at = [(c["x"], c["y"]) for c in truth["crossings"]]
    assert len(at) == 8
    near = [min(np.hypot(t.x - x, t.y - y) for t in res.tangles) for x, y in at]
    assert max(near) < metrics.match_radius_px(image.shape[1], image.shape[0]) and len(res.tangles) == 8


def test_the_floor_between_three_close_crossings_stays_open_in_the_networks_mask(monkeypatch):
    """Three wires crossing close together enclose a small triangle of floor (about 230 px here):
    Otsu's mask fills such a hole (a highlight, a rope's groove); the network's keeps it, since
    filled it is a blob and the three crossings are lost."""
    img = _checkerboard()
    prob = np.zeros(img.shape[:2], np.float32)
    for (x0, y0), (x1, y1) in (((150, 285), (490, 285)), ((220, 440), (370, 150)), ((420, 440), (270, 150))):
        cv2.line(prob, (x0, y0), (x1, y1), 1.0, 9)
    monkeypatch.setattr(mask_module, "wire_probability", lambda image, ws=None: prob)
    sm = strand_mask(img, Params())
    assert sm.source == "net"
    _, floor = cv2.connectedComponents((prob < 0.5).astype(np.uint8), connectivity=4)
    enclosed = floor == floor[275, 320]  # the triangle's floor
    knob = Params().strands_max_hole_px
    assert 0.5 * knob < np.count_nonzero(enclosed) < knob  # Otsu's mask would fill it
    assert sm.mask[enclosed].mean() < 0.5  # kept open (but for its corners, which the closing fills)
    filled = strand_mask(img, Params(strands_max_hole_px=2 * np.count_nonzero(enclosed) + 2))
    assert filled.source == "net" and filled.mask[enclosed].all()  # under half the knob: filled


def test_the_busy_warning_never_shows_the_separability_equal_to_its_threshold():
    """0.797 against 0.80 read "separability 0.80, below 0.80" (seen on photo dev image 103)."""
    from types import SimpleNamespace

    from detector.strands.method import busy_warning

    p = Params()
    for sep in (0.797, 0.7999, 0.42):
        sm = SimpleNamespace(agreement=1.0, separability=sep)
        w = busy_warning(sm, Params(strands_otsu_separability=0.8))
        shown = float(w.split("separability ")[1].split(",")[0])
        assert shown < 0.8 and shown <= sep < shown + 0.01, w
    assert "looks like wire" in busy_warning(SimpleNamespace(agreement=0.1, separability=0.9), p)
