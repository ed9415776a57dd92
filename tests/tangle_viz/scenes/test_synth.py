"""The synthetic data set: truth matches the drawing, same seed same bytes, the paper's mix."""

import json
import math
import os
import re

import cv2
import numpy as np
import pytest

from tangle_viz.commands import synth as synth_command
from tangle_viz.scenes import draw, synth


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    synth.generate(str(out), n=3, seed=11)
    return out


def _centre_line(truth, sid):
    s = next(s for s in truth["strands"] if s["id"] == sid)
    return draw.resample(np.array(s["points"], float), 1.0), s["thickness"]


def _read_label(folder, truth):
    return cv2.imread(os.path.join(folder, truth["label"]), cv2.IMREAD_UNCHANGED)


def test_strand_on_top_covers_the_whole_crossing():
    """Near every crossing the upper strand's centre line is visible throughout and the lower
    one's is hidden where it passes beneath: the crossing looks the same way round all over,
    not just at its centre pixel."""
    checked = 0
    for i in range(4):
        size = synth.SMALL if i % 2 == 0 else synth.LARGE
        _, label, truth = synth.make_image(np.random.default_rng([5, i]), size, True)
        assert truth["crossings"], "images drawn with crossings have at least one"
        for c in truth["crossings"]:
            over_pts, w_over = _centre_line(truth, c["over"])
            under_pts, w_under = _centre_line(truth, c["under"])
            assert label[int(round(c["y"])), int(round(c["x"]))] == c["over"]
            if c["self"]:
                continue  # one strand: both branches carry the same id
            d_over = np.hypot(*(over_pts - [c["x"], c["y"]]).T)
            d_under = np.hypot(*(under_pts - [c["x"], c["y"]]).T)
            on_top = over_pts[d_over <= w_under / 2]
            hidden = under_pts[d_under <= max(w_over / 2 - 2, 1)]
            ys, xs = np.round(on_top[:, 1]).astype(int), np.round(on_top[:, 0]).astype(int)
            assert (label[ys, xs] == c["over"]).all()
            ys, xs = np.round(hidden[:, 1]).astype(int), np.round(hidden[:, 0]).astype(int)
            assert (label[ys, xs] != c["under"]).all()
            checked += 1
    assert checked > 0


def test_crossing_fields_and_angles_agree_with_the_centre_lines():
    _, _, truth = synth.make_image(np.random.default_rng([6, 0]), synth.SMALL, True)
    w, h = truth["width"], truth["height"]
    assert truth["crossings"]
    for c in truth["crossings"]:
        assert 0 <= c["x"] < w and 0 <= c["y"] < h
        assert c["self"] == (c["over"] == c["under"])
        for sid, ang in ((c["over"], c["over_angle_deg"]), (c["under"], c["under_angle_deg"])):
            assert 0 <= ang < 180
            pts, _ = _centre_line(truth, sid)
            # the strand passes through the crossing (a self-crossing twice), once along `ang`
            near = np.nonzero(np.hypot(*(pts - [c["x"], c["y"]]).T) < 3.0)[0]
            assert len(near)
            diffs = []
            for k in near:
                a, b = pts[max(k - 4, 0)], pts[min(k + 4, len(pts) - 1)]
                local = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0])) % 180
                diffs.append(min(abs(local - ang) % 180, 180 - abs(local - ang) % 180))
            assert min(diffs) < 12


def test_same_seed_same_bytes_other_seed_other_images(small_set, tmp_path):
    again = tmp_path / "again"
    synth.generate(str(again), n=3, seed=11)
    names = sorted(os.listdir(small_set))
    assert names == sorted(os.listdir(again))
    for name in names:
        assert (small_set / name).read_bytes() == (again / name).read_bytes(), name
    other, _, _ = synth.make_image(np.random.default_rng([12, 0]), synth.SMALL, True)
    first, _, _ = synth.make_image(np.random.default_rng([11, 0]), synth.SMALL, True)
    assert not np.array_equal(other, first)


def test_files_index_and_truth_format(small_set):
    index = json.loads((small_set / "dataset.json").read_text())
    assert index["n"] == 3 and len(index["images"]) == 3
    for e in index["images"]:
        truth = json.loads((small_set / e["truth"]).read_text())
        img = cv2.imread(str(small_set / e["image"]))
        assert img.shape == (truth["height"], truth["width"], 3) == (e["height"], e["width"], 3)
        assert e["image"].endswith(".jpg") == (truth["scene"]["jpeg_quality"] is not None)
        assert len(truth["crossings"]) == e["crossings"]
        label = _read_label(small_set, truth)
        assert label.shape == img.shape[:2]
        ids = {s["id"] for s in truth["strands"]}
        assert set(np.unique(label)) - {0} <= ids
        for s in truth["strands"]:
            assert re.fullmatch(r"#[0-9a-f]{6}", s["color"])
            assert s["kind"] in ("wire", "rope", "hose")
            assert 6.0 <= s["thickness"] <= 30.0
            assert len(s["points"]) >= 2
        for c in truth["crossings"]:
            assert {c["over"], c["under"]} <= ids
            assert set(c) == {"x", "y", "over", "under", "over_angle_deg", "under_angle_deg", "self"}


