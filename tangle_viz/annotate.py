"""Pictures of results (OpenCV only, no rerun): `tangle-viz detect --draw` and `eval --review`.

`draw_result(image, result)` is the annotated result of one image (a small one enlarged first):
each crossing numbered, the strand on top bold (green) and the strand below thin (magenta), a
label per crossing with its number and confidence placed where it overlaps no other label and
no strand mark, the warnings written along the bottom. The photo is dimmed and every mark has a
dark outline, so that it stays readable on a busy background.

`failure_picture` is eval's review picture (truth left, detector right) from the same pieces,
a small image enlarged as in `draw_result`.
`write_picture` encodes by the file's suffix and replaces the file only when complete.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from detector.common.convert import as_bgr8
from detector.strands.method import scaled_px
from tangle_viz import palette
from tangle_viz.errors import shown
from tangle_viz.imageio import atomic_path

PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg")
FONT = cv2.FONT_HERSHEY_SIMPLEX
OUTLINE = (0, 0, 0)


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


def scale_of(shape) -> float:
    """Line widths and text grow with the image: 1 up to an 800 px diagonal."""
    h, w = shape[:2]
    return max(1.0, math.hypot(w, h) / 800.0)


def segment(x, y, angle_deg, half):
    """The two ends of a segment of half-length `half` through (x, y) along `angle_deg`."""
    a = math.radians(float(angle_deg))
    dx, dy = math.cos(a) * half, math.sin(a) * half
    return [[x - dx, y - dy], [x + dx, y + dy]]


def _pt(p):
    return round(float(p[0])), round(float(p[1]))


def draw_segment(img, x, y, angle_deg, half, color, width, outline: bool = True) -> None:
    """A strand mark; with `outline`, a dark border first so it shows on any background."""
    a, b = segment(x, y, angle_deg, half)
    if outline:
        cv2.line(img, _pt(a), _pt(b), OUTLINE, width + 2, cv2.LINE_AA)
    cv2.line(img, _pt(a), _pt(b), color, width, cv2.LINE_AA)


def draw_text(img, text, org, scale, color, thickness, outline: bool = True) -> None:
    if outline:
        cv2.putText(img, text, org, FONT, scale, OUTLINE, thickness + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, FONT, scale, color, thickness, cv2.LINE_AA)


def dimmed(image, amount: float = 0.35) -> np.ndarray:
    """The image as BGR uint8, darkened by `amount`, as a canvas for marks."""
    base = as_bgr8(image, 1e4)
    return cv2.addWeighted(base, 1.0 - amount, np.zeros_like(base), amount, 0)


# --- label placement ------------------------------------------------------------------------------


def _overlap(a, b) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h if w > 0 and h > 0 else 0.0


def place_labels(
    anchors, sizes, shape, obstacles=(), distance: float = 20.0, reserved=()
) -> list[tuple[int, int, int, int]]:
    """A box (x0, y0, x1, y1) per label: near its anchor, inside the image, overlapping no box
    placed before it nor a `reserved` box (text bands), and as few `obstacles` points (the strand
    marks) as possible.

    Candidates go round the anchor in eight directions at growing distances; the first one with
    no overlap at all wins, else the one with the least."""
    h, w = shape[:2]
    pts = np.asarray(obstacles, float).reshape(-1, 2)
    placed: list[tuple[float, float, float, float]] = [tuple(b) for b in reserved]
    out = []
    for (ax, ay), (tw, th) in zip(anchors, sizes):
        best, best_cost = None, math.inf
        for ring in (1.0, 1.7, 2.6, 3.8, 5.5):
            r = distance * ring
            for k in range(8):
                a = math.radians(-45 + 45 * k)
                cx, cy = ax + r * math.cos(a), ay + r * math.sin(a)
                x0 = cx - tw / 2 + math.cos(a) * tw / 2
                y0 = cy - th / 2 + math.sin(a) * th / 2
                box = (x0, y0, x0 + tw, y0 + th)
                outside = tw * th - _overlap(box, (0, 0, w, h))
                crowd = sum(_overlap(box, p) for p in placed)
                if len(pts):
                    inside = (pts[:, 0] > box[0]) & (pts[:, 0] < box[2]) & (pts[:, 1] > box[1]) & (pts[:, 1] < box[3])
                    covered = float(inside.sum())
                else:
                    covered = 0.0
                cost = 50 * outside + 20 * crowd + 30 * covered * th + ring
                if cost < best_cost:
                    best, best_cost = box, cost
            if best_cost < 10:  # nothing hidden at this distance: stop looking further out
                break
        placed.append(best)
        out.append(tuple(round(v) for v in best))
    return out


def nearest_on_box(point, box) -> tuple[float, float]:
    """The point of `box` (x0, y0, x1, y1) nearest `point`: where a label's leader line ends."""
    return min(max(point[0], box[0]), box[2]), min(max(point[1], box[1]), box[3])


