"""Section V.B: contours traced around the edge patches captured in a window.

`trace_boundary` is the paper's algorithm (Fig. 7, eight-connectivity). `find_contours`
gives the same contours (same start, same order) with OpenCV's border following and is what
production uses; the tests check that the two agree. `enclosed_pixels` counts the pixels a
traced border encloses (Pick's theorem), for both methods.
"""

from __future__ import annotations

import cv2
import numpy as np

# Fig. 7(b): direction k points to the neighbour at _STEP[k] = (dx, dy), counter-clockwise
# from east, as seen on screen (y grows downwards, so "north" is dy = -1).
_STEP = ((1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1))


def trace_boundary(mask: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Trace the outer boundary of the 8-connected region of `mask` that holds `start`.

    `start` (x, y) must be the region's first pixel in raster order (P_C0). Returns the
    contour P_C0 .. P_C(n-2) as an (L, 2) int array of (x, y).
    """
    h, w = mask.shape

    def on(x, y):
        return 0 <= x < w and 0 <= y < h and mask[y, x]

    p0 = tuple(start)
    direction = 7  # step 1(b): eight-connectivity
    points = [p0]
    cur = p0
    while True:
        # step 2(b): where the counter-clockwise search of the 3x3 neighbourhood starts
        first = (direction + 6) % 8 if direction % 2 else (direction + 7) % 8
        for k in range(8):
            d = (first + k) % 8
            nx, ny = cur[0] + _STEP[d][0], cur[1] + _STEP[d][1]
            if on(nx, ny):
                direction, cur = d, (nx, ny)
                break
        else:
            return np.array(points, np.int32)  # a lone pixel
        points.append(cur)
        # step 3: stop when P_n = P_1 and P_(n-1) = P_0
        if len(points) >= 3 and points[-1] == points[1] and points[-2] == points[0]:
            return np.array(points[:-2], np.int32)


def first_pixel(mask: np.ndarray) -> tuple[int, int]:
    """The first pixel of `mask` in raster order, as (x, y)."""
    idx = int(np.flatnonzero(mask.ravel())[0])
    return idx % mask.shape[1], idx // mask.shape[1]


def find_contours(component: np.ndarray) -> np.ndarray:
    """The outer contour of one 8-connected component (bool mask), as `trace_boundary` gives it.

    OpenCV follows the same border in the same sense; its sequence is rotated so that it
    starts at the first raster pixel, as the paper's does.
    """
    m = component.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=len).reshape(-1, 2)
    x0, y0 = first_pixel(component)
    i = int(np.flatnonzero((c[:, 0] == x0) & (c[:, 1] == y0))[0])
    return np.roll(c, -i, axis=0).astype(np.int32)


def enclosed_pixels(pts, head, length) -> tuple[np.ndarray, np.ndarray]:
    """Per traced border (points pts[head[k]:head[k] + length[k]], int32 x, y): the pixels on
    or inside it, A2/2 + L/2 + 1, as an outer border counts them, and those strictly inside
    it, A2/2 - L/2 + 1, as a hole border counts them (see `_pixels`)."""
    x, y = pts[:, 0], pts[:, 1]
    # x_k y_k+1 - x_k+1 y_k = x_k dy_k - y_k dx_k: a traced border steps to a neighbour, so the
    # terms stay within the coordinates' int32 (their sums do not: int64)
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
    dy *= x[:-1]
    dx *= y[:-1]
    cross = np.empty(len(x), np.int64)
    np.subtract(dy, dx, out=cross[:-1])  # step k -> k + 1 ...
    last = head + length - 1
    xl, yl, xh, yh = (c.astype(np.int64) for c in (x[last], y[last], x[head], y[head]))
    cross[last] = xl * yh - xh * yl  # ... except that each walk closes on itself
    a2 = np.abs(np.add.reduceat(cross, head))
    return (a2 + length) // 2 + 1, (a2 - length) // 2 + 1
