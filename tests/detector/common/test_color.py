"""Section III: the wire of interest, separated by its colour."""

import cv2
import numpy as np
import pytest

from detector import Params
from detector.common.color import NAMED_COLORS, apply_mask, color_mask, parse_color
from detector.common.preprocess import prepare, select
from tangle_viz.scenes import draw

RED_BGR = (40, 40, 210)
BLUE_BGR = (200, 120, 30)


# --- parse_color -------------------------------------------------------------------------


def test_names_give_their_rgb():
    assert parse_color("red") == NAMED_COLORS["red"]
    assert parse_color("brown") == (185, 122, 87)  # the paper's example
    assert parse_color("  Blue ") == NAMED_COLORS["blue"]  # case and spaces do not matter
    assert parse_color("gray") == parse_color("grey")


@pytest.mark.parametrize(
    "spec,rgb",
    [("#ff8000", (255, 128, 0)), ("#FF8000", (255, 128, 0)), ("0a0b0c", (10, 11, 12)), ("#000000", (0, 0, 0))],
)
def test_hex(spec, rgb):
    assert parse_color(spec) == rgb


@pytest.mark.parametrize("bad", ["reddish", "", "#12345", "#1234567", "#gg0000", "rgb(1,2,3)", 255, None])
def test_bad_values_raise_naming_the_value(bad):
    with pytest.raises(ValueError) as e:
        parse_color(bad)
    assert repr(bad) in str(e.value)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="#rrggbb") as e:
        parse_color("teal-ish")
    assert "magenta" in str(e.value) and "brown" in str(e.value)


def test_params_reject_a_bad_colour():
    with pytest.raises(ValueError, match="nosuch"):
        Params(colors=()).with_updates(colors=["red", "nosuch"])


# --- masks on drawn tubes --------------------------------------------------------------------


def _tube(color=RED_BGR, width=20):
    """One horizontal shaded tube: dark rim, bright highlight along the axis."""
    return draw.render([draw.Strand(draw.line((100, 60), 0, 160), width, color)], (200, 120))


def _near(mask, px=1):
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)) > 0


def test_shaded_tube_really_is_shaded():
    sc = _tube()
    col = sc.image[:, 100].astype(int)
    inside = sc.owner[:, 100] == 0
    red = col[inside, 2]
    assert red.max() - red.min() > 100  # the rim is far darker than the axis
    assert col[inside, 0].max() > 90  # and the highlight washes the red out towards white


def test_hue_mode_keeps_the_whole_shaded_tube():
    sc = _tube()
    tube = sc.owner == 0
    m = color_mask(sc.image, ("red",), Params(color_mode="hue"))
    assert m[tube].mean() > 0.98
    assert not (m & ~_near(tube)).any()  # nothing beyond the anti-aliased border
    ys = np.nonzero(tube[:, 100])[0]
    assert m[ys.min(), 100] and m[ys.max(), 100]  # the dark rim on both sides
    assert m[60, 100]  # and the highlight on the axis


def test_rgb_mode_misses_the_rim_and_the_highlight():
    sc = _tube()
    tube = sc.owner == 0
    hue = color_mask(sc.image, ("red",), Params(color_mode="hue"))
    rgb = color_mask(sc.image, ("red",), Params(color_mode="rgb"))
    assert rgb[tube].mean() < hue[tube].mean() - 0.2
    ys = np.nonzero(tube[:, 100])[0]
    assert not rgb[ys.min(), 100] and not rgb[ys.max(), 100]
    assert not rgb[60, 100]
    assert rgb[tube].any()  # the mid-tones between still match
    assert not (rgb & ~tube).any()


def test_rgb_mode_is_the_per_channel_check():
    img = np.array([[[40, 40, 220], [40, 40, 160], [40, 40, 159], [101, 40, 220], [100, 100, 220]]], np.uint8)
    m = color_mask(img, ("red",), Params(color_mode="rgb", rgb_tolerance=60))
    # red is (220, 40, 40) RGB: every channel within 60 matches
    assert m.tolist() == [[True, True, False, False, True]]


