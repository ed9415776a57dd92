"""`tangle-viz eval --record`: an evaluation report (`tangle_viz.evaluation.evaluate`) as a
Rerun recording: the metrics of every image on the `image` timeline, the totals as text, the
accuracy against confidence as bar charts and as scalars on a `confidence_pct` timeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from tangle_viz.evaluation.evaluate import totals_markdown
from tangle_viz.viz.blueprint import metrics_blueprint
from tangle_viz.viz.stream import Stream


def write_metrics_recording(path, report: dict, dataset: str = "") -> None:
    """Metrics of every image on the `image` timeline, the totals as text and bar charts."""
    with Stream(Path(path), blueprint=metrics_blueprint()) as stream:
        rec = stream.rec
        for name in ("precision", "recall", "f1", "over_under"):
            rec.log(f"metrics/image/rates/{name}", rr.SeriesPoints(names=[name], marker_sizes=[3.0]), static=True)
        for name in ("tp", "fp", "fn", "wrong_top"):
            rec.log(f"metrics/image/counts/{name}", rr.SeriesLines(names=[name]), static=True)
        for row in report["rows"]:
            rec.set_time("image", sequence=row["index"])
            if "error" in row:
                rec.log("metrics/log", rr.TextLog(row["error"], level="ERROR"))
                continue
            ou = row["top_correct"] / row["top_known"] if row["top_known"] else None
            for name, v in (
                ("precision", row["precision"]),
                ("recall", row["recall"]),
                ("f1", row["f1"]),
                ("over_under", ou),
            ):
                if v is not None:
                    rec.log(f"metrics/image/rates/{name}", rr.Scalars(v))
            for name in ("tp", "fp", "fn", "wrong_top"):
                rec.log(f"metrics/image/counts/{name}", rr.Scalars(row[name]))
            rec.log("metrics/image/time_ms", rr.Scalars(row["time_ms"]))
            if row["position_error_px"] is not None:
                rec.log("metrics/image/position_error_px", rr.Scalars(row["position_error_px"]))
            level = "WARN" if row["errors"] else "INFO"
            rec.log(
                "metrics/log",
                rr.TextLog(
                    f"{row['image']}: {row['tp']} hit, {row['fn']} missed, {row['fp']} false, "
                    f"{row['wrong_top']} wrong top, {row['time_ms']:.0f} ms",
                    level=level,
                ),
            )
        rec.reset_time()
        rec.log(
            "metrics/totals",
            rr.TextDocument(totals_markdown(report, dataset), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        conf = report["totals"]["confidence"]

        def bars(rows, key):
            rows = [b for b in rows if b["n"]]
            centres = np.array([(b["lo"] + b["hi"]) / 2 for b in rows], float)
            widths = np.maximum(np.array([b["hi"] - b["lo"] for b in rows], float) * 0.9, 0.002)
            return rr.BarChart(np.array([float(b[key]) for b in rows], float), abscissa=centres, widths=widths)

        # equal-count bins: the confidences crowd near 1, where fixed bins would hold almost all
        if any(b["n"] for b in conf["quantile_bins"]):
            rec.log("metrics/confidence/right", bars(conf["quantile_bins"], "right"), static=True)
            rec.log("metrics/confidence/count", bars(conf["bins"], "n"), static=True)
        # the fraction right per fixed bin as scalars on a `confidence_pct` timeline (bin centre, %)
        for b in conf["bins"]:
            if b["n"]:
                c = (b["lo"] + b["hi"]) / 2
                rec.set_time("confidence_pct", sequence=int(round(100 * c)))
                rec.log("metrics/confidence/right_series", rr.Scalars(b["right"]))
                rec.log("metrics/confidence/ideal", rr.Scalars(float(c)))
