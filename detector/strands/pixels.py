"""Nearest-pixel samples of an image at points (x, y), for the measurements the `strands` method
takes along its arms and lines (`strands.bands`, `strands.crossing`, `strands.tees`)."""

from __future__ import annotations

import functools

import cv2
import numpy as np


def lazy_lab(image: np.ndarray):
    """A callable giving the BGR uint8 `image` in float32 CIE L*a*b*, converted on the first call."""
    return functools.cache(lambda: cv2.cvtColor(image, cv2.COLOR_BGR2LAB).astype(np.float32))


def at_all(img: np.ndarray, pts) -> tuple[np.ndarray, np.ndarray]:
    """The image's values at every point, rounded (a point outside takes the nearest edge's
    pixel), and which points lie inside it."""
    h, w = img.shape[:2]
    p = np.round(np.asarray(pts)).astype(np.int64)
    ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    return img[p[:, 1].clip(0, h - 1), p[:, 0].clip(0, w - 1)], ok


def inside(img: np.ndarray, pts) -> tuple[np.ndarray, float]:
    """The image's values at the points that lie inside it, and their share of the points."""
    v, ok = at_all(img, pts)
    return v[ok], float(ok.mean())


def mean_inside(img: np.ndarray, pts) -> np.ndarray:
    """The mean value (per channel) at the points inside the image, 0 where none is."""
    v, _ = inside(img, pts)
    return v.mean(axis=0) if len(v) else np.zeros(img.shape[2:], np.float32)
