"""Params: every knob with a unit, a range and a meaning, validated on the way in."""

import dataclasses

import pytest

from detector import Params

KNOBS = Params.knobs()
RANGED = [f for f in KNOBS if f.metadata["lo"] is not None]


def test_defaults():
    p = Params()
    assert p.colors == ()
    assert p.color_mode == "hue"
    assert p.max_degree == 5  # the paper's step 4a starts at m = 5
    assert p.window_stride < p.window_width  # windows overlap by default
    assert 1 <= p.min_passes <= 8
    assert p.blur_ksize == 0 or p.blur_ksize % 2 == 1


def test_every_knob_documents_unit_and_meaning_and_its_default_is_valid():
    assert len(KNOBS) >= 20
    for f in KNOBS:
        assert f.metadata["unit"] and f.metadata["meaning"], f.name
        m = f.metadata
        if m["lo"] is not None:
            assert m["lo"] <= f.default <= m["hi"], f.name
        if m["choices"] is not None:
            assert f.default in m["choices"], f.name
    # and the defaults pass their own validation, unchanged
    assert Params.from_dict(Params().to_dict()) == Params()


def test_from_dict_and_to_dict_round_trip():
    p = Params.from_dict({"window_width": 48, "colors": ["red", "#00ff00"], "blur_sigma": 2})
    assert p.window_width == 48 and p.colors == ("red", "#00ff00") and p.blur_sigma == 2.0
    assert isinstance(p.blur_sigma, float)
    d = p.to_dict()
    assert d["colors"] == ["red", "#00ff00"]
    assert set(d) == {f.name for f in KNOBS}
    assert Params.from_dict(d) == p


def test_from_dict_rejects_unknown_keys_naming_them():
    with pytest.raises(ValueError, match="window_widht"):
        Params.from_dict({"window_widht": 10})


@pytest.mark.parametrize("f", RANGED, ids=lambda f: f.name)
def test_out_of_range_values_are_rejected_naming_key_and_range(f):
    lo, hi = f.metadata["lo"], f.metadata["hi"]
    below = lo - 1 if isinstance(f.default, int) else lo - 0.5
    above = hi + 1 if isinstance(f.default, int) else hi * 2 + 1
    for bad in (below, above):
        with pytest.raises(ValueError) as e:
            Params.from_dict({f.name: bad})
        msg = str(e.value)
        assert f.name in msg and f"[{lo:g}, {hi:g}]" in msg and repr(bad) in msg


@pytest.mark.parametrize("f", RANGED, ids=lambda f: f.name)
def test_range_ends_are_accepted(f):
    for ok in (f.metadata["lo"], f.metadata["hi"]):
        if f.name == "blur_ksize" and ok % 2 == 0 and ok != 0:
            continue
        assert getattr(Params.from_dict({f.name: ok}), f.name) == ok


def test_choices_are_enforced():
    with pytest.raises(ValueError, match="color_mode.*hue.*rgb.*lab"):
        Params.from_dict({"color_mode": "lab"})


@pytest.mark.parametrize(
    "key,bad",
    [
        ("window_width", "wide"),
        ("window_width", 3.5),
        ("window_width", True),
        ("blur_sigma", float("nan")),
        ("blur_sigma", None),
        ("color_mode", 3),
        ("colors", "red, nosuch"),
        ("colors", [1, 2]),
        ("blur_ksize", 4),
    ],
)
def test_wrong_types_and_values_are_rejected_naming_the_key(key, bad):
    with pytest.raises(ValueError, match=key):
        Params.from_dict({key: bad})


def test_whole_floats_and_strings_are_coerced():
    p = Params.from_dict({"window_width": 48.0, "min_passes": "2", "blur_sigma": 1, "colors": "red, blue"})
    assert p.window_width == 48 and isinstance(p.window_width, int)
    assert p.min_passes == 2
    assert p.blur_sigma == 1.0 and isinstance(p.blur_sigma, float)
    assert p.colors == ("red", "blue")


def test_with_updates_returns_a_new_validated_params():
    p = Params()
    q = p.with_updates(window_width=32, min_passes=1)
    assert (q.window_width, q.min_passes) == (32, 1)
    assert (p.window_width, p.min_passes) == (Params().window_width, Params().min_passes)  # unchanged
    assert q.with_updates() == q
    with pytest.raises(ValueError, match="min_passes"):
        q.with_updates(min_passes=9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        q.window_width = 10


# --- validated on construction (issue 19) ---------------------------------------------------------


@pytest.mark.parametrize(
    "values, message",
    [
        ({"blur_sigma": -1}, "blur_sigma must be a number in [0, 20] (px), got -1"),
        ({"window_width": 4}, "window_width must be an integer in [8, 4096] (px), got 4"),
        ({"color_mode": "lab"}, "color_mode must be one of 'hue', 'rgb', got 'lab'"),
        ({"blur_ksize": 4}, "blur_ksize must be 0 or odd, got 4"),
        ({"colors": "mauve"}, "colors: unknown colour 'mauve'"),
    ],
)
def test_construction_validates_with_the_messages_of_the_command_line(values, message):
    with pytest.raises(ValueError) as direct:
        Params(**values)
    assert str(direct.value).startswith(message)
    with pytest.raises(ValueError) as updated:  # what --set and --config go through
        Params().with_updates(**values)
    assert str(updated.value) == str(direct.value)


def test_colors_take_one_string_or_a_sequence():
    assert Params(colors="red").colors == ("red",)
    assert Params(colors="red, #00ff00").colors == ("red", "#00ff00")
    assert Params(colors=["red", "blue"]).colors == ("red", "blue")
    assert Params(colors=("blue",)) == Params().with_updates(colors="blue")
    with pytest.raises(ValueError, match="colors must be a list"):
        Params(colors=3)


def test_construction_converts_like_with_updates():
    p = Params(window_width=48.0, blur_sigma=2)
    assert p.window_width == 48 and isinstance(p.window_width, int)
    assert isinstance(p.blur_sigma, float)
    assert hash(p) == hash(Params(window_width=48, blur_sigma=2.0))
