"""`tangle-viz sweep`'s recording: one point per trial on the `trial` timeline (the metrics of
`tangle_viz.evaluation.sweep` as plots, the swept values, a log line per trial) and the table
of trials at the end."""

from __future__ import annotations

from pathlib import Path

import rerun as rr

from detector import Params
from tangle_viz.evaluation.sweep import Axis, params_markdown, summary_text
from tangle_viz.viz.blueprint import sweep_blueprint
from tangle_viz.viz.stream import Stream, StreamOwner

PLOTS = {  # entity under sweep/ -> (metric, series name, colour)
    "detection/f1": ("f1", "F1", (0, 200, 120)),
    "detection/precision": ("precision", "precision", (70, 140, 255)),
    "detection/recall": ("recall", "recall", (255, 170, 40)),
    "detection/f1_with_top": ("f1_with_top", "F1 with strand on top", (200, 80, 220)),
    "over_under/accuracy": ("over_under_accuracy", "over/under accuracy", (255, 90, 90)),
    "over_under/accuracy_per_window": ("accuracy_per_window", "eq. 6 accuracy per window", (150, 150, 150)),
    "time/ms_per_image": ("time_ms_per_image", "time per image (ms)", (60, 200, 230)),
}


class SweepRecording(StreamOwner):
    """One point per trial on the `trial` timeline; the table of trials at the end. A context
    manager, as `Stream`: the file is kept when the block ends, dropped when it raises."""

    def __init__(
        self, path: Path | None, connect: str | None, axes: list[Axis], n_trials: int, base: Params, method: str
    ):
        self.stream = Stream(path, connect, blueprint=sweep_blueprint(axes, n_trials), styling=False)
        rec = self.stream.rec
        for entity, (_, name, color) in PLOTS.items():
            rec.log(f"sweep/{entity}", rr.SeriesLines(names=[name], colors=[color], widths=[1.5]), static=True)
            rec.log(
                f"sweep/{entity}",
                rr.SeriesPoints(names=[name], colors=[color], markers="circle", marker_sizes=[4.0]),
                static=True,
            )
        for a in axes:
            rec.log(
                f"sweep/setting/{a.key}",
                rr.SeriesPoints(names=[a.key], markers="diamond", marker_sizes=[4.0]),
                static=True,
            )
        rec.log(
            "sweep/params",
            rr.TextDocument(params_markdown(axes, base, method), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )

    def log_trial(self, row: dict) -> None:
        rec = self.stream.rec
        rec.set_time("trial", sequence=row["trial"])
        m = row["metrics"]
        if m is None:
            rec.log(
                "sweep/log", rr.TextLog(f"trial {row['trial']}: {row['setting_text']}: {row['error']}", level="ERROR")
            )
            return
        for entity, (metric, _, _) in PLOTS.items():
            if m.get(metric) is not None:
                rec.log(f"sweep/{entity}", rr.Scalars(float(m[metric])))
        for key, value in row["setting"].items():
            if isinstance(value, (int, float)):
                rec.log(f"sweep/setting/{key}", rr.Scalars(float(value)))
        rec.log(
            "sweep/log", rr.TextLog(f"trial {row['trial']}: {row['setting_text']}: {summary_text(m)}", level="INFO")
        )

    def log_table(self, markdown: str) -> None:
        self.stream.rec.log("sweep/table", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)