def strand_marks(tangles, half) -> np.ndarray:
    """Points along every strand mark, for labels to stay off."""
    s = np.linspace(-1, 1, 9)
    pts = []
    for t in tangles:
        for a in (t.over_angle_deg, t.under_angle_deg):
            r = math.radians(a)
            pts += [(t.x + math.cos(r) * half * v, t.y + math.sin(r) * half * v) for v in s]
    return np.asarray(pts, float).reshape(-1, 2)


def _label_box(img, box, text, scale, thickness, color) -> None:
    x0, y0, x1, y1 = box
    roi = img[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)]
    if roi.size:
        roi[:] = (roi * 0.25).astype(np.uint8)  # a dark plate: the text reads on any background
    cv2.rectangle(img, (x0, y0), (x1, y1), color, 1, cv2.LINE_AA)
    (_, th), base = cv2.getTextSize(text, FONT, scale, thickness)
    pad = (y1 - y0 - th - base) // 2
    cv2.putText(img, text, (x0 + pad + 2, y1 - pad - base), FONT, scale, (255, 255, 255), thickness, cv2.LINE_AA)


def _wrap(text: str, width_px: float, scale: float, thickness: int) -> list[str]:
    """`text` in lines at most `width_px` wide in this font."""
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and cv2.getTextSize(trial, FONT, scale, thickness)[0][0] > width_px:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


def _band(img, lines, top: int | None, k: float, color, scale: float) -> tuple[int, int, int, int]:
    """`lines` on a dark band across `img`: at the top (`top` None: at the bottom). Returns the band's box."""
    h = img.shape[0]
    weight = max(1, round(k))
    (_, ch), base = cv2.getTextSize("Mg", FONT, scale, weight)
    step = round(ch + base + 6 * k)
    height = step * len(lines) + round(6 * k)
    y0 = max(0, h - height) if top is None else top
    img[y0 : y0 + height] = (img[y0 : y0 + height] * 0.3).astype(np.uint8)
    for i, line in enumerate(lines):
        org = (round(10 * k), y0 + round(3 * k) + step * (i + 1) - base)
        cv2.putText(img, line, org, FONT, scale, color, weight, cv2.LINE_AA)
    return (0, y0, img.shape[1], y0 + height)


# --- pictures ---------------------------------------------------------------------------------------


def draw_tangles(img, tangles, k: float, numbered: bool = True, confidence_name: str = "top", reserved=()) -> None:
    """The tangles' strand marks onto `img` (in place), each labelled '#n top 0.98' (numbered)
    or '0.98', the labels placed apart from each other, from the marks and from `reserved` boxes."""
    half, thick, thin = 30 * k, max(3, round(4 * k)), max(1, round(1.5 * k))
    for t in tangles:
        draw_segment(img, t.x, t.y, t.under_angle_deg, half, palette.bgr(palette.UNDER), thin)
    for t in tangles:
        draw_segment(img, t.x, t.y, t.over_angle_deg, half, palette.bgr(palette.OVER), thick)
        cv2.circle(img, _pt((t.x, t.y)), max(2, round(3 * k)), palette.bgr(palette.CROSSHAIR), -1, cv2.LINE_AA)
    scale, weight = 0.45 * k, max(1, round(k))
    texts = [
        (f"#{i + 1} {confidence_name} {t.confidence:.2f}" if numbered else f"{t.confidence:.2f}")
        for i, t in enumerate(tangles)
    ]
    sizes = []
    for text in texts:
        (tw, th), base = cv2.getTextSize(text, FONT, scale, weight)
        sizes.append((tw + 8 * k, th + base + 6 * k))
    anchors = [(t.x, t.y) for t in tangles]
    boxes = place_labels(anchors, sizes, img.shape, strand_marks(tangles, half), 0.7 * half, reserved)
    for t, box in zip(tangles, boxes):
        cv2.line(
            img, _pt((t.x, t.y)), _pt(nearest_on_box((t.x, t.y), box)), palette.bgr(palette.CROSSHAIR), 1, cv2.LINE_AA
        )
    for box, text in zip(boxes, texts):
        _label_box(img, box, text, scale, weight, palette.bgr(palette.CROSSHAIR))


