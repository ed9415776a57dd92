"""Section VI: the point where the polynomials of two patches meet, i.e. the tangle."""

from __future__ import annotations

import math

import numpy as np

from detector.paper.fit import Curve


def expand(box, margin: float):
    """`box` grown by `margin` times its width and height on every side."""
    x0, y0, x1, y1 = box
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    return x0 - mx, y0 - my, x1 + mx, y1 + my


def sample(curve: Curve, box, n: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """(u, points) of `curve` over the stretch of its axis that covers `box`."""
    x0, y0, x1, y1 = box
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]], float)
    us = (corners - curve.origin) @ curve.axis
    u = np.linspace(us.min(), us.max(), n)
    return u, curve.points(u)


def crossing_angle(a_deg: float, b_deg: float) -> float:
    """Angle between two undirected lines, 0..90 degrees."""
    d = abs(a_deg - b_deg) % 180.0
    return min(d, 180.0 - d)


def intersect(a: Curve, b: Curve, box, margin: float = 0.25) -> list[tuple[float, float]]:
    """Points where curves `a` and `b` cross, within `box` grown by `margin` (the rest is
    too far outside the window to belong to it)."""
    region = expand(box, margin)
    _, pa = sample(a, region)
    _, pb = sample(b, region)
    p, r = pa[:-1], pa[1:] - pa[:-1]
    q, s = pb[:-1], pb[1:] - pb[:-1]
    denom = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    qp = q[None] - p[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / denom
        w = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / denom
    hit = (denom != 0) & (t >= 0) & (t < 1) & (w >= 0) & (w < 1)
    x0, y0, x1, y1 = region
    out = []
    for i, j in zip(*np.nonzero(hit)):
        x, y = p[i] + t[i, j] * r[i]
        if x0 <= x <= x1 and y0 <= y <= y1:
            out.append((float(x), float(y)))
    return out


def distance_to_curve(curve: Curve, xy, box) -> float:
    """Distance from `xy` to `curve` as sampled over `box`."""
    _, pts = sample(curve, box, 192)
    return float(np.min(np.hypot(*(pts - np.asarray(xy, float)).T)))


def angle_at(curve: Curve, xy) -> float:
    return curve.angle_deg(curve.project(xy))


def dist(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
