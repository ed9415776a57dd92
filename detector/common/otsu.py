"""Section IV, eqs. 2-5: Otsu's threshold on an 8-bit edge map.

For every candidate T the pixels split into a background class (< T) and an object class
(>= T); the chosen T maximises the between-class variance n_B n_O (mu_B - mu_O)^2, which is
the same as minimising the within-class variance of eq. 2 (eq. 5).
"""

from __future__ import annotations

import cv2
import numpy as np

from detector.common.compass import DIRECTIONS, MASKS, edge_maps
from detector.workspace import DEFAULT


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


def separability(hist: np.ndarray, t: int) -> float:
    """Otsu's measure of how well the threshold `t` splits the levels of `hist` into two classes:
    the between-class variance over the total variance, in [0, 1] (1: two levels only; Otsu,
    "A threshold selection method from gray-level histograms", IEEE SMC 1979, eta). 0 for a flat
    histogram."""
    p = np.asarray(hist, np.float64)
    total = p.sum()
    if total <= 0:
        return 0.0
    p = p / total
    levels = np.arange(len(p), dtype=np.float64)
    mu = float(p @ levels)
    var = float(p @ (levels - mu) ** 2)
    w = float(p[:t].sum())
    if var <= 0 or w <= 0 or w >= 1:
        return 0.0
    m = float(p[:t] @ levels[:t])
    return (mu * w - m) ** 2 / (w * (1.0 - w)) / var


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


def edge_histograms(gray: np.ndarray, ws=DEFAULT) -> np.ndarray:
    """(passes, 256) histograms of the eight edge maps of an 8-bit image (`compass.edge_maps`),
    computed in C without keeping the maps (`detector.workspace`), else from the maps."""
    if ws.lib is None or gray.dtype != np.uint8:
        maps = edge_maps(gray)
        return np.stack([histogram(maps[d]) for d in DIRECTIONS])
    gray = np.ascontiguousarray(gray)
    hists = np.zeros((len(DIRECTIONS), 256), np.int64)
    ws.lib.compass_histograms(gray, gray.shape[0], gray.shape[1], _MASKS_C, hists)
    hists[:, 0] = gray.size - hists[:, 1:].sum(axis=1)
    return hists


def thresholded_edge_maps(gray: np.ndarray, boxes=None, hists=None, ws=DEFAULT) -> tuple[np.ndarray, list[int]]:
    """`otsu_binaries(compass.edge_maps(gray))`: (passes x H x W uint8 0/1, thresholds); with
    `boxes` ((n, 4) x0, y0, x1, y1), binaries inside those boxes only and 0 elsewhere (the
    thresholds are still the whole maps'). In C where it was built: a pass for the histograms
    and one for the binaries, the responses made again row by row rather than stored as eight
    maps (on a large image they do not stay in the cache); `hists`, from `edge_histograms`, saves
    the first pass."""
    if ws.lib is None or gray.dtype != np.uint8:
        binaries, thresholds = otsu_binaries(edge_maps(gray))
        if boxes is None:
            return binaries, thresholds
        keep = np.zeros(gray.shape, bool)
        for x0, y0, x1, y1 in np.asarray(boxes, np.int64).reshape(-1, 4):
            keep[y0:y1, x0:x1] = True
        binaries[:, ~keep] = 0
        return binaries, thresholds
    gray = np.ascontiguousarray(gray)
    h, w = gray.shape
    hists = edge_histograms(gray, ws) if hists is None else hists
    thresholds = [int(t) for t in otsu_thresholds(hists)]
    # a flat map (nothing to separate) gives no pixels: a threshold no map reaches
    limits = np.array([t if np.count_nonzero(hist) > 1 else 256 for t, hist in zip(thresholds, hists)], np.int32)
    if boxes is None:
        out = np.empty((len(DIRECTIONS), h, w), np.uint8)
        ws.lib.compass_binaries(gray, h, w, _MASKS_C, limits, out, 0, 0, w, h)
        return out, thresholds
    out = np.zeros((len(DIRECTIONS), h, w), np.uint8)
    for x0, y0, x1, y1 in np.asarray(boxes, np.int64).reshape(-1, 4).tolist():
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 > x0 and y1 > y0:
            ws.lib.compass_binaries(gray, h, w, _MASKS_C, limits, out, x0, y0, x1, y1)
    return out, thresholds


# the masks N, NE, E, SE as C reads them (their opposites are their negatives)
_MASKS_C = np.ascontiguousarray(np.stack([MASKS[d] for d in DIRECTIONS[:4]]), np.int32)
