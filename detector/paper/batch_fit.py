"""Section VI, steps 1-4, for many patches at once: `fit.make_patch` as array operations.

`fit.py` defines the fit (mid-points of paired contour points, principal-axis frame, the
paper's degree loop with its "fits the data" test); this module computes exactly that for
thousands of patches with a few dozen numpy calls instead of a few dozen per patch:

- the 2x2 scatter matrix of every patch has a closed-form principal axis;
- every degree's least-squares problem shares one Gram matrix of monomials (a Hankel matrix of
  power sums), and its Cholesky factor serves all degrees at once (the leading block of the
  factor is the factor of the leading block), residuals included;
- coefficients are solved only for the degree chosen and for the degrees the wiggle test
  must look at, and that test uses the same Horner scheme as numpy's polyval.

In C where it was built (`detector.workspace`, `_fit_chunk`), with the same bits.

The results agree with `fit.fit_curve` to rounding (the fast path is checked against the
straightforward one in tests/detector/paper/test_fast_matches_reference.py). Where rounding could matter, a
patch is handed to `fit.fit_curve` itself: a nearly isotropic cloud of mid-points (its axis is
ill-defined), an ill-conditioned Gram matrix, or an RMS residual within rounding of the
tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from detector.paper.fit import Curve, Patch, fit_curve
from detector.workspace import DEFAULT

# A principal axis is trusted when the scatter's two eigenvalues differ by at least this share
# of their sum; below it, rounding could turn the axis, and the exact fit is used instead.
_MIN_AXIS_GAP = 1e-6
# A Cholesky pivot below this share of its Gram diagonal means the monomials are nearly
# dependent for that patch (few distinct abscissae); the exact SVD-based lstsq handles it.
_MIN_PIVOT = 1e-10
_RMS_MARGIN = 1e-9  # px: RMS residuals this close to the tolerance are re-fitted exactly
_CHUNK = 1024  # patches fitted together: large enough for numpy, small enough for the cache


@dataclass
class FitBatch:
    """Mid-points and curves of n patches; array row i is patch i. Curves exist where
    `fitted`; `coeffs` rows are zero-padded beyond `degree`."""

    contours: tuple  # (points, starts, lengths): patch i's contour is points[starts[i]:][:lengths[i]]
    mid_count: np.ndarray  # (n,)
    mean: np.ndarray  # (n, 2)
    fitted: np.ndarray  # (n,) bool
    origin: np.ndarray  # (n, 2)
    axis: np.ndarray  # (n, 2)
    normal: np.ndarray  # (n, 2)
    coeffs: np.ndarray  # (n, max_degree + 1)
    degree: np.ndarray  # (n,) int
    scale: np.ndarray  # (n,)
    u_min: np.ndarray  # (n,)
    u_max: np.ndarray  # (n,)
    rms: np.ndarray  # (n,)
    exact: int = 0  # how many patches went to fit.fit_curve

    def curve(self, i: int) -> Curve | None:
        if not self.fitted[i]:
            return None
        m = int(self.degree[i])
        return Curve(
            self.origin[i].copy(),
            self.axis[i].copy(),
            self.normal[i].copy(),
            self.coeffs[i, : m + 1].copy(),
            float(self.scale[i]),
            m,
            float(self.u_min[i]),
            float(self.u_max[i]),
            float(self.rms[i]),
        )

    def midpoints(self, i: int) -> np.ndarray:
        """Patch i's mid-points, (mid_count[i], 2): made again when asked for, which only a
        trace does (keeping those of thousands of patches costs more than remaking a few)."""
        points, starts, lengths = self.contours
        return midpoints(points, starts[i : i + 1], lengths[i : i + 1])[2]

    def patch(self, i: int, pixels: int, contour: np.ndarray) -> Patch:
        return Patch(int(pixels), contour, self.midpoints(i), self.mean[i].copy(), self.curve(i))


def midpoints(points: np.ndarray, starts: np.ndarray, lengths: np.ndarray):
    """Steps 1-2 for contours stored back to back in `points` (L, 2): for each contour c,
    the mid-points (c[i] + c[n-2-i]) / 2, i = 0 .. (n-2)/2, as in `fit.pair_midpoints`.
    Returns (mid_start, mid_count, midpoints)."""
    count = (lengths - 1) // 2 + 1
    mid_start = (np.cumsum(count) - count).astype(np.int64)
    first = np.repeat(starts - mid_start, count) + np.arange(int(count.sum()))
    last = np.repeat(2 * starts + lengths - 1, count) - first  # start + length - 1 - k
    # an (x, y) int32 pair gathered as one int64; the sums of two pixel coordinates are exact
    # integers, so halving them in float gives (c[i] + c[n-2-i]) / 2 to the bit
    xy = np.ascontiguousarray(points, np.int32).view(np.int64).ravel()
    both = xy[first].view(np.int32).reshape(-1, 2) + xy[last].view(np.int32).reshape(-1, 2)
    mids = both * 0.5
    return mid_start, count, mids


def _horner(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """numpy.polynomial.polynomial.polyval, row by row: coeffs (n, d+1) lowest power first,
    x (n, k). Zero-padded high coefficients leave the result unchanged."""
    c0 = coeffs[:, -1, None] + x * 0
    for i in range(2, coeffs.shape[1] + 1):
        c0 = coeffs[:, -i, None] + c0 * x
    return c0


def _derivative(coeffs: np.ndarray) -> np.ndarray:
    """numpy.polynomial.polynomial.polyder(c) row by row (der[j-1] = j * c[j]), zero-padded."""
    n = coeffs.shape[1]
    der = np.zeros_like(coeffs)
    for j in range(n - 1, 0, -1):
        der[:, j - 1] = j * coeffs[:, j]
    return der


def fit_batch(points: np.ndarray, starts: np.ndarray, lengths: np.ndarray, params, ws=DEFAULT) -> FitBatch:
    """`fit.make_patch` for every contour (points[starts[i]:starts[i]+lengths[i]])."""
    starts = np.asarray(starts, np.int64)
    lengths = np.asarray(lengths, np.int64)
    n = len(starts)
    D = params.max_degree
    count = (lengths - 1) // 2 + 1
    fitted = count >= max(params.min_fit_points, 2)
    out = FitBatch(
        (points, starts, lengths),
        count,
        np.zeros((n, 2)),
        fitted,
        np.zeros((n, 2)),
        np.zeros((n, 2)),
        np.zeros((n, 2)),
        np.zeros((n, D + 1)),
        np.zeros(n, np.int64),
        np.ones(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
    )
    # chunk by chunk: the temporaries of a chunk stay in cache, those of all patches would not
    exact = []
    for a in range(0, n, _CHUNK):
        b = min(a + _CHUNK, n)
        mid_start, _, mids = midpoints(points, starts[a:b], lengths[a:b])
        out.mean[a:b] = np.add.reduceat(mids, mid_start, axis=0) / count[a:b, None]
        at = np.flatnonzero(fitted[a:b])
        if len(at):
            exact.append(a + at[_fit_chunk(out, a + at, params, mids, mid_start[at], ws.lib)])
    for i in np.concatenate(exact) if exact else []:
        _fit_exactly(out, int(i), params)
        out.exact += 1
    return out


def _fit_exactly(out: FitBatch, i: int, params) -> None:
    c = fit_curve(out.midpoints(i), params.max_degree, params.fit_tolerance_px, params.min_fit_points)
    out.origin[i], out.axis[i], out.normal[i] = c.origin, c.axis, c.normal
    out.coeffs[i] = 0.0
    out.coeffs[i, : c.degree + 1] = c.coeffs
    out.degree[i], out.scale[i], out.u_min[i], out.u_max[i], out.rms[i] = c.degree, c.scale, c.u_min, c.u_max, c.rms


def _fit_chunk(out: FitBatch, idx: np.ndarray, params, mids: np.ndarray, mid_start: np.ndarray, lib) -> np.ndarray:
    """`_fit_many`, in C where it was built (`detector.workspace`): the same bits. The patches
    that lost a Cholesky pivot (numpy's rank analysis decides them) and batches where
    np.linspace would change its formula go to `_fit_many`."""
    if lib is None:
        return _fit_many(out, idx, params, mids, mid_start)
    n, D = len(idx), params.max_degree
    axis, normal, coeffs = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, D + 1))
    degree, scale, u_min, u_max, rms = np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    status = np.empty(n, np.uint8)
    origin = np.ascontiguousarray(out.mean[idx])
    if not lib.fit_patches(
        np.ascontiguousarray(mids[:, 0]),
        np.ascontiguousarray(mids[:, 1]),
        np.ascontiguousarray(mid_start, np.int64),
        np.ascontiguousarray(out.mid_count[idx]),
        n,
        origin,
        D,
        float(params.fit_tolerance_px),
        axis,
        normal,
        coeffs,
        degree,
        scale,
        u_min,
        u_max,
        rms,
        status,
    ):
        return _fit_many(out, idx, params, mids, mid_start)
    done = status != 1
    at = idx[done]
    out.origin[at], out.axis[at], out.normal[at], out.coeffs[at] = origin[done], axis[done], normal[done], coeffs[done]
    out.degree[at], out.scale[at], out.u_min[at], out.u_max[at], out.rms[at] = (
        degree[done],
        scale[done],
        u_min[done],
        u_max[done],
        rms[done],
    )
    exact = np.flatnonzero(status == 2)
    redo = np.flatnonzero(~done)
    if len(redo):
        exact = np.sort(np.concatenate([exact, redo[_fit_many(out, idx[redo], params, mids, mid_start[redo])]]))
    return exact


def _fit_many(out: FitBatch, idx: np.ndarray, params, mids: np.ndarray, mid_start: np.ndarray) -> np.ndarray:
    """Fit patches `idx` in place, patch idx[k]'s mid-points being mids[mid_start[k]:][:K];
    returns the positions in `idx` of those that need the exact fit."""
    D, tol = params.max_degree, params.fit_tolerance_px
    K = out.mid_count[idx]
    seg = (np.cumsum(K) - K).astype(np.int64)  # segment starts in the gathered points
    rows = np.repeat(mid_start - seg, K) + np.arange(int(K.sum()))
    mx, my = np.ascontiguousarray(mids[:, 0]), np.ascontiguousarray(mids[:, 1])  # gathers of (M, 2) rows are slow
    owner = np.repeat(np.arange(len(idx)), K)
    origin = out.mean[idx]
    qx = mx[rows] - np.repeat(origin[:, 0], K)
    qy = my[rows] - np.repeat(origin[:, 1], K)
    sxx = np.add.reduceat(qx * qx, seg)
    sxy = np.add.reduceat(qx * qy, seg)
    syy = np.add.reduceat(qy * qy, seg)
    # principal axis of [[sxx, sxy], [sxy, syy]] (largest eigenvalue), in its stable form
    half = (sxx - syy) / 2
    r = np.hypot(half, sxy)
    ax = np.where(sxx >= syy, half + r, sxy)
    ay = np.where(sxx >= syy, sxy, -half + r)
    norm = np.hypot(ax, ay)
    trace = sxx + syy
    bad = ~(2 * r > _MIN_AXIS_GAP * trace) | ~(norm > 0)
    norm = np.where(norm > 0, norm, 1.0)
    ax, ay = ax / norm, ay / norm
    flip = (ax < 0) | ((ax == 0) & (ay < 0))  # fit.py's canonical sense
    ax, ay = np.where(flip, -ax, ax), np.where(flip, -ay, ay)
    nx, ny = -ay, ax
    u = qx * np.repeat(ax, K) + qy * np.repeat(ay, K)
    v = qx * np.repeat(nx, K) + qy * np.repeat(ny, K)
    u_min, u_max = np.minimum.reduceat(u, seg), np.maximum.reduceat(u, seg)
    scale = np.maximum(np.maximum(-u_min, u_max), 1e-6)  # the largest |u|
    s = u / np.repeat(scale, K)
    # power sums: Gram matrix G[j, k] = sum s^(j+k), right-hand side b[j] = sum s^j v; the
    # powers made one after the other as s^k = s^(k-1) * s (s^0 = 1: the sums are K and sum v)
    S = np.empty((len(idx), 2 * D + 1))
    T = np.empty((len(idx), D + 1))
    S[:, 0] = K
    T[:, 0] = np.add.reduceat(v, seg)
    power, tmp = s, np.empty(len(s))
    for k in range(1, 2 * D + 1):
        if k > 1:
            power = power * s
        S[:, k] = np.add.reduceat(power, seg)
        if k <= D:
            T[:, k] = np.add.reduceat(np.multiply(power, v, out=tmp), seg)
    V2 = np.add.reduceat(v * v, seg)
    n = len(idx)
    L = np.zeros((n, D + 1, D + 1))
    pivot_ok = np.ones((n, D + 1), bool)
    # sums written out term by term: the result of a row must not depend on the batch around it
    for j in range(D + 1):
        dj = S[:, 2 * j].copy()
        for k in range(j):
            dj -= L[:, j, k] * L[:, j, k]
        pivot_ok[:, j] = dj > _MIN_PIVOT * S[:, 2 * j]
        L[:, j, j] = np.sqrt(np.where(pivot_ok[:, j], dj, 1.0))
        for i in range(j + 1, D + 1):
            acc = S[:, i + j].copy()
            for k in range(j):
                acc -= L[:, i, k] * L[:, j, k]
            L[:, i, j] = acc / L[:, j, j]
    y = np.zeros((n, D + 1))
    for j in range(D + 1):
        acc = T[:, j].copy()
        for k in range(j):
            acc -= L[:, j, k] * y[:, k]
        y[:, j] = acc / L[:, j, j]
    # degrees tried by fit_curve: 1, then m while there are at least m + 2 mid-points
    top = np.clip(K - 2, 1, D)
    s_lo, s_hi = u_min / scale, u_max / scale  # dividing by scale > 0 keeps the order: the extremes of s
    exact = bad.copy()
    rank = _ranks(s, owner, mids, rows, seg, pivot_ok, top, exact)
    # residual sums of squares of every degree at once: with G = L L' and y = L^-1 b, the
    # least-squares residual of degree m is sum v^2 - (y_0^2 + ... + y_m^2). They are only
    # compared with the tolerance, so the bound on their rounding goes into the margin.
    y2 = np.cumsum(y * y, axis=1)
    rms = np.sqrt(np.maximum(V2[:, None] - y2, 0.0) / K[:, None])
    slack = 1e-12 * (V2[:, None] + y2) / K[:, None] + _RMS_MARGIN * max(1.0, tol)
    used = np.arange(D + 1)[None, :] <= top[:, None]
    sound = np.arange(D + 1)[None, :] + 1 <= rank[:, None]  # deficient degrees: no better than the one below
    exact |= (used & sound & (np.abs(rms * rms - tol * tol) <= slack))[:, 1:].any(axis=1)
    rms_ok = rms <= tol
    candidate = used & sound & rms_ok
    candidate[:, 1:] &= ~rms_ok[:, :-1]
    candidate[:, :2] = False  # degree 1 is the fallback; degree 0 is not tried
    for m in range(3, D + 1):  # the wiggle test, only where the degree would otherwise fit
        ask = np.flatnonzero(candidate[:, m])
        if len(ask):
            c = _solve(L[ask], y[ask], m)
            d2 = _horner(_derivative(_derivative(c)), np.linspace(s_lo[ask], s_hi[ask], 33, axis=1))
            tiny = 1e-9 * np.maximum(1.0, np.abs(d2).max(axis=1))
            candidate[ask, m] &= ~((d2 > tiny[:, None]).any(axis=1) & (d2 < -tiny[:, None]).any(axis=1))
    degree = np.ones(n, np.int64)
    for m in range(2, D + 1):
        degree = np.where(candidate[:, m], m, degree)  # the loop from the top stops at the highest that fits
    chosen = np.zeros((n, D + 1))
    for m in np.unique(degree):
        at = np.flatnonzero(degree == m)
        chosen[at, : m + 1] = _solve(L[at], y[at], int(m))
    rows_n = np.arange(n)
    out.origin[idx] = origin
    out.axis[idx] = np.stack([ax, ay], axis=1)
    out.normal[idx] = np.stack([nx, ny], axis=1)
    out.coeffs[idx] = chosen
    out.degree[idx] = degree
    out.scale[idx] = scale
    out.u_min[idx] = u_min
    out.u_max[idx] = u_max
    out.rms[idx] = rms[rows_n, degree]
    return np.flatnonzero(exact)


def _solve(L: np.ndarray, y: np.ndarray, m: int) -> np.ndarray:
    """Coefficients of degree m: back substitution L[:m+1, :m+1]' c = y[:m+1], row by row."""
    c = np.zeros((len(L), m + 1))
    for j in range(m, -1, -1):
        acc = y[:, j].copy()
        for k in range(j + 1, m + 1):
            acc -= L[:, k, j] * c[:, k]
        c[:, j] = acc / L[:, j, j]
    return c


def _ranks(s, owner, mids, rows, seg, pivot_ok, top, exact) -> np.ndarray:
    """Number of distinct abscissae of each patch whose Gram matrix lost a pivot.

    Repeated mid-points (a short, thick patch pairs several contour points onto the same
    spot) leave fewer distinct abscissae than a high degree has coefficients. fit_curve's
    lstsq then returns the minimum-norm solution, whose residual equals that of the degree
    below, so `fits_data` rejects that degree: it is enough to know the rank. Patches whose
    distinct mid-points project closer than 1e-9 along the axis, or whose Gram matrix is
    ill-conditioned below that rank, are marked in `exact` (fitted by fit_curve)."""
    n, cols = pivot_ok.shape
    rank = np.full(n, cols, np.int64)
    used = np.arange(cols)[None, :] <= top[:, None]
    sus = (~pivot_ok & used).any(axis=1) & ~exact
    pick = np.flatnonzero(sus[owner])
    if not len(pick):
        return rank
    o, x, y, sv = owner[pick], mids[rows[pick], 0], mids[rows[pick], 1], s[pick]
    order = np.lexsort((y, x, o))  # distinct mid-points of each patch
    o, x, y, sv = o[order], x[order], y[order], sv[order]
    first = np.ones(len(o), bool)
    first[1:] = (o[1:] != o[:-1]) | (x[1:] != x[:-1]) | (y[1:] != y[:-1])
    o, sv = o[first], sv[first]
    distinct = np.bincount(o, minlength=n)
    order = np.lexsort((sv, o))
    o, sv = o[order], sv[order]
    same = o[1:] == o[:-1]
    crowded = np.zeros(n, bool)
    crowded[o[1:][same & (np.diff(sv) <= 1e-9)]] = True
    patches = np.flatnonzero(sus)
    rank[patches] = distinct[patches]
    exact[patches[crowded[patches]]] = True
    # ill-conditioned within its rank: a lost pivot among the first `rank` columns
    lost = (~pivot_ok & (np.arange(cols)[None, :] < rank[:, None])).any(axis=1)
    exact |= sus & lost
    return rank
