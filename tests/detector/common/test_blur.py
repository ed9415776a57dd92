"""Section III, eq. 1: the Gaussian blur."""

import math

import cv2
import numpy as np
import pytest

from detector.common.blur import gaussian_blur, gaussian_kernel, kernel_size


def _eq1(x, y, sigma):
    return math.exp(-(x * x + y * y) / (2 * sigma * sigma)) / (2 * math.pi * sigma * sigma)


@pytest.mark.parametrize("sigma,ksize", [(0.8, 0), (1.5, 0), (2.0, 7), (3.0, 0)])
def test_kernel_is_eq1_normalised(sigma, ksize):
    k = gaussian_kernel(sigma, ksize)
    n = kernel_size(sigma, ksize)
    assert k.shape == (n, n)
    r = n // 2
    expected = np.array([[_eq1(x, y, sigma) for x in range(-r, r + 1)] for y in range(-r, r + 1)])
    np.testing.assert_allclose(k, expected / expected.sum(), rtol=1e-12, atol=0)
    assert k.sum() == pytest.approx(1.0)
    # highest weight on the pixel itself, falling with distance, symmetric
    assert k[r, r] == k.max()
    assert k[r, r] > k[r, r + 1] > k[r + 1, r + 1]
    np.testing.assert_allclose(k, k.T)
    np.testing.assert_allclose(k, k[::-1, ::-1])


def test_kernel_covers_three_sigma_on_each_side():
    assert kernel_size(1.0) == 7
    assert kernel_size(1.5) == 11  # 2 * ceil(4.5) + 1
    assert kernel_size(2.0) == 13
    assert kernel_size(0.3) == 3
    for sigma in (0.5, 1.2, 2.7, 5.0):
        n = kernel_size(sigma)
        assert n % 2 == 1 and n // 2 >= 3 * sigma > n // 2 - 1


def test_explicit_kernel_size_wins():
    assert kernel_size(1.5, 5) == 5
    assert gaussian_kernel(1.5, 5).shape == (5, 5)


@pytest.mark.parametrize("sigma,ksize", [(1.0, 0), (1.5, 0), (2.5, 0), (2.0, 5)])
def test_blur_equals_filter2d_with_the_kernel(sigma, ksize):
    rng = np.random.default_rng(int(sigma * 10) + ksize)
    gray = rng.integers(0, 256, (45, 61), dtype=np.uint8)
    gray[10:30, 20:40] = 230  # a flat block with edges, on noise
    ours = gaussian_blur(gray, sigma, ksize)
    ref = cv2.filter2D(gray, -1, gaussian_kernel(sigma, ksize), borderType=cv2.BORDER_REPLICATE)
    assert ours.dtype == np.uint8 and ours.shape == gray.shape
    assert np.abs(ours.astype(int) - ref.astype(int)).max() <= 1


def test_blur_lowers_noise_and_keeps_the_mean():
    rng = np.random.default_rng(5)
    gray = np.clip(rng.normal(128, 30, (80, 80)), 0, 255).astype(np.uint8)
    out = gaussian_blur(gray, 2.0)
    assert out.std() < gray.std() / 3
    assert abs(float(out.mean()) - float(gray.mean())) < 1.0


def test_sigma_zero_is_identity_and_a_copy():
    rng = np.random.default_rng(2)
    gray = rng.integers(0, 256, (20, 30), dtype=np.uint8)
    out = gaussian_blur(gray, 0.0)
    np.testing.assert_array_equal(out, gray)
    out[0, 0] ^= 255
    assert out[0, 0] != gray[0, 0]  # not the caller's array
