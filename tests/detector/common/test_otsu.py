"""Section IV, eqs. 2-5: Otsu's threshold."""

import cv2
import numpy as np
import pytest

from detector.common.otsu import otsu_threshold, otsu_threshold_from_histogram, separability, threshold


def _between_by_the_papers_steps(levels: np.ndarray, t: int) -> float:
    """Steps 1-4 of Section IV for one T: split, means, their difference, product of the counts."""
    below, above = levels[levels < t], levels[levels >= t]
    if len(below) == 0 or len(above) == 0:
        return -1.0
    return len(below) * len(above) * (below.mean() - above.mean()) ** 2


def _within(levels: np.ndarray, t: int) -> float:
    """Eq. 2: n_B sigma_B^2 + n_O sigma_O^2 (weights as fractions)."""
    below, above = levels[levels < t], levels[levels >= t]
    if len(below) == 0 or len(above) == 0:
        return np.inf
    n = len(levels)
    return len(below) / n * below.var() + len(above) / n * above.var()


def test_two_spikes_split_between_them():
    hist = np.zeros(256)
    hist[10], hist[200] = 100, 50
    t = otsu_threshold_from_histogram(hist)
    assert 10 < t <= 200  # foreground (>= T) is exactly the 200 spike


def test_three_spikes_hand_computed_between_class_variance():
    # fractions 0.5 at level 0, 0.2 at 100, 0.3 at 200; total mean 80.
    # split {0} | {100, 200}: 0.5 * 0.5 * (0 - 160)^2           = 6400
    # split {0, 100} | {200}: 0.7 * 0.3 * (20/0.7 - 200)^2      = 6171.4
    # so the optimum puts 100 with 200.
    hist = np.zeros(256)
    hist[0], hist[100], hist[200] = 50, 20, 30
    t = otsu_threshold_from_histogram(hist)
    assert 0 < t <= 100
    # moving weight from 0 to 200 flips it: 0.3 at 0, 0.2 at 100, 0.5 at 200 puts 100 with 0
    hist[0], hist[200] = 30, 50
    assert 100 < otsu_threshold_from_histogram(hist) <= 200


def test_two_boxes_split_in_the_gap():
    rng = np.random.default_rng(1)
    img = np.concatenate([rng.integers(20, 40, 3000), rng.integers(150, 190, 1000)]).astype(np.uint8)
    t = otsu_threshold(img)
    assert 40 <= t <= 150
    _, binary = threshold(img.reshape(40, 100))
    assert binary.sum() == 1000


@pytest.mark.parametrize("seed", range(6))
def test_maximises_between_class_variance_and_minimises_within(seed):
    rng = np.random.default_rng(seed)
    levels = np.clip(
        np.concatenate([rng.normal(rng.uniform(10, 90), 12, 700), rng.normal(rng.uniform(120, 230), 20, 300)]), 0, 255
    ).astype(np.uint8)
    levels = levels.astype(float)
    t = otsu_threshold(levels.astype(np.uint8))
    between = [_between_by_the_papers_steps(levels, s) for s in range(1, 256)]
    within = [_within(levels, s) for s in range(1, 256)]
    assert _between_by_the_papers_steps(levels, t) == pytest.approx(max(between), rel=1e-9)
    assert _within(levels, t) == pytest.approx(min(within), rel=1e-9)  # eq. 5: the same optimum


@pytest.mark.parametrize("seed", range(10))
def test_agrees_with_opencv_on_random_bimodal_images(seed):
    rng = np.random.default_rng(100 + seed)
    h, w = rng.integers(20, 120, 2)
    fg = rng.random((h, w)) < rng.uniform(0.05, 0.5)
    lo, hi = rng.uniform(0, 100), rng.uniform(110, 255)
    img = np.where(fg, rng.normal(hi, rng.uniform(3, 25), (h, w)), rng.normal(lo, rng.uniform(3, 25), (h, w)))
    img = np.clip(img, 0, 255).astype(np.uint8)
    t_cv, cv_binary = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t, binary = threshold(img)
    # OpenCV keeps pixels > T_cv, the detector pixels >= T: the same split means T = T_cv + 1
    # (up to an empty histogram gap, where every T gives the same split)
    np.testing.assert_array_equal(binary, cv_binary > 0)
    assert binary.any() and not binary.all()


def test_flat_zero_map_gives_no_pixels():
    t, binary = threshold(np.zeros((16, 16), np.uint8))
    assert binary.dtype == bool and binary.shape == (16, 16)
    assert not binary.any()


@pytest.mark.parametrize("value", [1, 7, 255])
def test_flat_nonzero_map_gives_no_pixels(value):
    # a constant map (e.g. the response of a linear ramp) has no edge to separate from anything
    _, binary = threshold(np.full((16, 16), value, np.uint8))
    assert not binary.any()


def test_empty_histogram_does_not_crash():
    assert 1 <= otsu_threshold_from_histogram(np.zeros(256)) <= 255


@pytest.mark.parametrize("seed", range(5))
def test_separability_is_the_between_class_over_the_total_variance(seed):
    rng = np.random.default_rng(seed)
    levels = np.concatenate([rng.normal(60, 15, 3000), rng.normal(170, 25, 1000)]).clip(0, 255).astype(np.uint8)
    hist = np.bincount(levels, minlength=256)
    t = otsu_threshold_from_histogram(hist)
    want = _between_by_the_papers_steps(levels.astype(float), t) / len(levels) ** 2 / levels.astype(float).var()
    assert separability(hist, t) == pytest.approx(want, rel=1e-9)


def test_separability_of_two_spikes_a_uniform_histogram_and_a_flat_one():
    spikes = np.zeros(256)
    spikes[10], spikes[200] = 100, 50
    assert separability(spikes, otsu_threshold_from_histogram(spikes)) == pytest.approx(1.0)
    uniform = np.ones(256)  # split in the middle: (128^2 / 4) / ((256^2 - 1) / 12)
    assert separability(uniform, otsu_threshold_from_histogram(uniform)) == pytest.approx(0.75, abs=0.01)
    flat = np.zeros(256)
    flat[90] = 10
    assert separability(flat, otsu_threshold_from_histogram(flat)) == 0.0
    assert separability(np.zeros(256), 1) == 0.0
