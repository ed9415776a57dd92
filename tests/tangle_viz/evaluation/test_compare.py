"""`tangle-viz compare`: two settings on one image, both trees in one recording."""

from __future__ import annotations

import json

import cv2
import pytest

import detector
from detector import Params
from helpers import demo_scene, rrd_verify
from tangle_viz import cli
from tangle_viz.config import to_toml
from tangle_viz.evaluation.compare import match_tangles
from tangle_viz.viz.rrdio import has_blueprint, read_entities

# run b counts a crossing seen by a single pass: it finds more tangles than run a
SETTING_A = Params()
SETTING_B = Params(min_passes=1, blur_sigma=2.0)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    image = d / "demo.png"
    cv2.imwrite(str(image), demo_scene((320, 240)).image)
    a, b = d / "a.toml", d / "b.toml"
    a.write_text(to_toml(SETTING_A))
    b.write_text(to_toml(SETTING_B))
    rrd, js = d / "out" / "cmp.rrd", d / "cmp.json"
    code = cli.main(
        [
            "compare",
            str(image),
            "--method",
            "paper",
            "--config",
            str(a),
            "--config",
            str(b),
            "--save",
            str(rrd),
            "--json",
            str(js),
        ]
    )
    assert code == 0
    return {
        "dir": d,
        "image": image,
        "rrd": rrd,
        "summary": json.loads(js.read_text()),
        "ents": read_entities(rrd),
        "a": a,
        "b": b,
    }


def test_recording_holds_both_trees(compared):
    ents = compared["ents"]
    for run in ("a", "b"):
        for e in (
            "input/image",
            "input/mask",
            "input/blurred",
            "params",
            "decisions",
            "tangles/crosshair",
            "tangles/over",
            "tangles/under",
            "passes/N/edges",
            "passes/SW/binary",
            "passes/E/window/box",
            "plots/threshold/NW",
        ):
            assert f"/{run}/{e}" in ents, (run, e)
    # nothing is logged outside the two prefixes but the summary
    assert {k.split("/")[1] for k in ents if k != "/"} == {"a", "b", "compare"}
    assert has_blueprint(compared["rrd"])


def test_each_tree_holds_its_own_parameters_and_tangles(compared):
    ents, summary = compared["ents"], compared["summary"]
    for run, setting in (("a", SETTING_A), ("b", SETTING_B)):
        text = ents[f"/{run}/params"][0]["TextDocument:text"][0]
        assert f"| `min_passes` | `{setting.min_passes}` |" in text
        assert f"| `blur_sigma` | `{setting.blur_sigma}` |" in text
        assert summary[run]["params"] == setting.to_dict()
        labels = ents[f"/{run}/tangles/over"][-1]["LineStrips2D:labels"]
        assert len(labels) == len(summary[run]["tangles"])
    # the JSON says what detect would have found with each setting
    image = cv2.imread(str(compared["image"]))
    for run, setting in (("a", SETTING_A), ("b", SETTING_B)):
        expected = [t.to_json() for t in detector.detect(image, setting, method="paper").tangles]
        assert summary[run]["tangles"] == expected


def test_both_runs_share_the_timelines(compared):
    ents = compared["ents"]
    steps = {run: [r["step"] for r in ents[f"/{run}/passes/N/window/box"]] for run in ("a", "b")}
    # both start at the first step, so scrubbing `step` moves both windows at once
    assert min(steps["a"]) == min(steps["b"]) == 1
    assert all(r["image"] == 0 for run in ("a", "b") for r in ents[f"/{run}/input/image"])


def test_tangles_found_by_one_run_only_are_ringed(compared):
    ents, s = compared["ents"], compared["summary"]
    assert len(s["b"]["tangles"]) > len(s["a"]["tangles"])  # the setting was chosen for this
    assert s["only_b"], "run b should find tangles run a does not"
    assert len(s["matched"]) + len(s["only_a"]) == len(s["a"]["tangles"])
    assert len(s["matched"]) + len(s["only_b"]) == len(s["b"]["tangles"])
    rings = ents["/b/only/rings"][-1]
    assert len(rings["LineStrips2D:strips"]) == len(s["only_b"])
    assert rings["LineStrips2D:show_labels"] == [False]  # words on hover, clear of the tangles' labels
    for strip, j in zip(rings["LineStrips2D:strips"], s["only_b"]):
        t = s["b"]["tangles"][j]
        cx = sum(p[0] for p in strip[:-1]) / (len(strip) - 1)
        cy = sum(p[1] for p in strip[:-1]) / (len(strip) - 1)
        assert abs(cx - (t["x"] + 0.5)) < 0.6 and abs(cy - (t["y"] + 0.5)) < 0.6
    assert all(label.startswith("only b") for label in rings["LineStrips2D:labels"])
    if not s["only_a"]:
        assert "/a/only/rings" not in ents
    doc = ents["/compare"][0]["TextDocument:text"][0]
    assert "| `min_passes` | `3` | `1` |" in doc and "## only in b" in doc


def test_recording_verifies_and_no_temp_file(compared):
    rrd = compared["rrd"]
    out = rrd_verify(rrd)
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in rrd.parent.iterdir()) == ["cmp.rrd"]


def test_match_tangles_pairs_each_once():
    T = lambda x, y: detector.Tangle(x, y, 0.5, 0.0, 90.0, "N", 0)  # noqa: E731
    a = [T(10, 10), T(100, 100), T(200, 50)]
    b = [T(12, 11), T(104, 100), T(103, 101), T(400, 400)]
    pairs, only_a, only_b = match_tangles(a, b, radius=10)
    assert [(i, j) for i, j, _ in pairs] == [(0, 0), (1, 2)]  # (1, 2) is the nearer of the two
    assert only_a == [2] and only_b == [1, 3]
    assert match_tangles(a, [], 10) == ([], [0, 1, 2], [])


@pytest.mark.parametrize(
    "configs, extra, word",
    [
        ("a", [], "exactly twice"),
        ("abb", [], "exactly twice"),
        ("ab", ["--method", "nope"], "unknown method"),
        ("ab", ["--set", "window_width=2"], "window_width"),
        ("ab", ["--match-radius", "-1"], "--match-radius"),
    ],
)
def test_bad_usage_writes_nothing(compared, capsys, configs, extra, word):
    out_dir = compared["dir"] / "bad"
    argv = ["compare", str(compared["image"]), "--save", str(out_dir / "x.rrd"), *extra]
    for c in configs:
        argv += ["--config", str(compared[c])]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2 and word in err and err.count("\n") == 1
    assert not out_dir.exists()


def test_save_must_be_rrd(compared, capsys):
    out = compared["dir"] / "x.txt"
    code = cli.main(
        [
            "compare",
            str(compared["image"]),
            "--config",
            str(compared["a"]),
            "--config",
            str(compared["b"]),
            "--save",
            str(out),
        ]
    )
    assert code == 2 and ".rrd" in capsys.readouterr().err and not out.exists()


def test_unreadable_image_is_one_line_error(compared, capsys, tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    code = cli.main(
        [
            "compare",
            str(bad),
            "--config",
            str(compared["a"]),
            "--config",
            str(compared["b"]),
            "--save",
            str(tmp_path / "c.rrd"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and "broken.png" in err and err.count("\n") == 1
    assert not (tmp_path / "c.rrd").exists()
