"""Section VI, steps 1-4: paired contour points, their mid-points and the polynomial fit."""

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from detector import Params
from detector.common.contour import find_contours
from detector.paper.fit import Curve, fit_curve, make_patch, pair_midpoints


def test_pair_midpoints_of_a_hand_made_contour():
    # out along y = 0 and back along y = 2: P_i pairs with P_(n-2-i), the point opposite it
    top = [(x, 0) for x in range(5)]
    bottom = [(x, 2) for x in range(4, -1, -1)]
    mids = pair_midpoints(np.array(top + bottom))
    assert mids.tolist() == [[0, 1], [1, 1], [2, 1], [3, 1], [4, 1]]


def test_pair_midpoints_count_is_half_plus_one():
    # L = n - 1 contour points P_0..P_(n-2); i runs 0..(n-2)/2, so (n-2)//2 + 1 pairs
    for length in range(1, 12):
        c = np.stack([np.arange(length), np.zeros(length)], axis=1)
        mids = pair_midpoints(c)
        assert len(mids) == (length - 1) // 2 + 1
        # the last pair of an odd-length contour is the middle point with itself
        if length % 2:
            assert mids[-1].tolist() == c[length // 2].tolist()


def test_midpoints_of_a_traced_band_lie_on_its_centre_line():
    m = np.zeros((20, 40), bool)
    m[8:13, 3:37] = True  # a band 5 px thick, centre row 10
    c = find_contours(m)
    mids = pair_midpoints(c)
    # the contour runs down the left end, along the bottom and back along the top, so away
    # from the band's ends every pair is a bottom point with a top point
    assert len(mids) == len(c) // 2 + (len(c) % 2)
    inner = mids[4:-4]
    np.testing.assert_allclose(inner[:, 1], 10.0)
    assert make_patch(c, int(m.sum()), Params()).mean[1] == pytest.approx(10.0, abs=0.5)


def _line(angle_deg, n=30, length=40.0, at=(50.0, 40.0), noise=0.0, seed=0):
    t = np.linspace(-length / 2, length / 2, n)
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    pts = np.asarray(at) + t[:, None] * d
    if noise:
        pts = pts + np.random.default_rng(seed).normal(0, noise, pts.shape)
    return pts


def test_vertical_strand_is_fitted_in_its_own_frame():
    pts = _line(90.0, noise=0.2)
    c = fit_curve(pts, 5, 1.0, 6)
    assert c is not None and c.degree == 1
    assert abs(c.axis[1]) == pytest.approx(1.0, abs=1e-2)  # u runs down the strand
    along = c.points(np.linspace(c.u_min, c.u_max, 9))
    np.testing.assert_allclose(along[:, 0], 50.0, atol=0.5)
    assert c.rms < 0.5
    assert c.angle_deg(0.0) == pytest.approx(90.0, abs=2)


@pytest.mark.parametrize("angle", [0.0, 20.0, 45.0, 90.0, 135.0, 170.0])
def test_straight_lines_give_degree_1_and_their_direction(angle):
    c = fit_curve(_line(angle, noise=0.15, seed=int(angle)), 5, 1.0, 6)
    assert c.degree == 1
    assert abs((c.angle_deg(0.0) - angle + 90) % 180 - 90) < 2


def test_parabola_gives_degree_2():
    u = np.linspace(-30, 30, 40)
    pts = np.stack([u + 100, 0.03 * u**2 + 50], axis=1)  # 27 px deep: no line fits within 1 px
    c = fit_curve(pts, 5, 1.0, 6)
    assert c.degree == 2
    assert c.rms < 1e-6
    # the curve passes through the points
    np.testing.assert_allclose(c.points(c.project(pts[5]))[1], pts[5][1], atol=1e-6)


def _inflects(c: Curve) -> bool:
    s = np.linspace(c.u_min, c.u_max, 200) / c.scale
    d2 = P.polyval(s, P.polyder(c.coeffs, 2)) if c.degree >= 2 else np.zeros(1)
    return bool((d2 > 1e-9).any() and (d2 < -1e-9).any())


@pytest.mark.parametrize("bend", [0.0005, 0.002, 0.01])
def test_degree_loop_never_returns_an_inflecting_curve(bend):
    u = np.linspace(-30, 30, 40)
    pts = np.stack([u, bend * u**3], axis=1)  # an S: inflection at u = 0
    c = fit_curve(pts, 5, 1.0, 6)
    assert not _inflects(c), (c.degree, c.coeffs)


@pytest.mark.parametrize("seed", range(5))
def test_degree_loop_on_s_curves_with_noise(seed):
    rng = np.random.default_rng(seed)
    u = np.linspace(-25, 25, 35)
    pts = np.stack([u, 6 * np.sin(u / 8) + rng.normal(0, 0.3, u.shape)], axis=1)
    c = fit_curve(pts, 5, 1.0, 6)
    assert not _inflects(c)
    assert 1 <= c.degree <= 5


def test_too_few_points_are_not_fitted():
    assert fit_curve(_line(0.0, n=5), 5, 1.0, 6) is None
    assert fit_curve(_line(0.0, n=6), 5, 1.0, 6) is not None


def test_few_points_cap_the_degree():
    u = np.linspace(-10, 10, 6)
    pts = np.stack([u, 0.2 * u**2], axis=1)
    c = fit_curve(pts, 5, 0.01, 2)
    assert c.degree <= len(pts) - 2  # more samples than coefficients


def test_axis_sense_is_canonical():
    a = fit_curve(_line(30.0), 5, 1.0, 6)
    b = fit_curve(_line(30.0)[::-1], 5, 1.0, 6)
    np.testing.assert_allclose(a.axis, b.axis)
    assert a.axis[0] > 0


def _straight_curve(axis):
    axis = np.asarray(axis, float) / np.hypot(*axis)
    normal = np.array([-axis[1], axis[0]])
    return Curve(np.zeros(2), axis, normal, np.array([0.0, 0.0]), 10.0, 1, -10.0, 10.0, 0.0)


@pytest.mark.parametrize(
    "axis,expected",
    [
        ((1, 0), 0.0),
        ((0, 1), 90.0),
        ((1, 1), 45.0),
        ((-1, 1), 135.0),
        ((-1, 0), 0.0),
        ((0, -1), 90.0),
        ((-1, -1), 45.0),
        ((1, -1), 135.0),
    ],
)
def test_angle_convention_0_is_plus_x_90_is_plus_y_in_0_180(axis, expected):
    a = _straight_curve(axis).angle_deg(3.0)
    assert 0.0 <= a < 180.0
    assert a == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("slope", [-1e-17, -1e-300, 1e-17])
def test_angle_of_a_nearly_horizontal_curve_stays_below_180(slope):
    # -1e-17 % 180.0 is 180.0 in floating point
    c = Curve(
        np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, slope]), 10.0, 1, -10.0, 10.0, 0.0
    )
    a = c.angle_deg(0.0)
    assert 0.0 <= a < 180.0
    assert a == pytest.approx(0.0, abs=1e-9)


def test_angle_follows_the_slope_of_a_bent_curve():
    # v = s^2 on u in [-10, 10] (scale 10): slope dv/du = 2u / 100; at u = 5 it is 0.1
    c = Curve(
        np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 10.0, 2, -10.0, 10.0, 0.0
    )
    assert c.angle_deg(5.0) == pytest.approx(np.degrees(np.arctan(0.1)))
    assert c.angle_deg(-5.0) == pytest.approx(180 - np.degrees(np.arctan(0.1)))
    assert c.angle_deg(0.0) == pytest.approx(0.0, abs=1e-12)


def test_make_patch_fits_the_midpoints_of_a_traced_strand():
    m = np.zeros((60, 30), bool)
    m[5:55, 12:17] = True  # a vertical band, centre column 14
    c = find_contours(m)
    p = make_patch(c, int(m.sum()), Params())
    assert p.pixels == int(m.sum())
    assert p.curve is not None and p.curve.degree == 1
    assert p.curve.angle_deg(0.0) == pytest.approx(90.0, abs=3)
    np.testing.assert_allclose(p.mean, p.midpoints.mean(axis=0))
    assert p.mean[0] == pytest.approx(14.0, abs=0.5)
