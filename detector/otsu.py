"""Section IV, eqs. 2-5: Otsu's threshold on an 8-bit edge map.

For every candidate T the pixels split into a background class (< T) and an object class
(>= T); the chosen T maximises the between-class variance n_B n_O (mu_B - mu_O)^2, which is
the same as minimising the within-class variance of eq. 2 (eq. 5).
"""

from __future__ import annotations

import cv2
import numpy as np

from .compass import DIRECTIONS


def otsu_threshold_from_histogram(hist: np.ndarray) -> int:
    """The T in 1..N-1 maximising the between-class variance; pixels >= T are foreground."""
    return int(otsu_thresholds(np.asarray(hist)[None])[0])


def otsu_thresholds(hists: np.ndarray) -> np.ndarray:
    """`otsu_threshold_from_histogram` of each row of (K, N) histograms at once."""
    p = np.asarray(hists, np.float64)
    total = p.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    p = p / np.where(total > 0, total, 1.0)
    levels = np.arange(p.shape[1], dtype=np.float64)
    n_b = np.cumsum(p, axis=1)[:, :-1]  # eq. 3: weight of levels 0..T-1, for T = 1..N-1
    n_o = 1.0 - n_b  # eq. 4
    m_b = np.cumsum(p * levels, axis=1)[:, :-1]
    mu_total = (p * levels).sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu_b = m_b / n_b
        mu_o = (mu_total - m_b) / n_o
        between = n_b * n_o * (mu_b - mu_o) ** 2
    between = np.nan_to_num(between, nan=-1.0)
    return np.where(empty, 1, np.argmax(between, axis=1) + 1)


def otsu_threshold(image: np.ndarray) -> int:
    """Otsu's T for a uint8 image (pixels >= T are edges)."""
    return otsu_threshold_from_histogram(histogram(image))


def histogram(image: np.ndarray) -> np.ndarray:
    """Counts of the 256 levels of a uint8 image. OpenCV's histogram is several times faster
    than np.bincount (which widens every pixel to int64); it counts in float32, exact up to
    2**24 pixels, so larger images use bincount. The image is its own mask: OpenCV skips
    masked-out pixels at little cost, and edge maps are mostly 0, whose count is what is left."""
    if image.dtype == np.uint8 and image.ndim == 2 and image.size < 2**24:
        image = np.ascontiguousarray(image)
        hist = cv2.calcHist([image], [0], image, [256], [0, 256]).ravel().astype(np.int64)
        hist[0] = image.size - hist[1:].sum()
        return hist
    return np.bincount(image.ravel(), minlength=256)


def threshold(edge_map: np.ndarray) -> tuple[int, np.ndarray]:
    """(T, binary) with binary = edge_map >= T. A flat map (one level only: nothing to
    separate) gives no pixels."""
    t = otsu_threshold(edge_map)
    binary = edge_map >= t
    if edge_map.max() == edge_map.min():
        binary[:] = False
    return t, binary


def otsu_binaries(maps: dict) -> tuple[np.ndarray, list[int]]:
    """`threshold` of all eight edge maps: (passes x H x W uint8 0/1, thresholds), written
    straight into one array."""
    first = maps[DIRECTIONS[0]]
    out = np.empty((len(DIRECTIONS),) + first.shape, np.uint8)
    hists = np.stack([histogram(maps[d]) for d in DIRECTIONS])
    thresholds = [int(t) for t in otsu_thresholds(hists)]
    for pi, d in enumerate(DIRECTIONS):
        if np.count_nonzero(hists[pi]) <= 1:  # a flat map: nothing to separate
            out[pi] = 0
        else:  # the maps are uint8 (compass.edge_maps): >= t is > t - 1
            cv2.threshold(maps[d], thresholds[pi] - 1, 1, cv2.THRESH_BINARY, dst=out[pi])
    return out, thresholds
