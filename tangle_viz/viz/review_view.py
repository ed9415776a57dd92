"""A failure case of `tangle-viz eval --review` (`tangle_viz.evaluation.review`), rendered.

`write_review_recording` runs the detector once more with the full trace (every pass, window,
patch and decision, as `tangle-viz detect --record` writes it) and adds the ground truth
beside the result:

- ``truth/crossings``   true crossings (style.TRUTH), their strands on hover
- ``truth/labels``      "truth N: strand A over B", drawn beside each (``truth/leaders``: a line to it)
- ``truth/match_radius`` the matching radius around each of them
- ``truth/over``        the true strand on top, a bold segment along its direction
- ``truth/under``       the strand below, a thin segment
- ``truth/unknown_top`` both strands, thin, where the labels do not say which is on top
- ``review/missed``     true crossings no tangle matched (red ring; the rings' words on hover)
- ``review/false``      tangles that match no true crossing (orange ring)
- ``review/wrong_top``  matched crossings with the wrong strand on top (violet ring)
- ``review/summary``    what went wrong, as text

`write_failure_picture` saves the same as a picture (JPEG or PNG) (truth left, detector right)
for the index, drawn by `tangle_viz.annotate.failure_picture`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr

import detector
from tangle_viz import memory
from tangle_viz.annotate import failure_picture, segment, write_picture
from tangle_viz.evaluation.review import summary_markdown
from tangle_viz.palette import FALSE, MISSED, WRONG_TOP
from tangle_viz.viz import style
from tangle_viz.viz.blueprint import review_blueprint
from tangle_viz.viz.log import log_labels
from tangle_viz.viz.stream import ImageRecording, Stream


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


_segment = segment


def _circle(x, y, r, n=40):
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([x + r * np.cos(t), y + r * np.sin(t)], 1)


def _branch_angles(t) -> list[float]:
    angles = _get(t, "branch_angles_deg") or (_get(t, "over_angle_deg"), _get(t, "under_angle_deg"))
    return [float(a) for a in angles if a is not None]


def log_truth(rec, truth, tangles, score, image_index: int = 0, step: int = 0, scale: float = 1.0, size=(0, 0)) -> None:
    """The ground truth and the failures of one image (of `size`, w x h), shown from the image's
    first step on."""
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
        centres = [(_get(t, "x") + c, _get(t, "y") + c) for t in truth]
        rec.log(
            "truth/crossings",
            rr.Points2D(
                centres,
                colors=[style.TRUTH],
                radii=rr.Radius.ui_points(4.0),
                labels=labels,
                show_labels=False,  # drawn apart below, as the tangles' labels
            ),
        )
        # the labels keep off the truth's strand lines, nine points along each
        along = np.linspace(-half, half, 9)
        marks = [
            (_get(t, "x") + c + math.cos(math.radians(a)) * v, _get(t, "y") + c + math.sin(math.radians(a)) * v)
            for t in truth
            for a in _branch_angles(t)
            for v in along
        ]
        log_labels(rec, "truth", centres, labels, style.TRUTH, size, marks)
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
                    show_labels=False,  # on hover: the colour says it, and "what went wrong" lists them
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


def write_failure_picture(path, image, truth, tangles, score) -> None:
    write_picture(path, failure_picture(image, truth, tangles, score))


def write_review_recording(path, image, name: str, params, method, truth, score, tangles, mask=None) -> bool:
    """Write the full trace of one image plus its ground truth to `path` (atomically); `mask`:
    the wire mask the scored run was given, if any.

    Returns whether the traced run found the same tangles as the scored run.
    """
    with Stream(Path(path), blueprint=review_blueprint()) as stream:
        rec = ImageRecording(stream, name, params, method, own_stream=False)
        traced = detector.detect(image, params, rec.trace, method=method, mask=mask, workspace=memory.workspace())
        log_truth(
            stream.rec,
            truth,
            tangles,
            score,
            rec.trace.image_index,
            rec.trace.first_step,
            scale=math.hypot(*image.shape[:2][::-1]) / 800.0,
            size=image.shape[:2][::-1],
        )
        stream.advance(rec.trace)
    return tuple(traced.tangles) == tuple(tangles)
