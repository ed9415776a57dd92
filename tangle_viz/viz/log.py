"""Turn the detector's trace events into Rerun entities: the parts both methods share.

Each method's events have their logger: `tangle_viz.viz.log_paper.PaperLogger` (the eight
passes, window by window) and `tangle_viz.viz.log_strands.StrandsLogger` (mask, skeleton,
junctions, cues); `tangle_viz.viz.stream.logger_for(method)` picks it. The entity trees are in docs/debugger.md.

Timelines: `image` (index of the image in the recording), `pass` (0..7), `window` (raster
index within a pass) and `step` (one sequence over all passes and windows of all images), so
that playing `step` walks the eight passes window by window.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import rerun as rr

from detector.common.compass import DIRECTIONS
from tangle_viz.annotate import nearest_on_box, place_labels, strand_marks
from tangle_viz.viz import style


def binary_png(mask: np.ndarray) -> rr.EncodedImage:
    """A bool map as a lossless 1-channel PNG: a few kB, and every viewer backend draws it
    (the web viewer's software renderer showed SegmentationImages empty)."""
    ok, png = cv2.imencode(".png", mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png")


def crosshair(x: float, y: float, r: float) -> list[list[list[float]]]:
    return [[[x - r, y], [x + r, y]], [[x, y - r], [x, y + r]]]


# a drawn label's size in screen px, and how far below its point the viewer draws it
LABEL_CHAR_PX, LABEL_HEIGHT_PX = 7.0, 16.0
LABEL_BELOW_PX = 10.0
VIEW_PX = 720.0  # about the longest side, in screen px, the viewer first shows an image at
MARK_HALF_PX = 30.0  # half the length of a tangle's over and under lines


def mark_scale(size) -> float:
    """How much the marks and labels drawn in image px shrink on an image of `size` (w, h; zeros:
    unknown) smaller than 640x480, which the viewer shows enlarged to fit: its diagonal over 800,
    at most 1 (the review's truth marks, `review_view.log_truth`, shrink by the same ratio
    but are not capped at 1)."""
    return min(1.0, math.hypot(*size) / 800.0) if size[0] and size[1] else 1.0


def log_labels(rec, base, points, texts, color, size, obstacles=()) -> None:
    """`texts` drawn beside their `points` (x, y) as `base/labels`, each with a leader line from
    its point (`base/leaders`), placed as `--draw` places them (`annotate.place_labels`): clear of
    one another and of the `obstacles` points, inside the image of `size` (w, h; zeros: unknown),
    so that a knot's crossings a few tube widths apart stay readable."""
    # image px per screen px: a large image is shown shrunk, and its labels take more of it
    k = max(1.0, max(size) / VIEW_PX) * mark_scale(size)
    sizes = [(k * LABEL_CHAR_PX * len(s), k * LABEL_HEIGHT_PX) for s in texts]
    w, h = size if size[0] and size[1] else (1 << 20, 1 << 20)
    boxes = place_labels(points, sizes, (h, w), obstacles, 0.7 * MARK_HALF_PX * mark_scale(size))
    rec.log(
        f"{base}/labels",
        rr.Points2D(
            [(0.5 * (x0 + x1), 0.5 * (y0 + y1) - k * LABEL_BELOW_PX) for x0, y0, x1, y1 in boxes],
            labels=texts,
            colors=[color],
            radii=rr.Radius.ui_points(0.1),
            show_labels=True,
        ),
    )
    rec.log(
        f"{base}/leaders",
        rr.LineStrips2D(
            [[p, nearest_on_box(p, b)] for p, b in zip(points, boxes)], colors=[color], radii=rr.Radius.ui_points(0.75)
        ),
    )


def _label(i, t) -> str:
    return f"tangle {i + 1}: {t.confidence:.2f}" + (f" ({t.pass_name})" if t.pass_name in DIRECTIONS else "")


def _direction_segment(x, y, angle_deg, half_len):
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)]) * half_len
    return [[x - d[0], y - d[1]], [x + d[0], y + d[1]]]


class _Prefixed:
    """A RecordingStream that puts every entity it logs under `prefix/` (e.g. `a/input/image`),
    so that two runs can share one recording; everything else goes to the stream unchanged."""

    def __init__(self, rec: rr.RecordingStream, prefix: str):
        self._rec, self._prefix = rec, prefix.strip("/")

    def log(self, path: str, *args, **kwargs):
        path = path.strip("/")
        return self._rec.log(f"{self._prefix}/{path}" if path else self._prefix, *args, **kwargs)

    def send_columns(self, path: str, *args, **kwargs):
        path = path.strip("/")
        return self._rec.send_columns(f"{self._prefix}/{path}" if path else self._prefix, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._rec, name)


def _under(rec: rr.RecordingStream, prefix: str):
    return _Prefixed(rec, prefix) if prefix.strip("/") else rec


