"""Parameters as files: TOML loading, validation messages, `--set`, and `tangle-viz params`."""

from __future__ import annotations

import json
import tomllib

import cv2
import pytest

from detector import Params
from tangle_viz import cli
from tangle_viz.config import build_params, load_config, parse_value, to_toml
from tangle_viz.errors import UsageError
from tangle_viz.viz.rrdio import read_entities


def write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def usage_error(**kw) -> str:
    with pytest.raises(UsageError) as e:
        build_params(**kw)
    return str(e.value)


# --- loading ---------------------------------------------------------------------------------------


def test_good_file_under_params_table(tmp_path):
    path = write(tmp_path, '[params]\nblur_sigma = 2.5\nwindow_width = 48\ncolors = ["red", "#00ff00"]\n')
    p = build_params(path)
    assert (p.blur_sigma, p.window_width, p.colors) == (2.5, 48, ("red", "#00ff00"))
    assert p.window_height == Params().window_height  # untouched knobs keep their defaults


def test_good_file_with_top_level_keys(tmp_path):
    p = build_params(write(tmp_path, "min_passes = 2\nwindow_stride = 16\n"))
    assert (p.min_passes, p.window_stride) == (2, 16)


def test_integer_valued_float_is_accepted_for_int_knob(tmp_path):
    assert build_params(write(tmp_path, "[params]\nwindow_width = 96.0\n")).window_width == 96


@pytest.mark.parametrize(
    "text, words",
    [
        ("[params]\nsigma = 2\n", ["sigma", "unknown", "blur_sigma"]),  # names the key and suggests the knob
        ("[params]\nblurr_sigma = 2\n", ["blurr_sigma", "blur_sigma"]),
        ("[params]\nnot_a_knob = 1\n", ["not_a_knob", "tangle-viz params"]),
    ],
)
def test_unknown_key_is_rejected_by_name(tmp_path, text, words):
    path = write(tmp_path, text)
    msg = usage_error(config=path)
    assert str(path) in msg
    for w in words:
        assert w in msg


@pytest.mark.parametrize(
    "text, words",
    [
        ('[params]\nblur_sigma = "wide"\n', ["blur_sigma", "number", "[0, 20]", "'wide'"]),
        ("[params]\nwindow_width = 6.5\n", ["window_width", "integer", "[8, 4096]", "6.5"]),
        ("[params]\nwindow_width = true\n", ["window_width", "integer", "[8, 4096]"]),
        ('[params]\ncolor_mode = "lab"\n', ["color_mode", "'hue'", "'rgb'", "'lab'"]),
        ("[params]\ncolor_mode = 3\n", ["color_mode", "'hue'", "'rgb'"]),
        ('[params]\ncolors = ["mauve-ish"]\n', ["colors", "mauve-ish", "#rrggbb"]),
        ("[params]\ncolors = 5\n", ["colors", "list"]),
        ("[params]\nblur_ksize = 4\n", ["blur_ksize", "odd"]),
    ],
)
def test_bad_value_names_key_and_allowed_values(tmp_path, text, words):
    msg = usage_error(config=write(tmp_path, text))
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize(
    "key, value, bounds",
    [
        ("window_width", 4, "[8, 4096]"),
        ("blur_sigma", 21, "[0, 20]"),
        ("min_confidence", -0.1, "[0, 1]"),
        ("min_passes", 9, "[1, 8]"),
        ("max_megapixels", 0, "[0.0001, 10000]"),
    ],
)
def test_out_of_range_names_key_and_range(tmp_path, key, value, bounds):
    msg = usage_error(config=write(tmp_path, f"[params]\n{key} = {value}\n"))
    assert key in msg and bounds in msg and str(value) in msg