def draw_warnings(img, warnings, k: float) -> tuple[int, int, int, int] | None:
    """The warnings, wrapped, on a dark band along the bottom of `img` (in place); the band's box."""
    if not warnings:
        return None
    scale, weight = 0.5 * k, max(1, round(k))
    width = img.shape[1] - 20 * k
    lines = [line for text in warnings for line in _wrap(f"warning: {text}", width, scale, weight)]
    return _band(img, lines, None, k, palette.bgr(palette.WARNING), scale)


# a picture of an image with a shorter diagonal is drawn on the image enlarged to this one: at a
# 168x224 image's own size the header covered a third of it and the labels one another
DRAW_MIN_DIAGONAL_PX = 800.0
TANGLE_FIELDS = ("over_angle_deg", "under_angle_deg", "confidence")
TRUTH_FIELDS = ("over", "over_angle_deg", "under_angle_deg", "branch_angles_deg")


def enlarged(image) -> tuple[np.ndarray, float, float]:
    """`image` enlarged (bicubic) to a diagonal of `DRAW_MIN_DIAGONAL_PX` where it is smaller, and
    the factors (x, y) it was enlarged by (1, 1: as it is)."""
    h, w = image.shape[:2]
    f = DRAW_MIN_DIAGONAL_PX / math.hypot(w, h)
    if f <= 1.0:
        return image, 1.0, 1.0
    size = (round(w * f), round(h * f))
    return cv2.resize(image, size, interpolation=cv2.INTER_CUBIC), size[0] / w, size[1] / h


def moved(items, sx: float, sy: float, fields) -> tuple:
    """Points with an x and a y (objects or dicts) in the pixels of their image enlarged by `sx`,
    `sy` (pixel centres to pixel centres), each with its `fields` kept."""
    if sx == sy == 1.0:
        return tuple(items)
    return tuple(
        SimpleNamespace(
            **dict(zip("xy", scaled_px(_get(t, "x"), _get(t, "y"), sx, sy))), **{n: _get(t, n) for n in fields}
        )
        for t in items
    )


def draw_result(image, result, title: str | None = None) -> np.ndarray:
    """`image` with the result drawn on it (see the module docstring); BGR uint8, the image's
    size, or `enlarged` where it is small. `result` is a `detector.Result` (or anything with
    `tangles`, `warnings` and `method`)."""
    img, sx, sy = enlarged(dimmed(image))
    tangles = moved(_get(result, "tangles", ()), sx, sy, TANGLE_FIELDS)
    k = scale_of(img.shape)
    method = _get(result, "method", "")
    name = "P(top)" if method == "strands" else "confidence"
    header = title or (
        f"{len(tangles)} tangle{'s' if len(tangles) != 1 else ''}"
        + (f" ({method})" if method else "")
        + f": bold green = strand on top, thin magenta = below, #n {name}"
    )
    bands = [_band(img, _wrap(header, img.shape[1] - 20 * k, 0.5 * k, max(1, round(k))), 0, k, (255,) * 3, 0.5 * k)]
    bands.append(draw_warnings(img, tuple(_get(result, "warnings", ())), k))
    name = "top" if method == "strands" else "conf"
    draw_tangles(img, tangles, k, numbered=True, confidence_name=name, reserved=[b for b in bands if b])
    return img