def test_multiple_colours_take_the_union(x_crossing):
    sc = x_crossing(colors=(RED_BGR, BLUE_BGR))
    red, blue = sc.owner == 0, sc.owner == 1
    p = Params()
    m_red = color_mask(sc.image, ("red",), p)
    # the drawn blue's own RGB: the named "blue" is 19 deg of Lab hue away, so its highlight,
    # which drifts further, would fall outside the default tolerance
    m_blue = color_mask(sc.image, ("#1e78c8",), p)
    m_both = color_mask(sc.image, ("red", "#1e78c8"), p)
    assert m_red[red].mean() > 0.95 and not m_red[blue & ~_near(red, 2)].any()
    assert m_blue[blue].mean() > 0.95 and not m_blue[red & ~_near(blue, 2)].any()
    np.testing.assert_array_equal(m_both, m_red | m_blue)
    assert not m_both[~_near(sc.owner >= 0, 2)].any()  # background and shadows stay out


def test_hex_target_matches_like_the_name():
    sc = _tube()
    by_name = color_mask(sc.image, ("red",), Params())
    by_hex = color_mask(sc.image, ("#dc2828",), Params())  # the same RGB as "red"
    np.testing.assert_array_equal(by_name, by_hex)


def _swatches():
    """Five 10x10 swatches, BGR: white (Lab L 242), mid grey (137), black (11), red, dark grey (41)."""
    colours = [(240, 240, 240), (128, 128, 128), (15, 15, 15), RED_BGR, (40, 40, 40)]
    return np.concatenate([np.full((10, 10, 3), c, np.uint8) for c in colours], axis=1)


@pytest.mark.parametrize(
    "target,expected", [("white", [1, 0, 0, 0, 0]), ("gray", [0, 1, 0, 0, 0]), ("black", [0, 0, 1, 0, 1])]
)
def test_grey_targets_match_by_lightness_not_hue(target, expected):
    m = color_mask(_swatches(), (target,), Params(color_mode="hue", lightness_tolerance=60))
    got = [int(m[:, 10 * i : 10 * i + 10].all()) for i in range(5)]
    none = [int(not m[:, 10 * i : 10 * i + 10].any()) for i in range(5)]
    assert got == expected
    assert [1 - g for g in got] == none  # every swatch is matched wholly or not at all


def test_chromatic_target_ignores_grey_pixels():
    m = color_mask(_swatches(), ("red",), Params(color_mode="hue"))
    assert m[:, 30:40].all()
    assert not m[:, :30].any() and not m[:, 40:].any()


def test_hue_tolerance_controls_neighbouring_hues():
    orange = np.full((4, 4, 3), (30, 130, 240), np.uint8)  # BGR of "orange": Lab hue 61 deg, red's 34
    assert not color_mask(orange, ("red",), Params(hue_tolerance_deg=10)).any()
    assert color_mask(orange, ("red",), Params(hue_tolerance_deg=90)).all()


# --- applying the mask -----------------------------------------------------------------------


def test_apply_mask_blacks_out_the_rest_and_leaves_the_input_alone():
    rng = np.random.default_rng(0)
    img = rng.integers(1, 256, (12, 15, 3), dtype=np.uint8)
    keep = rng.random((12, 15)) < 0.4
    before = img.copy()
    out = apply_mask(img, keep)
    np.testing.assert_array_equal(out[keep], img[keep])
    assert not out[~keep].any()
    np.testing.assert_array_equal(img, before)


def test_no_colours_select_everything_unchanged():
    sc = _tube()
    m, filtered = select(sc.image, Params())
    assert m.all()
    np.testing.assert_array_equal(filtered, sc.image)


def test_external_mask_wins_over_colours(x_crossing):
    sc = x_crossing(size=(200, 160), length=180)
    ext = np.zeros(sc.image.shape[:2], np.uint8)
    ext[:, :100] = 255
    m, filtered = select(sc.image, Params(colors=("blue",)), mask=ext)
    np.testing.assert_array_equal(m, ext > 0)
    np.testing.assert_array_equal(filtered[:, :100], sc.image[:, :100])
    assert not filtered[:, 100:].any()


def test_external_mask_of_the_wrong_size_is_refused():
    sc = _tube()
    with pytest.raises(ValueError, match="mask"):
        select(sc.image, Params(), mask=np.ones((5, 5), bool))


def test_prepare_filters_then_blurs_the_grey_image(x_crossing):
    sc = x_crossing(size=(200, 160), length=180)
    prep = prepare(sc.image, Params(colors=("red",), blur_sigma=0))
    assert prep.blurred.dtype == np.uint8 and prep.blurred.shape == sc.image.shape[:2]
    np.testing.assert_array_equal(prep.blurred, cv2.cvtColor(prep.filtered, cv2.COLOR_BGR2GRAY))
    assert not prep.blurred[~prep.mask].any()