def test_size_mix_and_share_without_crossings():
    plan = synth.plan_images(100, seed=3)
    sizes = [s for s, _ in plan]
    assert sizes.count((640, 480)) == 70 and sizes.count((1280, 720)) == 30
    plain = sum(1 for _, crossing in plan if not crossing)
    assert 10 <= plain <= 15
    assert synth.plan_images(100, seed=3) == plan
    assert synth.plan_images(100, seed=4) != plan  # which images are large depends on the seed


def test_images_without_crossings_have_none_drawn():
    for i in range(3):
        _, label, truth = synth.make_image(np.random.default_rng([8, i]), synth.SMALL, False)
        assert truth["crossings"] == []
        # nothing lies on anything: every strand is one piece, no gap where another passes
        for s in truth["strands"]:
            n, _ = cv2.connectedComponents((label == s["id"]).astype(np.uint8), connectivity=8)
            assert n - 1 == 1, (i, s["id"])


def test_some_images_have_self_crossing_loops():
    for i in range(6):  # the first that has one will do
        _, _, truth = synth.make_image(np.random.default_rng([9, i]), synth.SMALL, True)
        if any(c["self"] for c in truth["crossings"]):
            break
    else:
        pytest.fail("none of 6 images has a strand crossing itself")


def test_cli_bad_arguments_exit_2_with_one_line(tmp_path, capsys):
    for argv in ([str(tmp_path / "o"), "--n", "0"], [str(tmp_path / "o"), "--n", "x"], [], [__file__]):
        with pytest.raises(SystemExit) as e:
            synth_command.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err
    assert not (tmp_path / "o").exists()


def test_cli_writes_the_set(tmp_path, capsys):
    assert synth_command.main([str(tmp_path / "o"), "--n", "1", "--seed", "2"]) == 0
    assert "wrote 1 images" in capsys.readouterr().out
    names = os.listdir(tmp_path / "o")
    assert "dataset.json" in names and "img0000.json" in names
    assert not [n for n in names if n.endswith(".tmp")]


def test_cli_progress_only_on_a_terminal_or_when_asked(tmp_path, capsys):
    assert synth_command.main([str(tmp_path / "a"), "--n", "2", "--seed", "2"]) == 0
    assert capsys.readouterr().err == ""  # not a terminal here
    assert synth_command.main([str(tmp_path / "b"), "--n", "2", "--seed", "2", "--progress"]) == 0
    cap = capsys.readouterr()
    assert "synth [" in cap.err and "2/2 images" in cap.err and "wrote 2 images" in cap.out
    assert sorted(os.listdir(tmp_path / "a")) == sorted(os.listdir(tmp_path / "b"))


def test_plied_texture_stripes_the_rope_and_matte_has_no_highlight():
    pts = draw.line((160, 120), 0.0, 260)
    smooth = draw.render([draw.Strand(pts, 20, (120, 170, 200))], (320, 240), (0, 0, 0))
    rope = draw.render([draw.Strand(pts, 20, (120, 170, 200), texture="plied", gloss=0.0)], (320, 240), (0, 0, 0))
    # brightness along a line just off the axis: constant on a smooth tube, striped on a rope
    row_s = smooth.image[124, 60:260].astype(float).mean(axis=1)
    row_r = rope.image[124, 60:260].astype(float).mean(axis=1)
    assert row_s.std() < 1.0
    assert row_r.std() > 8.0
    assert rope.image[120, 60:260].max() < smooth.image[120, 60:260].max()  # no specular peak
    # same outline and ownership: the texture changes the look, not the geometry
    assert np.array_equal(smooth.owner, rope.owner)
    with pytest.raises(ValueError):
        draw.render([draw.Strand(pts, 20, texture="velvet")], (320, 240))


def test_render_window_matches_a_full_frame_shadow():
    """render only touches a window around each piece; outside the tube and its shadow's
    reach the background stays exactly as given."""
    bg = np.random.default_rng(0).integers(0, 255, (240, 320, 3)).astype(np.uint8)
    sc = draw.render([draw.Strand(draw.line((160, 120), 30, 120), 12)], (320, 240), bg)
    yy, xx = np.mgrid[0:240, 0:320]
    # half length + radius + shadow offset + blur radius (4 sigma) + a pixel
    far = np.hypot(xx - 160, yy - 120) > 60 + 6 + 5 + 12 + 1
    assert np.array_equal(sc.image[far], bg[far])
    assert not np.array_equal(sc.image, bg)
