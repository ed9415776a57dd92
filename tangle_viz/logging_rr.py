"""Turn the detector's trace events into Rerun entities (the entity tree is in the README).

Timelines: `image` (index of the image in the recording), `pass` (0..7), `window` (raster
index within a pass) and `step` (one sequence over all passes and windows of all images), so
that playing `step` walks the eight passes window by window.
"""

from __future__ import annotations

import cv2
import numpy as np
import rerun as rr

from detector.compass import DIRECTIONS

from . import style

# Per-window entities that a window with nothing to show clears, so scrubbing never shows
# the previous window's contours under the current box.
_WINDOW_PARTS = ("patches", "crossing")


def _binary_png(mask: np.ndarray) -> rr.EncodedImage:
    """A bool map as a lossless 1-channel PNG: a few kB, and every viewer backend draws it
    (the web viewer's software renderer showed SegmentationImages empty)."""
    ok, png = cv2.imencode(".png", mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png")


def _crosshair(x: float, y: float, r: float) -> list[list[list[float]]]:
    return [[[x - r, y], [x + r, y]], [[x, y - r], [x, y + r]]]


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

    def __getattr__(self, name):
        return getattr(self._rec, name)


def _under(rec: rr.RecordingStream, prefix: str):
    return _Prefixed(rec, prefix) if prefix.strip("/") else rec


def log_static_styling(rec: rr.RecordingStream, prefix: str = "") -> None:
    """Annotation contexts and series styles, logged once as static data (under `prefix/`)."""
    rec = _under(rec, prefix)
    rec.log("/", rr.AnnotationContext(style.ANNOTATIONS), static=True)
    for d in DIRECTIONS:
        rec.log(f"plots/confidence/{d}", rr.SeriesPoints(colors=[style.PASS_COLORS[d]], names=[d],
                                                         markers="circle", marker_sizes=[3.0]), static=True)
        rec.log(f"plots/threshold/{d}", rr.SeriesPoints(colors=[style.PASS_COLORS[d]], names=[d],
                                                        markers="diamond", marker_sizes=[5.0]), static=True)


class ImageLogger:
    """The trace for one image: call it as `trace(event, **data)` (see `detector.trace`).

    With `prefix` ("a"), every entity goes under it (`a/input/image`, `a/tangles/...`)."""

    def __init__(self, rec: rr.RecordingStream, image_index: int, first_step: int, name: str = "",
                 prefix: str = ""):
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

    def on_color(self, filtered, mask):
        self._at_image_start()
        self.rec.log("input/filtered", rr.Image(filtered, color_model="BGR").compress(jpeg_quality=90))
        self.rec.log("input/mask", _binary_png(mask))

    def on_blur(self, image):
        self._at_image_start()
        self.rec.log("input/blurred", rr.Image(image, color_model="L").compress(jpeg_quality=90))

    def on_pass_begin(self, pass_index, direction, mask):
        self._at(pass_index, 0)
        text = "\n".join(" ".join(f"{v:3d}" for v in row) for row in mask)
        self.rec.log(f"passes/{direction}/mask", rr.TextDocument(f"{direction} mask\n\n{text}"))

    def on_edges(self, pass_index, direction, edge_map, threshold, binary):
        self._at(pass_index, 0)
        base = f"passes/{direction}"
        # shown contrast-stretched (strongest response white); the threshold scalar is in map units
        gain = 255.0 / max(int(edge_map.max()), 1)
        shown = cv2.convertScaleAbs(edge_map, alpha=gain)
        self.rec.log(f"{base}/edges", rr.Image(shown, color_model="L").compress(jpeg_quality=85))
        self.rec.log(f"{base}/binary", _binary_png(binary))
        self.rec.log(f"plots/threshold/{direction}", rr.Scalars(threshold))

    def on_window(self, pass_index, direction, window_index, box, n_patches):
        self.step += 1
        self._at(pass_index, window_index)
        x0, y0, x1, y1 = box
        base = f"passes/{direction}/window"
        self.rec.log(f"{base}/box", rr.Boxes2D(array=[[x0, y0, x1, y1]], array_format=rr.Box2DFormat.XYXY,
                                                colors=[style.PASS_COLORS[direction]],
                                                labels=[f"{direction} #{window_index}: {n_patches} patches"]))
        for part in _WINDOW_PARTS:  # the next events of this window log them again
            self.rec.log(f"{base}/{part}", rr.Clear(recursive=True))
        if window_index == 0 and pass_index > 0:  # the previous pass's window leaves the overlay
            self.rec.log(f"passes/{DIRECTIONS[pass_index - 1]}/window", rr.Clear(recursive=True))

    def on_patches(self, pass_index, window_index, patches):
        self._at(pass_index, window_index)
        base = f"passes/{DIRECTIONS[pass_index]}/window/patches"
        ids = [i + 1 for i in range(len(patches))]
        contours = [np.vstack([p.contour, p.contour[:1]]).astype(np.float32) + 0.5 for p in patches]
        self.rec.log(f"{base}/contours", rr.LineStrips2D(contours, class_ids=ids, radii=rr.Radius.ui_points(1.0)))
        mids = [p.midpoints for p in patches]
        self.rec.log(f"{base}/midpoints", rr.Points2D(np.vstack(mids) + 0.5,
                                                       class_ids=np.repeat(ids, [len(m) for m in mids]),
                                                       radii=rr.Radius.ui_points(2.0)))
        self.rec.log(f"{base}/means", rr.Points2D([p.mean + 0.5 for p in patches], class_ids=ids,
                                                   radii=rr.Radius.ui_points(5.0),
                                                   labels=[f"patch {i}" for i in ids]))
        strips, labels, cids = [], [], []
        for i, p in zip(ids, patches):
            if p.curve is None:
                continue
            c = p.curve
            u = np.linspace(c.u_min, c.u_max, 48)
            strips.append(c.points(u) + 0.5)
            labels.append(f"patch {i}: degree {c.degree}, rms {c.rms:.2f} px")
            cids.append(i)
        if strips:
            self.rec.log(f"{base}/curves", rr.LineStrips2D(strips, class_ids=cids, labels=labels,
                                                            radii=rr.Radius.ui_points(2.0)))

    def on_crossing(self, pass_index, window_index, decision):
        self._at(pass_index, window_index)
        direction = DIRECTIONS[pass_index]
        base = f"passes/{direction}/window/crossing"
        d = decision
        self.rec.log(f"{base}/crosshair", rr.LineStrips2D(_crosshair(d.x + 0.5, d.y + 0.5, 10.0),
                                                           colors=[style.CROSSHAIR], radii=rr.Radius.ui_points(1.5),
                                                           labels=[f"({d.x:.1f}, {d.y:.1f})", ""]))
        dist = ", ".join(f"d{i + 1}={v:.1f}" for i, v in enumerate(d.distances))
        text = (f"{direction} window {window_index}: tangle at ({d.x:.1f}, {d.y:.1f}); patch {d.over + 1} on top "
                f"(d_j {d.distances[d.over]:.1f} px of d_w {d.d_w:.1f}), under patch {d.under + 1}; "
                f"confidence {d.confidence:.3f}; {dist}")
        self.rec.log(f"{base}/decision", rr.TextDocument(text))
        self.rec.log("decisions", rr.TextLog(text, level="INFO"))
        self.rec.log(f"plots/confidence/{direction}", rr.Scalars(d.confidence))

    def on_tangles(self, tangles):
        self.log_tangles("tangles", tangles)

    def log_tangles(self, base, tangles, color=style.OVER, under_color=style.UNDER):
        """Final tangles, shown from the image's first step on so they are always visible."""
        self._at_image_start()
        if not tangles:
            self.rec.log(base, rr.Clear(recursive=True))
            return
        cross = [seg for t in tangles for seg in _crosshair(t.x + 0.5, t.y + 0.5, 14.0)]
        self.rec.log(f"{base}/crosshair", rr.LineStrips2D(cross, colors=[style.CROSSHAIR],
                                                          radii=rr.Radius.ui_points(1.5)))
        self.rec.log(f"{base}/over", rr.LineStrips2D(
            [_direction_segment(t.x + 0.5, t.y + 0.5, t.over_angle_deg, 30) for t in tangles],
            colors=[color], radii=rr.Radius.ui_points(5.0),
            labels=[f"tangle {i + 1}: {t.confidence:.2f} ({t.pass_name})" for i, t in enumerate(tangles)]))
        self.rec.log(f"{base}/under", rr.LineStrips2D(
            [_direction_segment(t.x + 0.5, t.y + 0.5, t.under_angle_deg, 30) for t in tangles],
            colors=[under_color], radii=rr.Radius.ui_points(1.5)))

    def log_params(self, params, method):
        self._at_image_start()
        rows = "\n".join(f"| `{k}` | `{v}` |" for k, v in params.to_dict().items())
        self.rec.log("params", rr.TextDocument(f"# {self.name}\n\nmethod: `{method}`\n\n| parameter | value |\n|---|---|\n{rows}",
                                               media_type=rr.MediaType.MARKDOWN))