def test_each_knob_rejects_a_value_just_outside_its_range():
    for f in Params.knobs():
        lo, hi = f.metadata["lo"], f.metadata["hi"]
        step = 1 if isinstance(f.default, int) else None
        if lo is not None:
            with pytest.raises(ValueError, match=f.name):
                Params.from_dict({f.name: lo - (step or abs(lo) * 0.01 + 0.01)})
        if hi is None:
            continue
        with pytest.raises(ValueError, match=f.name):
            Params.from_dict({f.name: hi + (step or hi * 0.01 + 0.01)})
        Params.from_dict({f.name: hi if not (f.name == "blur_ksize" and hi % 2 == 0) else hi - 1})


@pytest.mark.parametrize("text", ["[params\nblur_sigma = 2\n", "blur_sigma = \n", "blur_sigma = 2\nblur_sigma = 3\n"])
def test_malformed_toml(tmp_path, text):
    path = write(tmp_path, text)
    msg = usage_error(config=path)
    assert "malformed TOML" in msg and str(path) in msg


@pytest.mark.parametrize(
    "text, words",
    [
        ("params = 3\n", ["params", "table"]),
        ("[params.blur_sigma]\nvalue = 2\n", ["blur_sigma", "table"]),
        ("[parms]\nblur_sigma = 2\n", ["parms", "table"]),
    ],
)
def test_wrong_typed_toml(tmp_path, text, words):
    msg = usage_error(config=write(tmp_path, text))
    for w in words:
        assert w in msg


def test_missing_and_unreadable_config(tmp_path):
    assert "not found" in usage_error(config=tmp_path / "nope.toml")
    assert "cannot read" in usage_error(config=tmp_path)  # a directory
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b"# caf\xe9\n")
    assert "cannot read" in usage_error(config=bad)


# --- --set -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, value",
    [
        ("2", 2),
        ("2.5", 2.5),
        ('"hue"', "hue"),
        ("rgb", "rgb"),
        ('["red", "blue"]', ["red", "blue"]),
        ("red,blue", "red,blue"),
        ("-1", -1),
    ],
)
def test_parse_value(text, value):
    assert parse_value(text) == value


def test_set_overrides_the_file(tmp_path):
    path = write(tmp_path, "[params]\nblur_sigma = 2.5\nwindow_width = 48\n")
    p = build_params(path, ["blur_sigma=3", "colors=red,blue", " window_stride = 8 "])
    assert (p.blur_sigma, p.window_width, p.colors, p.window_stride) == (3.0, 48, ("red", "blue"), 8)


@pytest.mark.parametrize(
    "item, words",
    [
        ("blur_sigma", ["--set", "KEY=VALUE"]),
        ("=3", ["--set", "KEY=VALUE"]),
        ("sigma=3", ["--set", "sigma", "blur_sigma"]),
        ("window_width=huge", ["--set", "window_width", "[8, 4096]"]),
    ],
)
def test_bad_set(item, words):
    msg = usage_error(sets=[item])
    for w in words:
        assert w in msg


def test_error_in_file_is_blamed_on_the_file_even_with_set(tmp_path):
    path = write(tmp_path, "[params]\nwindow_width = 2\n")
    msg = usage_error(config=path, sets=["blur_sigma=2"])
    assert msg.startswith(str(path)) and "window_width" in msg


def test_bad_color_option_is_blamed_on_color():
    assert usage_error(colors=["nocolour"]).startswith("--color")


# --- the command line ----------------------------------------------------------------------------


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_rejects_bad_config_in_one_line(tmp_path, capsys):
    path = write(tmp_path, "[params]\nmin_passes = 12\n")
    code, out, err = run(capsys, "params", "--config", str(path))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "min_passes" in err and "[1, 8]" in err and "Traceback" not in err


def test_params_table_lists_every_knob_with_unit_and_range(capsys):
    code, out, _ = run(capsys, "params")
    assert code == 0
    lines = out.splitlines()
    for f in Params.knobs():
        row = next(line for line in lines if line.split()[0] == f.name)
        assert f.metadata["meaning"] in row
        assert f.metadata["unit"] in row
    assert "[8, 4096]" in next(line for line in lines if line.startswith("window_width"))


