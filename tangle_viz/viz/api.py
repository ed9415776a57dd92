"""Log a detection into a Rerun recording of your own (`tangle_viz.log_detection`).

    import rerun as rr
    from detector import detect
    from detector.trace import Recorder
    import tangle_viz

    trace = Recorder()                                  # keeps every intermediate result
    result = detect(image, trace=trace)
    rec = rr.RecordingStream("my-app")                  # or rr.init(...); rr.get_global_data_recording()
    tangle_viz.log_detection(rec, image, trace)         # every step, with the method's layout
    tangle_viz.log_detection(rec, image, result)        # or only the input and the tangles
    rec.save("mine.rrd")  /  rec.spawn()  /  rec.notebook_show()   # pip install 'tangle-viz[notebook]'

The entities and timelines are those of `tangle-viz detect --save` (docs/debugger.md).
"""

from __future__ import annotations

import rerun as rr

from detector import Result
from detector.common.convert import as_bgr8
from detector.trace import Recorder
from tangle_viz.viz.blueprint import blueprint_for
from tangle_viz.viz.log import log_static_styling
from tangle_viz.viz.stream import logger_for


def _method_of(events) -> str:
    """The method a trace came from, by its events (strands: strand_mask; paper: pass_begin)."""
    names = {e for e, _ in events}
    return "strands" if "strand_mask" in names or "skeleton" in names else "paper"


def log_detection(
    rec: rr.RecordingStream,
    image,
    result_or_trace: Result | Recorder,
    *,
    name: str = "image",
    method: str | None = None,
    params=None,
    image_index: int = 0,
    first_step: int = 0,
    prefix: str = "",
    blueprint: bool | None = None,
    channel_order: str = "bgr",
) -> int:
    """Log one detection into `rec` and return the next free `step` (pass it as `first_step`,
    with `image_index` + 1, to log the next image into the same recording).

    `result_or_trace`: a `detector.Result` logs the input and the tangles (and the parameters
    it carries); a `detector.trace.Recorder` the detector filled (`detect(image, trace=recorder)`)
    replays every intermediate result, as `tangle-viz detect --save` records it. `image` is the
    array given to `detect` (BGR, as OpenCV reads it; RGB with `channel_order="rgb"`). `prefix` puts every entity under
    `prefix/`, beside your own. `blueprint` (default: when there is no prefix) sends the
    method's layout to the viewer; its views expect the entities at the root.
    """
    if prefix and blueprint:
        raise ValueError("blueprint=True lays out entities at the root: with a prefix, pass blueprint=False")
    if isinstance(result_or_trace, Recorder):
        events = list(result_or_trace.events)
        method = method or _method_of(events)
        result = None
    elif isinstance(result_or_trace, Result):
        events, result = None, result_or_trace
        method = method or result.method
        params = params if params is not None else result.params
    else:
        raise TypeError(
            "result_or_trace must be a detector.Result or a detector.trace.Recorder, "
            f"got {type(result_or_trace).__name__}"
        )
    if blueprint is None:
        blueprint = not prefix
    if blueprint:
        rec.send_blueprint(blueprint_for(method), make_active=True, make_default=True)
    log_static_styling(rec, prefix)
    if channel_order not in ("bgr", "rgb"):
        raise ValueError(f"channel_order must be 'bgr' or 'rgb', got {channel_order!r}")
    if image is not None:
        if channel_order == "rgb" and getattr(image, "ndim", 0) == 3:
            image = image[..., [2, 1, 0, 3][: image.shape[2]]]
        image = as_bgr8(image, 1e4)
    trace = logger_for(method)(rec, image_index, first_step, name, prefix=prefix)
    if params is not None:
        trace.log_params(params, method)
    if events is not None:
        if image is not None and not any(e == "input" for e, _ in events):
            trace("input", image=image)
        for event, data in events:
            trace(event, **data)
        trace.flush()
    else:
        if image is not None:
            trace("input", image=image)
        trace("tangles", tangles=tuple(result.tangles))
    return trace.step + 1
