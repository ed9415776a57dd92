"""A failure case of `tangle-viz eval --review` (`tangle_viz.evaluation.review`), rendered.

`write_review_recording` runs the detector once more with the full trace (every pass, window,
patch and decision, as `tangle-viz detect --record` writes it) and adds the ground truth
beside the result:

- ``truth/crossings``   true crossings (style.TRUTH), labelled with the strands that cross
- ``truth/match_radius`` the matching radius around each of them
- ``truth/over``        the true strand on top, a bold segment along its direction
- ``truth/under``       the strand below, a thin segment
- ``truth/unknown_top`` both strands, thin, where the labels do not say which is on top
- ``review/missed``     true crossings no tangle matched (red ring)
- ``review/false``      tangles that match no true crossing (orange ring)
- ``review/wrong_top``  matched crossings with the wrong strand on top (violet ring)
- ``review/summary``    what went wrong, as text

`write_failure_picture` saves the same as a picture (JPEG or PNG) (truth left, detector right)
for the index.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import rerun as rr

import detector
from detector.common.convert import as_bgr8
from tangle_viz import memory
from tangle_viz.evaluation.review import summary_markdown
from tangle_viz.imageio import atomic_path
from tangle_viz.viz import style
from tangle_viz.viz.blueprint import review_blueprint
from tangle_viz.viz.stream import ImageRecording, Stream

MISSED = (255, 60, 60)
FALSE = (255, 160, 0)
WRONG_TOP = (190, 110, 255)


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


def _segment(x, y, angle_deg, half):
    a = math.radians(float(angle_deg))
    dx, dy = math.cos(a) * half, math.sin(a) * half
    return [[x - dx, y - dy], [x + dx, y + dy]]


def _circle(x, y, r, n=40):
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([x + r * np.cos(t), y + r * np.sin(t)], 1)


def _branch_angles(t) -> list[float]:
    angles = _get(t, "branch_angles_deg") or (_get(t, "over_angle_deg"), _get(t, "under_angle_deg"))
    return [float(a) for a in angles if a is not None]


def log_truth(rec, truth, tangles, score, image_index: int = 0, step: int = 0, scale: float = 1.0) -> None:
    """The ground truth and the failures of one image, shown from the image's first step on."""
    rec.reset_time()
    rec.set_time("image", sequence=image_index)
    rec.set_time("step", sequence=step)
    half = 30.0 * scale  # same length as the detector's over/under segments, scaled with the image
    c = 0.5  # pixel centres, as the detector's own entities
    if truth:
        labels = []
        for i, t in enumerate(truth):
            if _get(t, "over") is None:
                labels.append(f"truth {i + 1}: top unknown")
            elif _get(t, "over") == _get(t, "under"):
                labels.append(f"truth {i + 1}: strand {_get(t, 'over')} over itself")
            else:
                labels.append(f"truth {i + 1}: strand {_get(t, 'over')} over {_get(t, 'under')}")
        rec.log(
            "truth/crossings",
            rr.Points2D(
                [[_get(t, "x") + c, _get(t, "y") + c] for t in truth],
                colors=[style.TRUTH],
                radii=rr.Radius.ui_points(4.0),
                labels=labels,
            ),
        )
        rec.log(
            "truth/match_radius",
            rr.LineStrips2D(
                [_circle(_get(t, "x") + c, _get(t, "y") + c, score.radius_px) for t in truth],
                colors=[style.TRUTH],
                radii=rr.Radius.ui_points(0.75),
            ),
        )
        known = [t for t in truth if _get(t, "over") is not None and _get(t, "over_angle_deg") is not None]
        unknown = [t for t in truth if t not in known]
        if known:
            rec.log(
                "truth/over",
                rr.LineStrips2D(
                    [_segment(_get(t, "x") + c, _get(t, "y") + c, _get(t, "over_angle_deg"), half) for t in known],
                    colors=[style.TRUTH],
                    radii=rr.Radius.ui_points(5.0),
                ),
            )
            rec.log(
                "truth/under",
                rr.LineStrips2D(
                    [_segment(_get(t, "x") + c, _get(t, "y") + c, _get(t, "under_angle_deg"), half) for t in known],
                    colors=[style.TRUTH],
                    radii=rr.Radius.ui_points(1.5),
                ),
            )
        # both directions where the labels give them but not which is on top (mBEST self-crossings)
        branches = [(t, a) for t in unknown for a in _branch_angles(t)]
        if branches:
            rec.log(
                "truth/unknown_top",
                rr.LineStrips2D(
                    [_segment(_get(t, "x") + c, _get(t, "y") + c, a, half) for t, a in branches],
                    colors=[style.TRUTH],
                    radii=rr.Radius.ui_points(1.5),
                ),
            )
    ring = score.radius_px * 1.2

    def rings(path, points, color, text):
        if points:
            rec.log(
                path,
                rr.LineStrips2D(
                    [_circle(x + c, y + c, ring) for x, y in points],
                    colors=[color],
                    radii=rr.Radius.ui_points(2.5),
                    labels=[text] * len(points),
                ),
            )

    rings("review/missed", [(_get(truth[i], "x"), _get(truth[i], "y")) for i in score.missed], MISSED, "missed")
    rings("review/false", [(tangles[j].x, tangles[j].y) for j in score.false], FALSE, "false tangle")
    rings(
        "review/wrong_top",
        [(_get(truth[m.truth], "x"), _get(truth[m.truth], "y")) for m in score.wrong_top],
        WRONG_TOP,
        "wrong strand on top",
    )
    rec.log(
        "review/summary", rr.TextDocument(summary_markdown(truth, tangles, score), media_type=rr.MediaType.MARKDOWN)
    )


