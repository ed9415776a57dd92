"""The `strands` method, step 4: evidence for which strand lies on top at a crossing.

Every cue looks at the crossing in the frame of the two strands' centre lines (tangent t,
normal n, half width r, crossing angle theta) and returns a signed score: positive says
strand A is on top, negative strand B, about 0 that the cue cannot tell. The *core* is where
the two tubes' bands overlap (|v_A| < r_A and |v_B| < r_B): what shows there is the upper
tube's surface.

- `colour`: the core has the upper strand's colour (decides when the two colours differ;
  scores about 0 when they are the same, by construction).
- `core_shading`: a tube's shading and highlight run along its axis, so in the core the
  image barely changes along the upper strand's direction while it changes along the lower
  one's: mean squared directional derivatives, log ratio.
- `axis_profile`: brightness sampled along each strand's centre line through the crossing.
  The upper strand's profile runs on smoothly; the lower one's crosses the upper tube's dark
  rims and its cross-section: deviation from the straight continuation of the outer parts.
- `edges`: T-junctions. The upper tube's boundary edges run on through the crossing, the
  lower tube's end at the upper one's outline: edge strength across each strand's boundary
  lines inside the core relative to outside.
- `shadow`: the upper tube darkens the lower tube beside it (cast shadow, occlusion):
  brightness along the axis just outside the other tube's band relative to further out.
- `parmar`: the paper's nearest-patch rule (Section VI) on compass-edge windows centred on
  the crossing, one vote per pass, weighted by its confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from detector.common.compass import DIRECTIONS
from detector.common.otsu import thresholded_edge_maps
from detector.common.preprocess import prepare
from detector.common.small_arrays import linspace, median
from detector.paper import decide_windows
from detector.paper.intersect import crossing_angle
from detector.strands.junctions import Candidate
from detector.workspace import DEFAULT

_FAR = float(1 << 20)  # px: sample points beyond are treated as unbounded

CUE_NAMES = ("colour", "core_shading", "axis_profile", "edges", "shadow", "parmar")


class Images:
    """What the cues sample: lightly blurred luminance (float32), its Sobel derivatives (per
    px) and Lab with L halved (lighting changes L far more than the hue), plus the Parmar
    cue's edge maps.

    The cues look at a few places only, so the images are made lazily, in tiles of
    `_TILE` px, as samples need them (`sample`). A tile computed from a crop with a margin,
    the crop starting on a tile's column, holds the same values, bit for bit, as the whole
    image computed at once (checked over a thousand random crops): the filters' vector lanes
    then fall on the same columns."""

    GROUPS = {"gray": "lum", "gx": "lum", "gy": "lum", "lab": "lab"}
    _TILE = 32  # px; a multiple of the widest vector of floats (16)
    _MARGIN = 8  # rows: the widest filter chain (blur, then Sobel) reaches 5

    def __init__(self, bgr: np.ndarray, parmar_binaries: np.ndarray | None = None, ws=DEFAULT):
        self.bgr = bgr
        self.ws = ws
        self.parmar_binaries = parmar_binaries
        h, w = bgr.shape[:2]
        self.size = (w, h)
        tiles = (-(-h // self._TILE), -(-w // self._TILE))
        self._done = {"lum": np.zeros(tiles, bool), "lab": np.zeros(tiles, bool)}
        self._ready: dict[str, list[tuple[int, int, int, int]]] = {"lum": [], "lab": []}  # boxes wholly made
        # uninitialised: only computed tiles are ever read (`_ensure`); kept for the next image
        # of this size where the caller asked for it (`Workspace.keep_buffers`)
        self._arrays = ws.lend(self, {name: (h, w, 3) if name == "lab" else (h, w) for name in self.GROUPS})

    def sample(self, name: str, pts) -> np.ndarray:
        """Bilinear samples of image `name` at (..., 2) points (x, y); see `sample`."""
        p = np.asarray(pts, np.float32)
        if p.size:
            flat = p.reshape(-1, 2)
            # two OpenCV calls rather than numpy's min and max (a few us each, dozens of calls
            # per crossing); boundingRect gives floor(min) and floor(max) - floor(min) + 1
            if cv2.checkRange(flat, True, -_FAR, _FAR)[0]:
                x, y, w, h = cv2.boundingRect(flat)
                # remap reads floor(v) and floor(v) + 1 after rounding v to 1/32 px: one more
                self._ensure(self.GROUPS[name], x - 1, y - 1, x + w + 2, y + h + 2)
            else:  # NaN, infinite or far off: remap may read any border pixel
                self._ensure(self.GROUPS[name], 0, 0, *self.size)
        return sample(self._arrays[name], p)

    def prepare_around(self, centre, group: str, reach: float) -> None:
        """Make the tiles of `group` within `reach` px of `centre` (x, y) now."""
        x, y = float(centre[0]), float(centre[1])
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(reach):
            self._ensure(
                group, math.floor(x - reach), math.floor(y - reach), math.ceil(x + reach) + 1, math.ceil(y + reach) + 1
            )

    def _ensure(self, group: str, x0: int, y0: int, x1: int, y1: int) -> None:
        """Compute the tiles of [x0, x1) x [y0, y1) not yet computed (their bounding box)."""
        t = self._TILE
        w, h = self.size
        # clamped as remap clamps its reads (border replicated): points beyond an edge read it
        x0, y0 = min(max(x0, 0), w - 1), min(max(y0, 0), h - 1)
        x1, y1 = max(min(x1, w), x0 + 1), max(min(y1, h), y0 + 1)
        tx0, ty0 = x0 // t, y0 // t
        tx1, ty1 = -(-x1 // t), -(-y1 // t)
        for bx0, by0, bx1, by1 in self._ready[group]:
            if bx0 <= x0 and by0 <= y0 and x1 <= bx1 and y1 <= by1:
                return
        done = self._done[group][ty0:ty1, tx0:tx1]
        if done.all():
            return
        todo = ~done
        rows, cols = np.flatnonzero(todo.any(axis=1)), np.flatnonzero(todo.any(axis=0))
        ty0, ty1, tx0, tx1 = ty0 + rows[0], ty0 + rows[-1] + 1, tx0 + cols[0], tx0 + cols[-1] + 1
        self._compute(group, tx0 * t, ty0 * t, min(tx1 * t, w), min(ty1 * t, h))
        self._done[group][ty0:ty1, tx0:tx1] = True
        self._ready[group].append((x0, y0, x1, y1))  # all made now: later calls inside it return at once

    def _compute(self, group: str, x0: int, y0: int, x1: int, y1: int) -> None:
        w, h = self.size
        t, m = self._TILE, self._MARGIN
        cx0, cy0, cx1, cy1 = max(x0 - t, 0), max(y0 - m, 0), min(x1 + t, w), min(y1 + m, h)
        crop = self.bgr[cy0:cy1, cx0:cx1]
        inner = (slice(y0 - cy0, y1 - cy0), slice(x0 - cx0, x1 - cx0))
        if group == "lum":
            g = cv2.GaussianBlur(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0), 1.0)
            self._arrays["gray"][y0:y1, x0:x1] = g[inner]
            self._arrays["gx"][y0:y1, x0:x1] = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)[inner] / 8.0
            self._arrays["gy"][y0:y1, x0:x1] = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)[inner] / 8.0
        else:
            lab = cv2.cvtColor(np.ascontiguousarray(cv2.GaussianBlur(crop, (0, 0), 1.0)[inner]), cv2.COLOR_BGR2LAB)
            out = self._arrays["lab"][y0:y1, x0:x1]
            out[:] = lab
            out[..., 0] *= 0.5


@dataclass(frozen=True)
class Frame:
    """The crossing in the frame of its two strands (linearised at the crossing)."""

    c: np.ndarray  # (2,) crossing point
    t: tuple[np.ndarray, np.ndarray]  # tangents of A and B
    n: tuple[np.ndarray, np.ndarray]  # normals
    r: tuple[float, float]  # half widths
    sin: float  # sin of the crossing angle
    cand: Candidate
    du_ds: tuple[float, float] = (1.0, 1.0)  # each parabola's parameter per px of arc at the crossing
    _core: list = field(default_factory=list, compare=False, repr=False)  # core_points' region, made once

    def half_span(self, k: int) -> float:
        """How far strand k's axis runs inside the other strand's band, from the crossing."""
        return self.r[1 - k] / self.sin

    def axis_points(self, k: int, s) -> np.ndarray:
        """Points on strand k's fitted centre line at arc offsets `s` (px) from the crossing."""
        # the parabola's parameter is along its own axis; arc length differs little near the crossing
        return self.cand.strands[k].point(self.cand.u[k] + np.asarray(s, float) * self.du_ds[k])