def log_static_styling(rec: rr.RecordingStream, prefix: str = "") -> None:
    """Annotation contexts and series styles, logged once as static data (under `prefix/`)."""
    rec = _under(rec, prefix)
    rec.log("/", rr.AnnotationContext(style.ANNOTATIONS), static=True)
    for d in DIRECTIONS:
        rec.log(
            f"plots/confidence/{d}",
            rr.SeriesPoints(colors=[style.PASS_COLORS[d]], names=[d], markers="circle", marker_sizes=[3.0]),
            static=True,
        )
        rec.log(
            f"plots/threshold/{d}",
            rr.SeriesPoints(colors=[style.PASS_COLORS[d]], names=[d], markers="diamond", marker_sizes=[5.0]),
            static=True,
        )


class TraceLogger:
    """The trace for one image: call it as `trace(event, **data)` (see `detector.trace`). The
    events of one method are methods `on_<event>` of its subclass; this class logs those every
    method emits (`input`, `tangles`) and the parameters.

    With `prefix` ("a"), every entity goes under it (`a/input/image`, `a/tangles/...`)."""

    def __init__(self, rec: rr.RecordingStream, image_index: int, first_step: int, name: str = "", prefix: str = ""):
        self.rec = _under(rec, prefix)
        self.image_index = image_index
        self.first_step = first_step
        self.step = first_step
        self.name = name
        self.image_size = (0, 0)

    # --- time ------------------------------------------------------------------------------
    def _at(self, pass_index=None, window=None):
        self.rec.set_time("image", sequence=self.image_index)
        self.rec.set_time("step", sequence=self.step)
        if pass_index is not None:
            self.rec.set_time("pass", sequence=pass_index)
        if window is not None:
            self.rec.set_time("window", sequence=window)

    def _at_image_start(self):
        self.rec.reset_time()
        self.rec.set_time("image", sequence=self.image_index)
        self.rec.set_time("step", sequence=self.first_step)

    # --- events ----------------------------------------------------------------------------
    def __call__(self, event: str, **data) -> None:
        getattr(self, "on_" + event)(**data)

    def on_input(self, image):
        self._at_image_start()
        self.image_size = (image.shape[1], image.shape[0])
        self.rec.log("input/image", rr.Image(image, color_model="BGR").compress(jpeg_quality=90))

    def on_tangles(self, tangles):
        self.flush()
        self.log_tangles("tangles", tangles)

    def on_strands(self, strands, groups, tangles, gaps, dropped=(), lines=()):
        """The traced strands and their knot analysis: drawn by the strands logger (`log_strands`);
        the paper's recording leaves them out."""

    def flush(self) -> None:
        """Send what the logger keeps back (the paper's windows of the current pass)."""

    def log_tangles(self, base, tangles, color=style.OVER, under_color=style.UNDER):
        """Final tangles, shown from the image's first step on so they are always visible."""
        self._at_image_start()
        if not tangles:
            self.rec.log(base, rr.Clear(recursive=True))
            return
        half = MARK_HALF_PX * mark_scale(self.image_size)
        cross = [seg for t in tangles for seg in crosshair(t.x + 0.5, t.y + 0.5, 14.0 * half / MARK_HALF_PX)]
        self.rec.log(
            f"{base}/crosshair", rr.LineStrips2D(cross, colors=[style.CROSSHAIR], radii=rr.Radius.ui_points(1.5))
        )
        self.rec.log(
            f"{base}/over",
            rr.LineStrips2D(
                [_direction_segment(t.x + 0.5, t.y + 0.5, t.over_angle_deg, half) for t in tangles],
                colors=[color],
                radii=rr.Radius.ui_points(5.0),
                labels=[f"tangle {i + 1}: {t.confidence:.2f} ({t.pass_name})" for i, t in enumerate(tangles)],
                show_labels=False,  # on hover; drawn, the labels of a knot's tangles covered one another
            ),
        )
        # the drawn labels, each beside its crossing clear of the others (the line's on hover)
        log_labels(
            self.rec,
            base,
            [(t.x + 0.5, t.y + 0.5) for t in tangles],
            [_label(i, t) for i, t in enumerate(tangles)],
            color,
            self.image_size,
            strand_marks(tangles, half),
        )
        self.rec.log(
            f"{base}/under",
            rr.LineStrips2D(
                [_direction_segment(t.x + 0.5, t.y + 0.5, t.under_angle_deg, half) for t in tangles],
                colors=[under_color],
                radii=rr.Radius.ui_points(1.5),
            ),
        )

    def log_params(self, params, method):
        self._at_image_start()
        rows = "\n".join(f"| `{k}` | `{v}` |" for k, v in params.to_dict().items())
        self.rec.log(
            "params",
            rr.TextDocument(
                f"# {self.name}\n\nmethod: `{method}`\n\n| parameter | value |\n|---|---|\n{rows}",
                media_type=rr.MediaType.MARKDOWN,
            ),
        )