def _bgr(rgb):
    return tuple(int(v) for v in rgb[::-1])


def failure_picture(image, truth, tangles, score, max_width: int = 1400) -> np.ndarray:
    """The input twice, side by side: left the ground truth, right the detector's tangles;
    rings mark missed (red), false (orange) and wrong-top (violet) crossings. BGR uint8."""
    base = as_bgr8(image, 1e4)
    h, w = base.shape[:2]
    k = max(1.0, math.hypot(w, h) / 800.0)
    half, thick, thin = 30 * k, max(2, round(4 * k)), max(1, round(1.5 * k))
    left, right = (cv2.addWeighted(base, 0.75, np.zeros_like(base), 0.25, 0) for _ in range(2))

    def seg(img, x, y, a, color, width):
        (x0, y0), (x1, y1) = _segment(x, y, a, half)
        cv2.line(img, (round(x0), round(y0)), (round(x1), round(y1)), color, width, cv2.LINE_AA)

    for t in truth:
        x, y = _get(t, "x"), _get(t, "y")
        if _get(t, "over") is not None and _get(t, "over_angle_deg") is not None:
            seg(left, x, y, _get(t, "under_angle_deg"), _bgr(style.TRUTH), thin)
            seg(left, x, y, _get(t, "over_angle_deg"), _bgr(style.TRUTH), thick)
        else:
            for a in _branch_angles(t):
                seg(left, x, y, a, _bgr(style.TRUTH), thin)
        cv2.circle(left, (round(x), round(y)), round(score.radius_px), _bgr(style.TRUTH), 1, cv2.LINE_AA)
    for d in tangles:
        seg(right, d.x, d.y, d.under_angle_deg, _bgr(style.UNDER), thin)
        seg(right, d.x, d.y, d.over_angle_deg, _bgr(style.OVER), thick)
        cv2.putText(
            right,
            f"{d.confidence:.2f}",
            (round(d.x + 8 * k), round(d.y - 8 * k)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45 * k,
            _bgr(style.CROSSHAIR),
            max(1, round(k)),
            cv2.LINE_AA,
        )
    ring = round(score.radius_px * 1.2)
    marks = (
        [(_get(truth[i], "x"), _get(truth[i], "y"), MISSED) for i in score.missed]
        + [(tangles[j].x, tangles[j].y, FALSE) for j in score.false]
        + [(_get(truth[m.truth], "x"), _get(truth[m.truth], "y"), WRONG_TOP) for m in score.wrong_top]
    )
    for img in (left, right):
        for x, y, color in marks:
            cv2.circle(img, (round(x), round(y)), ring, _bgr(color), thick, cv2.LINE_AA)
    for img, text in ((left, "ground truth"), (right, "detector")):
        cv2.putText(
            img,
            text,
            (round(10 * k), round(28 * k)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.8 * k,
            (255, 255, 255),
            max(1, round(2 * k)),
            cv2.LINE_AA,
        )
    pair = np.hstack([left, np.full((h, max(2, round(4 * k)), 3), 255, np.uint8), right])
    if pair.shape[1] > max_width:
        f = max_width / pair.shape[1]
        pair = cv2.resize(pair, (max_width, round(pair.shape[0] * f)), interpolation=cv2.INTER_AREA)
    return pair


def write_failure_picture(path, image, truth, tangles, score) -> None:
    suffix = Path(path).suffix.lower()
    quality = [cv2.IMWRITE_JPEG_QUALITY, 85] if suffix in (".jpg", ".jpeg") else []
    ok, data = cv2.imencode(suffix, failure_picture(image, truth, tangles, score), quality)
    if not ok:
        raise OSError(f"cannot encode {path}")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data.tobytes())


def write_review_recording(path, image, name: str, params, method, truth, score, tangles) -> bool:
    """Write the full trace of one image plus its ground truth to `path` (atomically).

    Returns whether the traced run found the same tangles as the scored run.
    """
    with Stream(Path(path), blueprint=review_blueprint()) as stream:
        rec = ImageRecording(stream, name, params, method, own_stream=False)
        traced = detector.detect(image, params, rec.trace, method=method, workspace=memory.workspace())
        log_truth(
            stream.rec,
            truth,
            tangles,
            score,
            rec.trace.image_index,
            rec.trace.first_step,
            scale=math.hypot(*image.shape[:2][::-1]) / 800.0,
        )
        stream.advance(rec.trace)
    return tuple(traced.tangles) == tuple(tangles)
