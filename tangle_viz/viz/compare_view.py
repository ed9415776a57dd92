"""`tangle-viz compare`'s recording: two runs of one image side by side, under `a/` and `b/`
(each the full tree of a `detect` recording), the tangles only one run found ringed under
`a/only` and `b/only`, and the summary of differences under `compare`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from tangle_viz.viz.blueprint import compare_blueprint
from tangle_viz.viz.log import TraceLogger, log_static_styling
from tangle_viz.viz.stream import Stream, StreamOwner, logger_for

ONLY_COLORS = {"a": (255, 120, 0), "b": (0, 220, 255)}  # bright orange / cyan rings
RING_RADIUS_PX = 22.0


def _ring(x: float, y: float, r: float, n: int = 40) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n + 1)
    return np.stack([x + r * np.cos(t), y + r * np.sin(t)], axis=1)


class CompareRecording(StreamOwner):
    """One recording of both runs; a context manager, as `Stream` (kept when the block ends,
    dropped when it raises)."""

    def __init__(self, save: Path | None, connect: str | None, names):
        self.stream = Stream(save, connect, blueprint=compare_blueprint(*names), styling=False)  # styled per run

    def trace(self, run: str, name: str, params, method: str) -> TraceLogger:
        """Run `run`'s trace (its entities under `run/`), with its styling and parameters."""
        log_static_styling(self.stream.rec, prefix=run)
        trace = logger_for(method)(self.stream.rec, 0, 0, name, prefix=run)
        trace.log_params(params, method)
        return trace

    def log_only(self, run: str, result, indices) -> None:
        """Ring the tangles only `run` found, at the image's first step so they always show."""
        rec = self.stream.rec
        rec.reset_time()
        rec.set_time("image", sequence=0)
        rec.set_time("step", sequence=0)
        if not indices:
            rec.log(f"{run}/only", rr.Clear(recursive=True))
            return
        ts = [result.tangles[i] for i in indices]
        rec.log(
            f"{run}/only/rings",
            rr.LineStrips2D(
                [_ring(t.x + 0.5, t.y + 0.5, RING_RADIUS_PX) for t in ts],
                colors=[ONLY_COLORS[run]],
                radii=rr.Radius.ui_points(3.0),
                labels=[f"only {run}: tangle {i + 1} ({t.confidence:.2f})" for i, t in zip(indices, ts)],
                show_labels=False,  # on hover: drawn, they covered the tangles' own labels
            ),
        )

    def log_summary(self, markdown: str) -> None:
        self.stream.rec.log("compare", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)