def summary_line(name: str, result) -> str:
    """One line for a person: 'photo.jpg: 2 tangles: #1 (320, 240) top 0.98, #2 ...; 1 warning'."""
    tangles = tuple(_get(result, "tangles", ()))
    parts = [f"#{i + 1} ({t.x:.0f}, {t.y:.0f}) {t.confidence:.2f}" for i, t in enumerate(tangles)]
    shown = ", ".join(parts[:6]) + (f", ... {len(parts) - 6} more" if len(parts) > 6 else "")
    text = f"{name}: {len(tangles)} tangle{'s' if len(tangles) != 1 else ''}" + (f": {shown}" if shown else "")
    n_warn = len(tuple(_get(result, "warnings", ())))
    if n_warn:
        text += f"; {n_warn} warning{'s' if n_warn != 1 else ''}"
    return text


def failure_picture(image, truth, tangles, score, max_width: int = 1400) -> np.ndarray:
    """The input twice, side by side: left the ground truth, right the detector's tangles;
    rings mark missed (red), false (orange) and wrong-top (violet) crossings. BGR uint8; a small
    image is `enlarged` first, as in `draw_result`."""
    left, sx, sy = enlarged(dimmed(image, 0.25))
    right = left.copy()
    truth, tangles = moved(truth, sx, sy, TRUTH_FIELDS), moved(tangles, sx, sy, TANGLE_FIELDS)
    radius = score.radius_px * 0.5 * (sx + sy)
    h, w = left.shape[:2]
    k = scale_of(left.shape)
    half, thick, thin = 30 * k, max(2, round(4 * k)), max(1, round(1.5 * k))
    color = palette.bgr(palette.TRUTH)
    for t in truth:
        x, y = _get(t, "x"), _get(t, "y")
        if _get(t, "over") is not None and _get(t, "over_angle_deg") is not None:
            draw_segment(left, x, y, _get(t, "under_angle_deg"), half, color, thin, outline=False)
            draw_segment(left, x, y, _get(t, "over_angle_deg"), half, color, thick, outline=False)
        else:
            angles = _get(t, "branch_angles_deg") or (_get(t, "over_angle_deg"), _get(t, "under_angle_deg"))
            for a in (a for a in angles if a is not None):
                draw_segment(left, x, y, a, half, color, thin, outline=False)
        cv2.circle(left, _pt((x, y)), round(radius), color, 1, cv2.LINE_AA)
    draw_tangles(right, tuple(tangles), k, numbered=False)
    ring = round(radius * 1.2)
    marks = (
        [(_get(truth[i], "x"), _get(truth[i], "y"), palette.MISSED) for i in score.missed]
        + [(tangles[j].x, tangles[j].y, palette.FALSE) for j in score.false]
        + [(_get(truth[m.truth], "x"), _get(truth[m.truth], "y"), palette.WRONG_TOP) for m in score.wrong_top]
    )
    for img in (left, right):
        for x, y, c in marks:
            cv2.circle(img, _pt((x, y)), ring, palette.bgr(c), thick, cv2.LINE_AA)
    for img, text in ((left, "ground truth"), (right, "detector")):
        draw_text(img, text, (round(10 * k), round(28 * k)), 0.8 * k, (255, 255, 255), max(1, round(2 * k)), False)
    pair = np.hstack([left, np.full((h, max(2, round(4 * k)), 3), 255, np.uint8), right])
    if pair.shape[1] > max_width:
        f = max_width / pair.shape[1]
        pair = cv2.resize(pair, (max_width, round(pair.shape[0] * f)), interpolation=cv2.INTER_AREA)
    return pair


def write_picture(path, picture: np.ndarray) -> None:
    """Encode `picture` (BGR) by the suffix of `path` (PNG or JPEG) and replace `path` only when
    the whole file is written."""
    suffix = Path(path).suffix.lower()
    if suffix not in PICTURE_SUFFIXES:
        raise ValueError(f"{shown(path)}: a picture must end in {', '.join(PICTURE_SUFFIXES)}")
    quality = [cv2.IMWRITE_JPEG_QUALITY, 90] if suffix in (".jpg", ".jpeg") else []
    ok, data = cv2.imencode(suffix, picture, quality)
    if not ok:
        raise OSError(f"cannot encode {path}")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data.tobytes())