def test_params_json_marks_changed_values(capsys):
    code, out, _ = run(capsys, "params", "--json", "--set", "blur_sigma=4")
    rows = {r["name"]: r for r in json.loads(out)}
    assert code == 0 and set(rows) == {f.name for f in Params.knobs()}
    assert rows["blur_sigma"]["value"] == 4.0 and rows["blur_sigma"]["default"] == 1.5
    assert (rows["blur_sigma"]["min"], rows["blur_sigma"]["max"]) == (0, 20)
    assert rows["color_mode"]["choices"] == ["hue", "rgb"]


def test_params_write_round_trip(tmp_path, capsys):
    out = tmp_path / "start.toml"
    assert run(capsys, "params", "--write", str(out))[0] == 0
    assert build_params(out) == Params()
    text = out.read_text()
    assert "# standard deviation of the Gaussian" in text and "allowed [0, 20]" in text
    # derive a second file from the first; every value survives the trip through TOML
    tuned = tmp_path / "tuned.toml"
    sets = ["blur_sigma=2.75", "colors=red,#00ff7f", "color_mode=rgb", "window_width=40", "min_confidence=0.125"]
    argv = ["params", "--config", str(out), "--write", str(tuned)]
    for s in sets:
        argv += ["--set", s]
    assert run(capsys, *argv)[0] == 0
    expected = Params(
        blur_sigma=2.75, colors=("red", "#00ff7f"), color_mode="rgb", window_width=40, min_confidence=0.125
    )
    assert build_params(tuned) == expected
    assert tomllib.loads(tuned.read_text())["params"]["colors"] == ["red", "#00ff7f"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["start.toml", "tuned.toml"]  # no temp files


def test_to_toml_round_trips_every_knob(tmp_path):
    p = Params(colors=("blue",), hue_tolerance_deg=12.5, blur_ksize=7, max_degree=3, merge_radius_px=10.0)
    assert Params.from_dict(load_config(write(tmp_path, to_toml(p)))) == p


def test_params_write_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    out.write_text("[params]\nblur_sigma = 3.0\n")
    code, _, err = run(capsys, "params", "--write", str(out))
    assert code == 2 and "exists" in err and "--force" in err
    assert out.read_text() == "[params]\nblur_sigma = 3.0\n"
    assert run(capsys, "params", "--write", str(out), "--force")[0] == 0
    assert build_params(out) == Params()


def test_params_write_needs_toml_name(tmp_path, capsys):
    code, _, err = run(capsys, "params", "--write", str(tmp_path / "p.txt"))
    assert code == 2 and ".toml" in err and not (tmp_path / "p.txt").exists()


def test_parameters_are_stored_in_json_line_and_recording(tmp_path, capsys, x_crossing):
    """`detect` writes the parameters it used into every JSON line and into the recording."""
    image = tmp_path / "x.png"
    cv2.imwrite(str(image), x_crossing((160, 120), length=160).image)
    config = write(tmp_path, "[params]\nwindow_width = 48\nwindow_height = 40\n")
    rrd = tmp_path / "x.rrd"
    code, out, err = run(
        capsys,
        "detect",
        str(image),
        str(image),
        "--config",
        str(config),
        "--set",
        "blur_sigma=2.25",
        "--save",
        str(rrd),
    )
    assert code == 0, err
    expected = Params(window_width=48, window_height=40, blur_sigma=2.25).to_dict()
    records = [json.loads(line) for line in out.splitlines()]
    assert len(records) == 2 and all(r["params"] == expected for r in records)
    docs = read_entities(rrd)["/params"]
    assert len(docs) == 2  # one per image
    for doc in docs:
        text = doc["TextDocument:text"][0]
        assert "| `blur_sigma` | `2.25` |" in text and "| `window_height` | `40` |" in text
