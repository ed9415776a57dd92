"""Section III, eq. 1: Gaussian smoothing, so that derivatives do not amplify noise."""

from __future__ import annotations

import math

import cv2
import numpy as np


def kernel_size(sigma: float, ksize: int = 0) -> int:
    """The odd kernel size used for `sigma`: `ksize` if given, else 2*ceil(3*sigma)+1."""
    return ksize if ksize else 2 * math.ceil(3 * sigma) + 1


def gaussian_kernel(sigma: float, ksize: int = 0) -> np.ndarray:
    """The 2-D kernel of eq. 1, G(x, y) = exp(-(x^2+y^2) / (2 sigma^2)) / (2 pi sigma^2),
    sampled on a ksize x ksize grid and normalised to sum 1."""
    k = kernel_size(sigma, ksize)
    r = np.arange(k) - k // 2
    x, y = np.meshgrid(r, r)
    g = np.exp(-(x**2 + y**2) / (2 * sigma**2)) / (2 * math.pi * sigma**2)
    return g / g.sum()


def gaussian_blur(gray: np.ndarray, sigma: float, ksize: int = 0) -> np.ndarray:
    """Convolve `gray` with the kernel of eq. 1 (separable, so done as two 1-D passes)."""
    if sigma <= 0:
        return gray.copy()
    k = kernel_size(sigma, ksize)
    return cv2.GaussianBlur(gray, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)