def frame(cand: Candidate) -> Frame:
    ts = tuple(s.tangent(u) for s, u in zip(cand.strands, cand.u))
    ns = tuple(np.array([-t[1], t[0]]) for t in ts)
    sin = abs(float(ts[0][0] * ts[1][1] - ts[0][1] * ts[1][0]))
    rs = tuple(max(float(s.radius), 1.5) for s in cand.strands)
    du_ds = tuple(float(t @ s.axis) for t, s in zip(ts, cand.strands))
    return Frame(np.array([cand.x, cand.y]), ts, ns, rs, max(sin, 0.15), cand, du_ds)


def sample(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of `img` (HxW or HxWxC) at (..., 2) points (x, y); border replicated."""
    p = np.asarray(pts, np.float32)
    shape = p.shape[:-1]
    flat = p.reshape(-1, 2)
    n = len(flat)
    if n == 0:
        return np.zeros(shape + img.shape[2:], np.float32)
    # remap wants maps narrower than 32767 columns: lay the points out in rows of 4096; one
    # two-channel map (x, y) gives what two maps give, bit for bit, without splitting them
    cols = min(n, 4096)
    rows = -(-n // cols)
    if rows * cols == n:
        grid = np.ascontiguousarray(flat)
    else:
        grid = np.zeros((rows * cols, 2), np.float32)
        grid[:n] = flat
    out = cv2.remap(img, grid.reshape(rows, cols, 2), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if rows * cols != n:
        out = out.reshape((rows * cols,) + img.shape[2:])[:n]
    return out.reshape(shape + img.shape[2:])


def _region(f: Frame, reach: float):
    """Pixel centres around the crossing as (P, 2) points with their coordinates in both frames."""
    x0, y0 = int(math.floor(f.c[0] - reach)), int(math.floor(f.c[1] - reach))
    n = int(math.ceil(2 * reach)) + 1
    yy, xx = np.mgrid[y0 : y0 + n, x0 : x0 + n]
    p = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float32)
    q = p - f.c
    return p, [q @ f.t[k] for k in (0, 1)], [q @ f.n[k] for k in (0, 1)]


@dataclass
class CueResult:
    score: float  # > 0: A on top
    detail: dict = field(default_factory=dict)  # numbers and sample points for the trace


def core_points(f: Frame, shrink: float = 0.8) -> np.ndarray:
    if not f._core:  # the same region for every shrink
        f._core.append(_region(f, (max(f.r) / f.sin) + 2))
    p, _, v = f._core[0]
    inside = (np.abs(v[0]) < shrink * f.r[0]) & (np.abs(v[1]) < shrink * f.r[1])
    return p[inside]


def colour_cue(im: Images, f: Frame, noise: float) -> CueResult:
    core = core_points(f, 0.55)
    arms = [_arm_patch(f, k) for k in (0, 1)]
    if len(core) < 3 or min(len(a) for a in arms) < 3:
        return CueResult(0.0, {"why": "too few samples"})
    lab = im.sample("lab", np.concatenate([core] + arms))  # one call: each sample is its own pixel's
    c = median(lab[: len(core)], axis=0)
    ca, cb = median(lab[len(core) : len(core) + len(arms[0])], axis=0), median(lab[len(core) + len(arms[0]) :], axis=0)
    delta = ca - cb
    mid = 0.5 * (ca + cb)
    score = float(2.0 * (c - mid) @ delta / (delta @ delta + noise * noise))
    return CueResult(
        score,
        {
            "core": c.tolist(),
            "a": ca.tolist(),
            "b": cb.tolist(),
            "difference": float(np.linalg.norm(delta)),
            "points": core,
        },
    )


def _arm_patch(f: Frame, k: int) -> np.ndarray:
    """Centre-line band of strand k on both sides, clear of the other tube."""
    start = f.half_span(k) + f.r[k] / max(f.sin, 0.3) + 1.0
    s = np.concatenate([linspace(start, start + 3 * f.r[k], 8), -linspace(start, start + 3 * f.r[k], 8)])
    axis = f.axis_points(k, s)
    offs = linspace(-0.45, 0.45, 5) * f.r[k]
    return (axis[:, None, :] + offs[None, :, None] * f.n[k][None, None, :]).reshape(-1, 2)


def core_shading_cue(im: Images, f: Frame) -> CueResult:
    core = core_points(f, 0.85)
    if len(core) < 4:
        return CueResult(0.0, {"why": "too few samples"})
    g = np.stack([im.sample("gx", core), im.sample("gy", core)], axis=1)
    ea, eb = (float(np.mean((g @ f.t[k]) ** 2)) for k in (0, 1))
    score = math.log((eb + 1.0) / (ea + 1.0))
    return CueResult(score, {"along_a": ea, "along_b": eb, "points": core})


def _profile(im: Images, f: Frame, k: int):
    """Brightness along strand k's axis: (offsets s, values, inner mask, outer mask)."""
    half = f.half_span(k)
    reach = half + f.r[k] / max(f.sin, 0.3) + 3.0 * f.r[k]
    s = linspace(-reach, reach, int(2 * reach) + 1)
    vals = im.sample("gray", f.axis_points(k, s))
    inner = np.abs(s) <= half + 1.0
    outer = np.abs(s) >= half + f.r[k] / max(f.sin, 0.3) + 1.0
    return s, vals, inner, outer


def axis_profile_cue(im: Images, f: Frame) -> CueResult:
    dev, detail = [], {}
    for k in (0, 1):
        s, vals, inner, outer = _profile(im, f, k)
        left, right = outer & (s < 0), outer & (s > 0)
        if inner.sum() < 2 or left.sum() < 2 or right.sum() < 2:
            return CueResult(0.0, {"why": "too few samples"})
        # the outer parts joined by a straight line: how the strand would continue on top
        sl, vl = s[left].mean(), median(vals[left])
        sr, vr = s[right].mean(), median(vals[right])
        base = vl + (s - sl) * (vr - vl) / (sr - sl)
        level = max(0.5 * (vl + vr), 10.0)
        d = float(np.sqrt(np.mean((vals[inner] - base[inner]) ** 2)) / level)
        dev.append(d)
        detail["ab"[k]] = {"s": s, "values": vals, "inner": inner, "deviation": d}
    return CueResult(dev[1] - dev[0], detail)


def edges_cue(im: Images, f: Frame) -> CueResult:
    ratios, detail = [], {}
    for k in (0, 1):
        half = f.half_span(k)
        inner_s = linspace(-0.75 * half, 0.75 * half, max(5, int(1.5 * half)))
        start = half + f.r[k] / max(f.sin, 0.3) + 2.0
        outer_s = np.concatenate([linspace(start, start + 2 * f.r[k], 6), -linspace(start, start + 2 * f.r[k], 6)])
        strength = []
        # the two boundary lines, a band of +-2 px around each: (side, offset) x points
        shift = np.array([[side * (f.r[k] + 0.5) + dv for dv in (-2.0, -1.0, 0.0, 1.0, 2.0)] for side in (-1.0, 1.0)])
        # inner and outer samples in one call each for gx and gy
        pts = f.axis_points(k, np.concatenate([inner_s, outer_s]))[None, None] + shift[:, :, None, None] * f.n[k]
        g_all = np.abs(im.sample("gx", pts) * f.n[k][0] + im.sample("gy", pts) * f.n[k][1])
        for g in (g_all[:, :, : len(inner_s)], g_all[:, :, len(inner_s) :]):
            best = np.zeros(g.shape[2], np.float32)
            for per_side in g:
                best = best + np.max(per_side, axis=0)
            strength.append(float(np.mean(best)) / 2.0)
        ratio = (strength[0] + 0.5) / (strength[1] + 0.5)
        ratios.append(ratio)
        detail["ab"[k]] = {"inner": strength[0], "outer": strength[1], "ratio": ratio}
    return CueResult(math.log(ratios[0] / ratios[1]), detail)


def shadow_cue(im: Images, f: Frame) -> CueResult:
    dark, detail = [], {}
    for k in (0, 1):
        edge = f.r[1 - k] / f.sin + 1.0
        near = np.concatenate([linspace(edge, edge + f.r[k], 5), -linspace(edge, edge + f.r[k], 5)])
        far = np.concatenate(
            [linspace(edge + 3 * f.r[k], edge + 5 * f.r[k], 5), -linspace(edge + 3 * f.r[k], edge + 5 * f.r[k], 5)]
        )
        v = im.sample("gray", f.axis_points(k, np.concatenate([near, far])))
        vn, vf = v[: len(near)], v[len(near) :]
        # one side may be in shadow, the other not: take the darker side
        sides = [1.0 - float(vn[i : i + 5].mean()) / max(float(vf[i : i + 5].mean()), 10.0) for i in (0, 5)]
        dark.append(max(sides))
        detail["ab"[k]] = {"darkening": max(sides)}
    return CueResult(dark[1] - dark[0], detail)


def parmar_binaries(bgr: np.ndarray, params, mask=None, boxes=None, colored=None, ws=DEFAULT) -> np.ndarray:
    """The paper's thresholded compass edge maps (Sections III-IV) that the nearest-patch cue
    reads: (passes, H, W) uint8 0/1, in the order of `compass.DIRECTIONS`; with `boxes` (the
    cue's windows, `parmar_box`), made inside them only, 0 elsewhere. `colored`: the colour
    filter's mask when the wire mask already made it (`StrandMask.colored`)."""
    return thresholded_edge_maps(prepare(bgr, params, mask, colored=colored, ws=ws).blurred, boxes, ws=ws)[0]


def parmar_box(f: Frame, params, w: int, h: int) -> tuple[int, int, int, int]:
    """A window centred on the crossing: the paper's window size, or wider for wide tubes."""
    half = max(params.window_width, params.window_height, 4.0 * max(f.r) * 2.0) / 2.0
    return (
        max(0, int(f.c[0] - half)),
        max(0, int(f.c[1] - half)),
        min(w, int(f.c[0] + half)),
        min(h, int(f.c[1] + half)),
    )


def parmar_cues(im: Images, frames: list[Frame], params) -> list[CueResult]:
    """The paper's decision (Section VI) in a window centred on each crossing, one per pass;
    the windows of all crossings and passes are decided together (`paper.decide_windows`)."""
    if im.parmar_binaries is None:
        return [CueResult(0.0, {"why": "not asked (strands_parmar_weight 0): no edge maps"}) for _ in frames]
    if not frames:
        return []
    w, h = im.size
    boxes = [parmar_box(f, params, w, h) for f in frames]
    passes = len(DIRECTIONS)
    st = decide_windows(
        im.parmar_binaries,
        np.array(boxes, np.int64),
        np.tile(np.arange(passes), len(frames)),
        np.repeat(np.arange(len(frames)), passes),
        params,
        (w, h),
        ws=im.ws,
    )
    out = []
    for i, f in enumerate(frames):
        angles = [f.cand.strands[k].angle_deg(f.cand.u[k]) for k in (0, 1)]
        votes = {}
        for pi, d in enumerate(DIRECTIONS):
            c = i * passes + pi
            # no decision, or one about another place than this crossing
            if not st.valid[c] or math.hypot(st.x[c] - f.c[0], st.y[c] - f.c[1]) > 2.0 * max(f.r) + 2.0:
                continue
            da, db = (crossing_angle(float(st.over_angle[c]), a) for a in angles)
            votes[d] = float(st.confidence[c]) * (1.0 if da < db else -1.0)
        out.append(CueResult(float(sum(votes.values()) / passes), {"votes": votes, "box": boxes[i]}))
    return out


def parmar_cue(im: Images, f: Frame, params) -> CueResult:
    """`parmar_cues` for one crossing."""
    return parmar_cues(im, [f], params)[0]


def all_cues(im: Images, cands: list[Candidate], params, frames=None) -> list[dict[str, CueResult]]:
    """Every cue of every candidate crossing, in CUE_NAMES order (`frames`: theirs, if made)."""
    frames = [frame(c) for c in cands] if frames is None else frames
    for f in frames:
        # the tiles each crossing's cues read, made in one go per image group rather than a
        # few at a time as samples ask for them: the colour cue's arm patches and the shadow
        # cue's far samples reach furthest (more is made lazily, should a sample need it)
        r = max(f.r)
        im.prepare_around(f.c, "lab", r / f.sin + r / max(f.sin, 0.3) + 3.0 * r + 3.0)
        im.prepare_around(f.c, "lum", r / f.sin + 5.0 * r + 3.0)
    parmar = parmar_cues(im, frames, params)
    return [
        {
            "colour": colour_cue(im, f, params.strands_colour_noise),
            "core_shading": core_shading_cue(im, f),
            "axis_profile": axis_profile_cue(im, f),
            "edges": edges_cue(im, f),
            "shadow": shadow_cue(im, f),
            "parmar": p,
        }
        for f, p in zip(frames, parmar)
    ]
