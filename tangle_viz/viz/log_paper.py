"""The `paper` method's trace (`detector.paper.method`) as Rerun entities: the input stages,
then per compass pass its edge map, Otsu binary and every window with its patches, curves and
decision (under `passes/<direction>/`), the decisions' log and confidence plots."""

from __future__ import annotations

import cv2
import numpy as np
import rerun as rr

from detector.common.compass import DIRECTIONS
from tangle_viz.viz import style
from tangle_viz.viz.log import TraceLogger, binary_png, crosshair

# Per-window entities that a window with nothing to show clears, so scrubbing never shows
# the previous window's contours under the current box.
_WINDOW_PARTS = ("patches", "crossing")


class _PassRows:
    """What one pass logged per window, kept until the pass ends."""

    def __init__(self, pass_index: int, direction: str):
        self.pass_index, self.direction = pass_index, direction
        self.windows: list = []  # (step, window, box, n_patches)
        self.patches: list = []  # (step, window, patches)
        self.crossings: list = []  # (step, window, decision)


class PaperLogger(TraceLogger):
    """The events of `detector.paper.method` (see `detector.trace`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._pass = None  # the current pass's windows, sent together by _flush

    def on_color(self, filtered, mask):
        self._at_image_start()
        self.rec.log("input/filtered", rr.Image(filtered, color_model="BGR").compress(jpeg_quality=90))
        self.rec.log("input/mask", binary_png(mask))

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
        self.rec.log(f"{base}/binary", binary_png(binary))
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

    def flush(self) -> None:
        """Send what is kept of the current pass (done by the next pass and by `tangles`)."""
        self._flush()

    def _times(self, pass_index, steps, windows):
        n = len(steps)
        return [
            rr.TimeColumn("image", sequence=np.full(n, self.image_index)),
            rr.TimeColumn("step", sequence=np.asarray(steps, np.int64)),
            rr.TimeColumn("pass", sequence=np.full(n, pass_index)),
            rr.TimeColumn("window", sequence=np.asarray(windows, np.int64)),
        ]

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
        self.rec.send_columns(
            f"{base}/box",
            indexes=times,
            columns=rr.Boxes2D.columns(
                centers=(b[:, :2] + b[:, 2:]) / 2,
                half_sizes=(b[:, 2:] - b[:, :2]) / 2,
                colors=[style.PASS_COLORS[d]] * n,
                labels=[f"{d} #{w}: {k} patches" for w, k in zip(wins, counts)],
            ),
        )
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
        self.rec.send_columns(
            f"{base}/contours",
            indexes=times,
            columns=[
                *rr.LineStrips2D.columns(strips=contours, class_ids=ids).partition(per_row),
                *rr.LineStrips2D.columns(radii=[rr.Radius.ui_points(1.0)] * n_rows).partition(one_each),
            ],
        )
        self.rec.send_columns(
            f"{base}/midpoints",
            indexes=times,
            columns=[
                *rr.Points2D.columns(positions=np.vstack(mids), class_ids=np.concatenate(mid_ids)).partition(
                    mids_per_row
                ),
                *rr.Points2D.columns(radii=[rr.Radius.ui_points(2.0)] * n_rows).partition(one_each),
            ],
        )
        self.rec.send_columns(
            f"{base}/means",
            indexes=times,
            columns=[
                *rr.Points2D.columns(positions=np.array(means), class_ids=ids, labels=mean_labels).partition(per_row),
                *rr.Points2D.columns(radii=[rr.Radius.ui_points(5.0)] * n_rows).partition(one_each),
            ],
        )
        if curve_rows:
            times = self._times(pass_index, [steps[r] for r in curve_rows], [wins[r] for r in curve_rows])
            self.rec.send_columns(
                f"{base}/curves",
                indexes=times,
                columns=[
                    *rr.LineStrips2D.columns(strips=curves, class_ids=curve_ids, labels=curve_labels).partition(
                        curves_per_row
                    ),
                    *rr.LineStrips2D.columns(radii=[rr.Radius.ui_points(2.0)] * len(curve_rows)).partition(
                        [1] * len(curve_rows)
                    ),
                ],
            )

    def _log_crossing(self, pass_index, window_index, decision):
        self._at(pass_index, window_index)
        direction = DIRECTIONS[pass_index]
        base = f"passes/{direction}/window/crossing"
        d = decision
        self.rec.log(
            f"{base}/crosshair",
            rr.LineStrips2D(
                crosshair(d.x + 0.5, d.y + 0.5, 10.0),
                colors=[style.CROSSHAIR],
                radii=rr.Radius.ui_points(1.5),
                labels=[f"({d.x:.1f}, {d.y:.1f})", ""],
            ),
        )
        dist = ", ".join(f"d{i + 1}={v:.1f}" for i, v in enumerate(d.distances))
        text = (
            f"{direction} window {window_index}: tangle at ({d.x:.1f}, {d.y:.1f}); patch {d.over + 1} on top "
            f"(d_j {d.distances[d.over]:.1f} px of d_w {d.d_w:.1f}), under patch {d.under + 1}; "
            f"confidence {d.confidence:.3f}; {dist}"
        )
        self.rec.log(f"{base}/decision", rr.TextDocument(text))
        self.rec.log("decisions", rr.TextLog(text, level="INFO"))
        self.rec.log(f"plots/confidence/{direction}", rr.Scalars(d.confidence))
