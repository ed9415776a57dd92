"""Draw shaded tubes with exact crossing ground truth: the project's own test images.

A strand is a centre-line polyline with a width and a colour. It is cut into pieces that are
painted one after another; a piece painted later lies on top, occludes what is below and casts
a soft shadow on it. So the strand on top at every crossing is known exactly: it is the piece
painted later, and its pixels cover the crossing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class Strand:
    points: np.ndarray  # (N, 2) float centre line, x then y, in px
    width: float = 14.0  # px, tube diameter
    color: tuple[int, int, int] = (40, 40, 220)  # BGR
    name: str = ""
    # surface look; the defaults give the plain glossy tube
    texture: str = ""  # "" smooth, "plied": helically twisted plies like a rope
    gloss: float = 1.0  # strength of the specular highlight, 0 = matte
    plies: int = 3  # plies wound around the axis ("plied" only)
    ply_pitch: float = 0.0  # px along the axis per full turn of a ply; 0 = 2.5 x width


@dataclass(frozen=True)
class Crossing:
    x: float
    y: float
    over: int  # strand index on top
    under: int  # strand index below
    over_angle_deg: float  # strand directions at the crossing, [0, 180), image coordinates
    under_angle_deg: float


@dataclass
class Scene:
    image: np.ndarray  # BGR uint8
    crossings: list[Crossing]
    owner: np.ndarray  # int32 HxW: strand index of the visible pixel, -1 = background
    strands: list[Strand] = field(default_factory=list)


def resample(points, step: float = 2.0) -> np.ndarray:
    """Resample a polyline at (about) equal arc-length steps."""
    p = np.asarray(points, float)
    seg = np.hypot(*np.diff(p, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=1)


def line(center, angle_deg: float, length: float) -> np.ndarray:
    """A straight centre line through `center` along `angle_deg` (image coordinates)."""
    c = np.asarray(center, float)
    d = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    return resample([c - d * length / 2, c + d * length / 2])


def _pieces(strands, piece_len: float):
    """Cut every strand into pieces of about `piece_len` px: (strand, piece, points)."""
    out = []
    for si, s in enumerate(strands):
        pts = resample(s.points)
        k = max(1, int(round(len(pts) * 2.0 / piece_len)))
        bounds = np.linspace(0, len(pts) - 1, k + 1).round().astype(int)
        for pi in range(k):
            out.append((si, pi, pts[bounds[pi] : bounds[pi + 1] + 1]))
    return out


def pieces(strands, piece_len: float = 48.0):
    """The pieces `render` paints, as (strand index, piece index, centre-line points).

    `render`'s `order` indexes this list, so callers can plan which piece lies on top.
    """
    return _pieces(strands, piece_len)


def render(
    strands: list[Strand],
    size: tuple[int, int] = (640, 480),
    background=(30, 30, 30),
    order: list[int] | None = None,
    piece_len: float = 48.0,
    shadow_offset=(3.0, 4.0),
    shadow_sigma: float = 3.0,
    shadow_strength: float = 0.55,
) -> Scene:
    """Paint `strands` on `background` (a BGR colour or an HxWx3 image).

    Pieces are painted in `order` (indices into the piece list; default: strand by strand,
    along each strand), so later pieces lie on top.
    """
    w, h = size
    if isinstance(background, np.ndarray):
        img = background.astype(np.float32).copy()
    else:
        img = np.empty((h, w, 3), np.float32)
        img[:] = background
    owner = np.full((h, w), -1, np.int32)  # strand index of what is visible
    owner_piece = np.full((h, w), -1, np.int32)
    zbuf = np.zeros((h, w), np.float32)  # normal z of the visible tube pixel
    pieces = _pieces(strands, piece_len)
    order = list(range(len(pieces))) if order is None else list(order)
    rank = {p: r for r, p in enumerate(order)}
    arc_start = _piece_arc_starts(pieces)
    # Every step below only changes pixels near the piece, so it works on a window around it:
    # the tube plus room for the shadow's offset and blur (blur radius as OpenCV picks it for
    # float images: 4 sigma), with a spare pixel. Outside the window the shadow is exactly 0.
    blur_radius = int(math.ceil(4.0 * shadow_sigma)) + 1
    margin = blur_radius + int(math.ceil(abs(shadow_offset[0]))) + int(math.ceil(abs(shadow_offset[1]))) + 2

    for idx in order:
        si, pi, pts = pieces[idx]
        s = strands[si]
        r = s.width / 2.0
        box = _tube_box(pts, r, w, h)
        if box is None:
            continue  # entirely outside the image: paints nothing, casts no visible shadow
        x0, y0, x1, y1 = (
            max(0, box[0] - margin),
            max(0, box[1] - margin),
            min(w, box[2] + margin),
            min(h, box[3] + margin),
        )
        win = np.s_[y0:y1, x0:x1]
        alpha, z, along, across = _tube_profile(pts, r, (x0, y0, x1, y1), box, bool(s.texture))
        # soft shadow on what lies below, but not on this strand's neighbouring pieces
        sh = _shift(alpha, shadow_offset)
        sh = cv2.GaussianBlur(sh, (0, 0), shadow_sigma) * shadow_strength
        same = np.zeros((y1 - y0, x1 - x0), bool)
        for nb in (idx - 1, idx + 1):
            if 0 <= nb < len(pieces) and pieces[nb][0] == si:
                same |= owner_piece[win] == nb
        sh[same] = 0.0
        img[win] *= (1.0 - sh)[..., None]
        # where this piece overlaps its own neighbours, the union of the two tubes shows
        alpha = np.where(same & (z < zbuf[win]), 0.0, alpha).astype(np.float32)
        # cylinder shading plus a highlight
        color = np.asarray(s.color, np.float32)
        body = 0.35 + 0.65 * z
        if s.texture:
            body = body * _texture(s, along + arc_start[idx], across, r)
        shade = body[..., None] * color + (70.0 * s.gloss * z**12)[..., None]
        a = alpha[..., None]
        img[win] = img[win] * (1 - a) + shade * a
        vis = alpha > 0.5
        owner[win][vis] = si
        owner_piece[win][vis] = idx
        zbuf[win][vis] = z[vis]

    crossings = _crossings(pieces, rank)
    image = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    return Scene(image, crossings, owner, list(strands))


def _piece_arc_starts(pieces) -> list[float]:
    """Arc length (px) along its strand at which every piece starts: textures run on across pieces."""
    starts, run, last = [], 0.0, None
    for si, _, pts in pieces:
        if si != last:
            run, last = 0.0, si
        starts.append(run)
        run += float(np.hypot(*np.diff(pts, axis=0).T).sum())
    return starts


def _tube_box(pts, r, w, h):
    """Pixel box (x0, y0, x1, y1) outside which the tube piece has no coverage, or None."""
    m = int(math.ceil(r + 3))
    x0 = max(0, int(pts[:, 0].min()) - m)
    y0 = max(0, int(pts[:, 1].min()) - m)
    x1 = min(w, int(pts[:, 0].max()) + m + 1)
    y1 = min(h, int(pts[:, 1].max()) + m + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def _tube_profile(pts, r, window, box, want_surface=False):
    """Coverage (anti-aliased) and normal z (0 at the rim, 1 on the axis) of one tube piece,
    on `window` (x0, y0, x1, y1); computed inside `box`, zero elsewhere.

    With `want_surface`, also the surface coordinates of every pixel: arc length along the
    piece of the nearest centre-line point, and signed distance across (px, + on the left).
    """
    wx0, wy0, wx1, wy1 = window
    x0, y0, x1, y1 = box
    alpha = np.zeros((wy1 - wy0, wx1 - wx0), np.float32)
    z = np.zeros_like(alpha)
    along = np.zeros_like(alpha) if want_surface else None
    across = np.zeros_like(alpha) if want_surface else None
    # exact distance to the polyline, all segments at once (float64 like the per-segment
    # formula with float64 end points, then stored as float32), but only on the pixels near
    # the centre line: a thick polyline with a spare margin marks them; elsewhere the tube
    # has neither coverage nor z, as if the distance were infinite
    near = np.zeros((y1 - y0, x1 - x0), np.uint8)
    fixed = np.round((pts - [x0, y0]) * 16).astype(np.int32)  # 4 fractional bits
    cv2.polylines(near, [fixed.reshape(-1, 1, 2)], False, 1, int(2 * math.ceil(r + 3) + 1), cv2.LINE_8, 4)
    rows, cols = np.nonzero(near)
    yy = (rows + y0).astype(np.float32)
    xx = (cols + x0).astype(np.float32)
    a, b = pts[:-1], pts[1:]
    if len(pts) == 1:
        a, b = pts, pts
    ax, ay = a[:, 0], a[:, 1]
    dx, dy = b[:, 0] - ax, b[:, 1] - ay
    ll = dx * dx + dy * dy
    px = xx[:, None] - ax  # (pixels, segments)
    py = yy[:, None] - ay
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ll > 0, np.clip((px * dx + py * dy) / ll, 0, 1), 0.0)
    dist = np.hypot(px - t * dx, py - t * dy)
    nearest = np.argmin(dist, axis=-1)[:, None]
    d = np.full((y1 - y0, x1 - x0), np.inf, np.float32)
    d[rows, cols] = np.take_along_axis(dist, nearest, axis=-1)[:, 0]
    if want_surface:
        seg = np.sqrt(ll)
        s_start = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        k = nearest[:, 0]
        s_best = np.zeros_like(d)
        s_best[rows, cols] = s_start[k] + np.take_along_axis(t, nearest, axis=-1)[:, 0] * seg[k]
        side = np.take_along_axis(px * dy - py * dx, nearest, axis=-1)[:, 0]
        v_best = np.zeros_like(d)
        v_best[rows, cols] = np.where(side >= 0, 1.0, -1.0) * d[rows, cols]
    inner = np.s_[y0 - wy0 : y1 - wy0, x0 - wx0 : x1 - wx0]
    alpha[inner] = np.clip(r + 0.5 - d, 0, 1)
    z[inner] = np.sqrt(np.clip(1 - (d / r) ** 2, 0, 1))
    if want_surface:
        along[inner] = s_best
        across[inner] = v_best
    return alpha, z, along, across


def _texture(s: Strand, along, across, r):
    """Brightness factor of a textured tube at surface coordinates (arc length, signed offset)."""
    if s.texture != "plied":
        raise ValueError(f"unknown strand texture {s.texture!r}")
    pitch = s.ply_pitch if s.ply_pitch > 0 else 2.5 * s.width
    # angle around the axis of the visible surface point: the plies' helix runs diagonally
    phi = np.arcsin(np.clip(across / max(r, 1e-6), -1.0, 1.0))
    g = np.mod(s.plies * (along / pitch + phi / (2 * math.pi)), 1.0)
    ply = np.sqrt(np.sin(math.pi * g))  # each ply is round: dark grooves between plies
    fibres = 0.93 + 0.07 * np.cos(2 * math.pi * (3.0 * s.plies * along / pitch - 2.0 * phi))
    return ((0.5 + 0.5 * ply) * fibres).astype(np.float32)


def _shift(a, offset):
    m = np.float32([[1, 0, offset[0]], [0, 1, offset[1]]])
    return cv2.warpAffine(a, m, (a.shape[1], a.shape[0]))


def _angle(p, q) -> float:
    return math.degrees(math.atan2(q[1] - p[1], q[0] - p[0])) % 180.0


def _crossings(pieces, rank) -> list[Crossing]:
    """Intersections of centre lines between pieces; the piece painted later is on top."""
    found: list[Crossing] = []
    for i, j, x, y, ai, aj in piece_hits(pieces):
        si, sj = pieces[i][0], pieces[j][0]
        top_i = rank[i] > rank[j]
        c = Crossing(
            x,
            y,
            over=si if top_i else sj,
            under=sj if top_i else si,
            over_angle_deg=ai if top_i else aj,
            under_angle_deg=aj if top_i else ai,
        )
        if all(math.hypot(c.x - o.x, c.y - o.y) > 3 for o in found):
            found.append(c)
    return found


def piece_hits(pieces):
    """Where the centre lines of two pieces cross: (i, j, x, y, angle_i, angle_j), i < j.

    Neighbouring pieces of one strand share an end point and are skipped.
    """
    if not pieces:
        return
    lo = np.array([p[2].min(axis=0) for p in pieces])
    hi = np.array([p[2].max(axis=0) for p in pieces])
    # only pieces whose bounding boxes touch can cross
    touch = ((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :])).all(axis=-1)
    for i, j in zip(*np.nonzero(np.triu(touch, k=1))):
        si, pi, P = pieces[i]
        sj, pj, Q = pieces[j]
        if si == sj and abs(pi - pj) <= 1:
            continue  # neighbours share an end point
        for x, y, ai, aj in _polyline_hits(P, Q):
            yield int(i), int(j), x, y, ai, aj


def _polyline_hits(P, Q):
    a, b = P[:-1], P[1:]
    c, d = Q[:-1], Q[1:]
    r = b - a
    s = d - c
    denom = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    qp = c[None, :, :] - a[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / denom
        u = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / denom
    hit = (denom != 0) & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    for i, j in zip(*np.nonzero(hit)):
        x, y = a[i] + t[i, j] * r[i]
        yield float(x), float(y), _angle(a[i], b[i]), _angle(c[j], d[j])


# --- ready-made scenes for the demo and the tests ---------------------------------------------


def x_crossing(
    size=(640, 480),
    center=None,
    angles=(30.0, 125.0),
    length: float = 360.0,
    widths=(16.0, 16.0),
    colors=((40, 40, 210), (200, 120, 30)),
    background=(30, 30, 30),
) -> Scene:
    """Two straight tubes crossing once; the second (default blue) lies on top."""
    w, h = size
    c = (w / 2, h / 2) if center is None else center
    strands = [
        Strand(line(c, angles[0], length), widths[0], colors[0], "a"),
        Strand(line(c, angles[1], length), widths[1], colors[1], "b"),
    ]
    return render(strands, size, background)


def curved_wire(size=(640, 480), width=16.0, color=(40, 160, 220), background=(30, 30, 30)) -> Scene:
    """One gently curved tube with no crossing."""
    w, h = size
    t = np.linspace(0, 1, 200)
    pts = np.stack([w * (0.1 + 0.8 * t), h * (0.5 + 0.18 * np.sin(2.2 * t * math.pi))], axis=1)
    return render([Strand(pts, width, color, "a")], size, background)


def demo_scene(size=(640, 480)) -> Scene:
    """The built-in example: a red, a blue and a yellow tube, three crossings."""
    w, h = size
    t = np.linspace(0, 1, 300)
    red = np.stack([w * (0.08 + 0.84 * t), h * (0.30 + 0.25 * t + 0.08 * np.sin(3 * math.pi * t))], 1)
    blue = np.stack([w * (0.30 + 0.12 * np.sin(2 * math.pi * t)), h * (0.06 + 0.88 * t)], 1)
    yellow = np.stack([w * (0.92 - 0.55 * t), h * (0.12 + 0.75 * t)], 1)
    strands = [
        Strand(red, 16.0, (45, 45, 205), "red"),
        Strand(blue, 14.0, (205, 110, 35), "blue"),
        Strand(yellow, 15.0, (40, 200, 215), "yellow"),
    ]
    return render(strands, size, (32, 34, 36))
