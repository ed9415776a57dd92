"""Turn the detector's trace events into Rerun entities (the entity tree is in the README).

Timelines: `image` (index of the image in the recording), `pass` (0..7), `window` (raster
index within a pass) and `step` (one sequence over all passes and windows of all images), so
that playing `step` walks the eight passes window by window.
"""

from __future__ import annotations

import cv2
import numpy as np
import rerun as rr

from detector.common.compass import DIRECTIONS

from tangle_viz.viz import style

# Per-window entities that a window with nothing to show clears, so scrubbing never shows
# the previous window's contours under the current box.
_WINDOW_PARTS = ("patches", "crossing")


def _binary_png(mask: np.ndarray) -> rr.EncodedImage:
    """A bool map as a lossless 1-channel PNG: a few kB, and every viewer backend draws it
    (the web viewer's software renderer showed SegmentationImages empty)."""
    ok, png = cv2.imencode(".png", mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png")


class _PassRows:
    """What one pass logged per window, kept until the pass ends."""

    def __init__(self, pass_index: int, direction: str):
        self.pass_index, self.direction = pass_index, direction
        self.windows: list = []  # (step, window, box, n_patches)
        self.patches: list = []  # (step, window, patches)
        self.crossings: list = []  # (step, window, decision)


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
        self._pass = None  # the current pass's windows, sent together by _flush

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
        self._flush()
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

    # Per-window data is kept for the whole pass and sent as columns, one call per entity
    # (a few dozen calls per image instead of a dozen per window): same entities, same
    # timelines, same values as logging each window on its own.
    def on_window(self, pass_index, direction, window_index, box, n_patches):
        self.step += 1
        if self._pass is None or self._pass.pass_index != pass_index:
            self._flush()
            self._pass = _PassRows(pass_index, direction)
        self._pass.windows.append((self.step, window_index, box, n_patches))
        if window_index == 0 and pass_index > 0:  # the previous pass's window leaves the overlay
            self._at(pass_index, window_index)
            self.rec.log(f"passes/{DIRECTIONS[pass_index - 1]}/window", rr.Clear(recursive=True))

    def on_patches(self, pass_index, window_index, patches):
        self._pass.patches.append((self.step, window_index, patches))

    def on_crossing(self, pass_index, window_index, decision):
        self._pass.crossings.append((self.step, window_index, decision))

    def on_tangles(self, tangles):
        self._flush()
        self.log_tangles("tangles", tangles)

    def flush(self) -> None:
        """Send what is kept of the current pass (done by the next pass and by `tangles`)."""
        self._flush()

    def _times(self, pass_index, steps, windows):
        n = len(steps)
        return [rr.TimeColumn("image", sequence=np.full(n, self.image_index)),
                rr.TimeColumn("step", sequence=np.asarray(steps, np.int64)),
                rr.TimeColumn("pass", sequence=np.full(n, pass_index)),
                rr.TimeColumn("window", sequence=np.asarray(windows, np.int64))]

    def _flush(self) -> None:
        rows, self._pass = self._pass, None
        if rows is None or not rows.windows:
            return
        pi, d = rows.pass_index, rows.direction
        base = f"passes/{d}/window"
        steps, wins, boxes, counts = zip(*rows.windows)
        times = self._times(pi, steps, wins)
        n = len(steps)
        # the clears first: at a window's own step, its patches (sent later) are newer and show
        for part in _WINDOW_PARTS:
            self.rec.send_columns(f"{base}/{part}", indexes=times, columns=rr.Clear.columns(is_recursive=[True] * n))
        b = np.asarray(boxes, np.float64)
        self.rec.send_columns(f"{base}/box", indexes=times, columns=rr.Boxes2D.columns(
            centers=(b[:, :2] + b[:, 2:]) / 2, half_sizes=(b[:, 2:] - b[:, :2]) / 2,
            colors=[style.PASS_COLORS[d]] * n,
            labels=[f"{d} #{w}: {k} patches" for w, k in zip(wins, counts)]))
        if rows.patches:
            self._send_patches(pi, f"{base}/patches", rows.patches)
        for step, window_index, decision in rows.crossings:
            self.step, saved = step, self.step
            self._log_crossing(pi, window_index, decision)
            self.step = saved

    def _send_patches(self, pass_index, base, entries):
        steps, wins, lists = zip(*entries)
        times = self._times(pass_index, steps, wins)
        n_rows = len(steps)
        contours, ids, mids, mid_ids, means, mean_labels, per_row, mids_per_row = [], [], [], [], [], [], [], []
        curve_rows, curves, curve_ids, curve_labels, curves_per_row = [], [], [], [], []
        for r, patches in enumerate(lists):
            per_row.append(len(patches))
            count_mid = 0
            n_curves = 0
            for i, p in enumerate(patches, 1):
                contours.append(np.vstack([p.contour, p.contour[:1]]).astype(np.float32) + 0.5)
                ids.append(i)
                mids.append(p.midpoints + 0.5)
                mid_ids.append(np.full(len(p.midpoints), i))
                count_mid += len(p.midpoints)
                means.append(p.mean + 0.5)
                mean_labels.append(f"patch {i}")
                if p.curve is not None:
                    c = p.curve
                    curves.append(c.points(np.linspace(c.u_min, c.u_max, 48)) + 0.5)
                    curve_ids.append(i)
                    curve_labels.append(f"patch {i}: degree {c.degree}, rms {c.rms:.2f} px")
                    n_curves += 1
            mids_per_row.append(count_mid)
            if n_curves:
                curve_rows.append(r)
                curves_per_row.append(n_curves)
        one_each = [1] * n_rows
        self.rec.send_columns(f"{base}/contours", indexes=times, columns=[
            *rr.LineStrips2D.columns(strips=contours, class_ids=ids).partition(per_row),
            *rr.LineStrips2D.columns(radii=[rr.Radius.ui_points(1.0)] * n_rows).partition(one_each)])
        self.rec.send_columns(f"{base}/midpoints", indexes=times, columns=[
            *rr.Points2D.columns(positions=np.vstack(mids), class_ids=np.concatenate(mid_ids)).partition(mids_per_row),
            *rr.Points2D.columns(radii=[rr.Radius.ui_points(2.0)] * n_rows).partition(one_each)])
        self.rec.send_columns(f"{base}/means", indexes=times, columns=[
            *rr.Points2D.columns(positions=np.array(means), class_ids=ids, labels=mean_labels).partition(per_row),
            *rr.Points2D.columns(radii=[rr.Radius.ui_points(5.0)] * n_rows).partition(one_each)])
        if curve_rows:
            times = self._times(pass_index, [steps[r] for r in curve_rows], [wins[r] for r in curve_rows])
            self.rec.send_columns(f"{base}/curves", indexes=times, columns=[
                *rr.LineStrips2D.columns(strips=curves, class_ids=curve_ids, labels=curve_labels).partition(curves_per_row),
                *rr.LineStrips2D.columns(radii=[rr.Radius.ui_points(2.0)] * len(curve_rows)).partition(
                    [1] * len(curve_rows))])

    def _log_crossing(self, pass_index, window_index, decision):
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

    # --- method `strands` (detector.strands.method) ---------------------------------------------------
    # Everything lives under `strands/`: the mask, skeleton and junctions from the image's first
    # step on; the cues of candidate i at step first_step + 1 + i (timeline `crossing` = i), so
    # scrubbing `step` walks the crossings one by one.
    _STRAND_COLORS = ((255, 140, 0), (0, 190, 255))  # strand A orange, strand B sky blue

    def on_strand_mask(self, mask, score, threshold, source):
        self._at_image_start()
        self.rec.log("strands/mask", _binary_png(mask))
        if score is not None:
            self.rec.log("strands/score", rr.Image(score, color_model="L").compress(jpeg_quality=90))
        otsu = f"Otsu threshold {threshold:.0f} on the colour difference to the background (strands/score)"
        how = {"otsu": otsu, "color": otsu + ", narrowed to the --color colours",
               "mask": "external mask (--mask)"}.get(source, source)
        self.rec.log("strands/mask_info", rr.TextDocument(f"wire mask: {how}; {mask.mean():.1%} of the image"))

    def on_wires(self, mask, raw, tube, probability, regions, branches, kept_fraction, blob_fraction, warnings=()):
        """The wire mask judged as wires (detector/strands/wires.py): what was kept, P(wire) and
        the tube contrast of every branch, and each dropped region or branch with its reason."""
        self._at_image_start()
        self.rec.log("strands/wires/mask", _binary_png(mask))
        self.rec.log("strands/wires/raw", _binary_png(raw))
        if probability is not None:
            self.rec.log("strands/wires/probability", rr.Image((probability * 255).astype(np.uint8), color_model="L"))
        scaled = np.clip(tube * 4.0 + 128.0, 0, 255).astype(np.uint8)  # 128 = flat; brighter: a shaded tube
        self.rec.log("strands/wires/tube_contrast", rr.Image(scaled, color_model="L").compress(jpeg_quality=90))
        dropped = [b for b in branches if not b.kept]
        if dropped:
            self.rec.log("strands/wires/dropped", rr.LineStrips2D(
                [b.path.astype(np.float32) + 0.5 for b in dropped], colors=[(255, 0, 200)],
                radii=rr.Radius.ui_points(2.0), labels=[b.why for b in dropped], show_labels=False))
        else:
            self.rec.log("strands/wires/dropped", rr.Clear(recursive=False))
        kept = [b for b in branches if b.kept]
        if kept:
            self.rec.log("strands/wires/kept", rr.LineStrips2D(
                [b.path.astype(np.float32) + 0.5 for b in kept], colors=[(60, 230, 90)], radii=rr.Radius.ui_points(1.0),
                labels=[f"P(wire) {b.probability:.2f}, tube contrast {b.tube_contrast:.1f}" for b in kept],
                show_labels=False))
        else:
            self.rec.log("strands/wires/kept", rr.Clear(recursive=False))
        if regions:
            self.rec.log("strands/wires/regions", rr.Boxes2D(
                array=[[r["x"], r["y"], r["w"], r["h"]] for r in regions], array_format=rr.Box2DFormat.XYWH,
                colors=[(255, 80, 0)], labels=[r["why"] for r in regions]))
        else:
            self.rec.log("strands/wires/regions", rr.Clear(recursive=False))
        rows = "\n".join(f"| {i} | {int(b.length_px)} | {b.width_px:.1f} | {b.tube_contrast:.1f} | {b.probability:.2f} | "
                         f"{b.why} |" for i, b in enumerate(dropped[:200]))
        text = (f"### wire mask judged as wires\n\nkept {kept_fraction:.0%} of what stands out from the background; "
                f"{blob_fraction:.0%} of it dropped as blobs or regions wider than a wire; "
                f"{len(kept)} branches kept, {len(dropped)} dropped, {len(regions)} regions dropped.\n\n"
                + "".join(f"**warning**: {w_}\n\n" for w_ in warnings)
                + "| dropped | length px | width px | tube contrast | P(wire) | why |\n|---|---|---|---|---|---|\n" + rows)
        self.rec.log("strands/wires/summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    def on_skeleton(self, skeleton, junctions, endpoints, width, bridges=()):
        self._at_image_start()
        if bridges:
            self.rec.log("strands/skeleton/bridges", rr.LineStrips2D(
                [[[x0 + 0.5, y0 + 0.5], [x1 + 0.5, y1 + 0.5]] for x0, y0, x1, y1 in bridges],
                colors=[(255, 0, 255)], radii=rr.Radius.ui_points(2.0), labels=["gap bridged"] * len(bridges)))
        else:
            self.rec.log("strands/skeleton/bridges", rr.Clear(recursive=False))
        self.rec.log("strands/skeleton", _binary_png(skeleton))
        self.rec.log("strands/skeleton/junction_pixels", rr.Points2D(np.asarray(junctions, np.float32) + 0.5,
                                                                     colors=[(255, 60, 60)],
                                                                     radii=rr.Radius.ui_points(1.5)))
        self.rec.log("strands/skeleton/ends", rr.Points2D(np.asarray(endpoints, np.float32) + 0.5,
                                                          colors=[(120, 255, 120)], radii=rr.Radius.ui_points(3.0)))
        self.rec.log("strands/skeleton/width", rr.TextDocument(f"median tube width {width:.1f} px"))

    def on_junctions(self, clusters, degrees, candidates, rejected):
        self._at_image_start()
        self.rec.log("strands/junctions/clusters", rr.Points2D(
            np.asarray(clusters, np.float32).reshape(-1, 2) + 0.5, colors=[(255, 60, 60)],
            radii=rr.Radius.ui_points(4.0), labels=[f"{d} branches" for d in degrees],
            show_labels=False))  # one per junction would cover the picture; hover or select to read
        if candidates:
            self.rec.log("strands/junctions/candidates", rr.Points2D(
                [[c.x + 0.5, c.y + 0.5] for c in candidates], colors=[style.CROSSHAIR], radii=rr.Radius.ui_points(5.0),
                labels=[f"#{i}: {c.angle_deg:.0f} deg" for i, c in enumerate(candidates)],
                show_labels=False))  # the tangle's label sits on the same spot; hover or select to read
            strips, colors = [], []
            for c in candidates:
                for k, s in enumerate(c.strands):
                    for ai in s.arms:
                        strips.append(c.arms[ai].points.astype(np.float32) + 0.5)
                        colors.append(self._STRAND_COLORS[k])
            self.rec.log("strands/junctions/arms", rr.LineStrips2D(strips, colors=colors,
                                                                    radii=rr.Radius.ui_points(2.0)))
        else:
            self.rec.log("strands/junctions/candidates", rr.Clear(recursive=False))
            self.rec.log("strands/junctions/arms", rr.Clear(recursive=False))
        if rejected:
            self.rec.log("strands/junctions/rejected", rr.Points2D(
                [[r["x"] + 0.5, r["y"] + 0.5] for r in rejected], colors=[(200, 0, 255)],
                radii=rr.Radius.ui_points(5.0), labels=[r["why"] for r in rejected]))
        else:
            self.rec.log("strands/junctions/rejected", rr.Clear(recursive=False))

    def on_cues(self, index, candidate, cues, features, probability, over, crossing_features=None,
                crossing_confidence=None, kept=True):
        from detector.strands.combine import WEIGHTS

        self.step += 1
        self._at()
        self.rec.set_time("crossing", sequence=index)
        base = "strands/cues"
        self.rec.log(base, rr.Clear(recursive=True))
        c = candidate
        axes = []
        for k, s in enumerate(c.strands):
            reach = 2.5 * (c.strands[1 - k].radius + s.radius) + 10.0
            axes.append(s.point(np.linspace(c.u[k] - reach, c.u[k] + reach, 40)).astype(np.float32) + 0.5)
        names = [f"A{' (on top)' if over == 0 else ''}", f"B{' (on top)' if over == 1 else ''}"]
        self.rec.log(f"{base}/axes", rr.LineStrips2D(axes, colors=list(self._STRAND_COLORS), labels=names,
                                                     radii=[rr.Radius.ui_points(3.0 if over == k else 1.0)
                                                            for k in (0, 1)]))
        core = cues.get("core_shading")
        if core is not None and "points" in core.detail:
            self.rec.log(f"{base}/core", rr.Points2D(np.asarray(core.detail["points"], np.float32) + 0.5,
                                                     colors=[(255, 255, 255, 90)], radii=rr.Radius.ui_points(1.0)))
        rows, z = [], 0.0
        for name, cue in cues.items():
            f = features.get(name, 0.0)
            w = WEIGHTS.get(name, 0.0)
            z += w * f
            rows.append(f"| {name} | {cue.score:+.3f} | {f:+.3f} | {w:.2f} | {w * f:+.2f} |")
            self.rec.log(f"plots/strands/{name}", rr.Scalars(f))
        self.rec.log("plots/strands/probability_a_on_top", rr.Scalars(probability))
        if crossing_confidence is not None:
            self.rec.log("plots/strands/crossing_confidence", rr.Scalars(crossing_confidence))
        top = "A" if over == 0 else "B"
        head = (f"### crossing #{index} at ({c.x:.1f}, {c.y:.1f}), {c.angle_deg:.0f} deg\n\n"
                f"P(A on top) = {probability:.3f}: strand **{top}** on top "
                f"(confidence {max(probability, 1 - probability):.3f}). Score > 0 favours A.\n\n"
                "| cue | score | clipped | weight | weight x clipped |\n|---|---|---|---|---|\n")
        tail = ""
        if crossing_confidence is not None:
            tail = (f"\n\n**crossing confidence** P(real crossing) = {crossing_confidence:.3f}"
                    f"{'' if kept else ': below min_crossing_confidence, not reported'}\n\n"
                    "| measurement | value |\n|---|---|\n"
                    + "\n".join(f"| {k} | {v:.3f} |" for k, v in (crossing_features or {}).items()))
        self.rec.log(f"{base}/summary", rr.TextDocument(head + "\n".join(rows) + f"\n\nsum: {z:+.2f}" + tail,
                                                        media_type=rr.MediaType.MARKDOWN))
        self.rec.log("decisions", rr.TextLog(
            f"strands #{index} ({c.x:.1f}, {c.y:.1f}): {top} on top, P(A)={probability:.3f}; "
            + ", ".join(f"{k} {v:+.2f}" for k, v in features.items()), level="INFO"))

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
