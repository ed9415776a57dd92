"""Result.to_dict / to_json: the JSON line of `tangle-viz detect`, from one place; channel order."""

import json

import numpy as np
import pytest

import detector
from detector import Params, Result, Tangle
from tangle_viz.report import dumps, result_record


def test_to_dict_is_the_documented_json_line_in_its_order():
    t = Tangle(1.234, 5.678, 0.912345, 30.0, 120.0, "strands", -1, ("strands",), 1, 0.87654)
    r = Result(640, 480, "strands", (t,), ("look out",), Params(colors="red"), 12.3456)
    d = r.to_dict("a.jpg")
    assert list(d) == [
        "image",
        "width",
        "height",
        "method",
        "params",
        "elapsed_ms",
        "tangles",
        "strands",
        "groups",
        "warnings",
    ]
    assert d["params"]["colors"] == ["red"] and d["elapsed_ms"] == 12.35
    assert d["tangles"][0]["x"] == 1.23 and d["tangles"][0]["pass"] == "strands"
    assert d["tangles"][0]["crossing_confidence"] == 0.8765
    assert json.loads(r.to_json("a.jpg")) == d
    assert r.to_json("a.jpg") == dumps(result_record("a.jpg", r))  # the command line's own line
    assert "image" not in Result(3, 3, "paper").to_dict() and "warnings" not in Result(3, 3, "paper").to_dict()


def test_detect_fills_in_params_and_time(x_crossing):
    p = Params(blur_sigma=2)
    r = detector.detect(x_crossing().image, p)
    assert r.params == p and r.elapsed_ms > 0
    d = r.to_dict()
    assert d["params"] == p.to_dict() and len(d["tangles"]) == 1


def test_rgb_input_with_channel_order(demo_scene):
    bgr = np.ascontiguousarray(demo_scene.image)
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    colors = Params(colors="red, blue")
    want = detector.detect(bgr, colors).tangles
    assert want
    assert detector.detect(rgb, colors).tangles != want  # RGB read as BGR: red is blue, blue is orange
    assert detector.detect(rgb, colors, channel_order="rgb").tangles == want
    assert detector.detect(rgb, colors, channel_order="RGB").tangles == want
    with pytest.raises(ValueError, match="channel_order must be 'bgr' or 'rgb'"):
        detector.detect(bgr, channel_order="bgra")


def test_json_angles_stay_below_180_after_rounding():
    """179.99999999999997 rounded is 180.0, outside the contract's [0, 180): it is 0."""
    from detector.result import Tangle

    t = Tangle(1.0, 2.0, 0.9, 179.99999999999997, 179.996, "strands", -1, ("strands",), 1, 0.8)
    d = t.to_json()
    assert (d["over_angle_deg"], d["under_angle_deg"]) == (0.0, 0.0)
    assert Tangle(1.0, 2.0, 0.9, 179.994, 0.004, "N", 0).to_json()["over_angle_deg"] == 179.99
