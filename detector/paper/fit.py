"""Section VI, steps 1-4: mid-points of paired contour points and the polynomial through them.

The paper fits y(x), which fails for vertical strands (x is not a function of y there).
Here each patch's mid-points are fitted in the frame of their principal axis: u along the
axis, v across it, v = p(u). That is the paper's fit for a horizontal strand and works for
every orientation.

"Fits the data" (step 4b, which the paper leaves open) is defined as:
  1. there are at least m + 2 mid-points (more samples than coefficients),
  2. the RMS residual is at most `fit_tolerance_px`, and
  3. no polynomial wiggle, which shows in two ways:
     a. the second derivative changes sign over the span of the mid-points (an inflection
        point between the samples), or
     b. the polynomial of degree m - 1 fits within the tolerance too: the extra degree of
        freedom then only bends the curve between and beyond the samples, which is what
        throws an extrapolated intersection off.
So the loop, run from m = 5 down, stops at the lowest degree that is needed; degree 1 is
taken when nothing fits (step 4c).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P


@dataclass(frozen=True)
class Curve:
    """v = p(u) in a frame with origin `origin`, u along `axis`, v along `normal`."""

    origin: np.ndarray  # (2,) px
    axis: np.ndarray  # (2,) unit vector
    normal: np.ndarray  # (2,) unit vector, axis turned +90 degrees
    coeffs: np.ndarray  # polynomial in s = u / scale, lowest power first
    scale: float  # px
    degree: int
    u_min: float  # span of the mid-points along the axis, px
    u_max: float
    rms: float  # px

    def v(self, u):
        return P.polyval(np.asarray(u, float) / self.scale, self.coeffs)

    def points(self, u) -> np.ndarray:
        u = np.asarray(u, float)
        return self.origin + u[..., None] * self.axis + self.v(u)[..., None] * self.normal

    def angle_deg(self, u: float) -> float:
        """Direction of the curve at u, in image coordinates, [0, 180)."""
        slope = float(P.polyval(u / self.scale, P.polyder(self.coeffs))) / self.scale
        d = self.axis + slope * self.normal
        a = math.degrees(math.atan2(d[1], d[0])) % 180.0
        return a if a < 180.0 else 0.0  # a tiny negative angle % 180 rounds to 180.0

    def project(self, xy) -> float:
        """u of the point of the curve's axis nearest to `xy`."""
        return float((np.asarray(xy, float) - self.origin) @ self.axis)


@dataclass(frozen=True)
class Patch:
    """One edge patch captured in a window, with everything Section VI derives from it."""

    pixels: int  # area, px
    contour: np.ndarray  # (L, 2) int, image coordinates, P_0 .. P_(n-2)
    midpoints: np.ndarray  # (K, 2) float
    mean: np.ndarray  # (2,) float, (X_m, Y_m)
    curve: Curve | None  # None when there are too few mid-points to fit


def pair_midpoints(contour: np.ndarray) -> np.ndarray:
    """Steps 1-2: pair P_i with P_(n-2-i), i = 0 .. (n-2)/2, and return the pairs' mid-points."""
    c = np.asarray(contour, float)
    last = len(c) - 1  # index n-2
    i = np.arange(last // 2 + 1)
    return (c[i] + c[last - i]) / 2.0


def _wiggles(coeffs, s_lo: float, s_hi: float) -> bool:
    if len(coeffs) <= 3:
        return False
    d2 = P.polyval(np.linspace(s_lo, s_hi, 33), P.polyder(coeffs, 2))
    tiny = 1e-9 * max(1.0, float(np.abs(d2).max()))
    return bool((d2 > tiny).any() and (d2 < -tiny).any())


def fit_curve(points: np.ndarray, max_degree: int = 5, tolerance_px: float = 1.0, min_points: int = 6) -> Curve | None:
    """Step 4: least-squares polynomial of degree m = max_degree down to 1 (the paper's loop)."""
    pts = np.asarray(points, float)
    if len(pts) < max(min_points, 2):
        return None
    origin = pts.mean(axis=0)
    q = pts - origin
    evals, evecs = np.linalg.eigh(q.T @ q)
    axis = evecs[:, 1]
    if axis[0] < 0 or (axis[0] == 0 and axis[1] < 0):
        axis = -axis  # a canonical sense keeps results deterministic
    normal = np.array([-axis[1], axis[0]])
    u, v = q @ axis, q @ normal
    scale = float(max(np.abs(u).max(), 1e-6))
    s = u / scale
    fits = {}
    for m in range(1, max_degree + 1):
        if m > 1 and len(pts) < m + 2:
            break
        coeffs = np.linalg.lstsq(P.polyvander(s, m), v, rcond=None)[0]
        fits[m] = (coeffs, float(np.sqrt(np.mean((P.polyval(s, coeffs) - v) ** 2))))

    def fits_data(m):
        coeffs, rms = fits[m]
        return (
            rms <= tolerance_px
            and not _wiggles(coeffs, s.min(), s.max())
            and not (m > 1 and fits[m - 1][1] <= tolerance_px)
        )

    m = max(fits)  # step 4a
    while m > 1 and not fits_data(m):  # steps 4b-4c
        m -= 1
    coeffs, rms = fits[m]
    return Curve(origin, axis, normal, coeffs, scale, m, float(u.min()), float(u.max()), rms)


def make_patch(contour: np.ndarray, pixels: int, params) -> Patch:
    mids = pair_midpoints(contour)
    curve = fit_curve(mids, params.max_degree, params.fit_tolerance_px, params.min_fit_points)
    return Patch(pixels, contour, mids, mids.mean(axis=0), curve)
