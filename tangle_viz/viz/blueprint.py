"""The default layout every recording opens with, built in one place: the detector's (per
method), `compare`'s, `eval --record`'s, `eval --review`'s and `sweep`'s."""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from detector.common.compass import DIRECTIONS


def side_panels(timeline: str = "step") -> tuple:
    """Time panel, blueprint and selection panels collapsed: the views get the room, and the
    time bar still scrubs `timeline`."""
    return (
        rrb.TimePanel(state="collapsed", timeline=timeline),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def overlay_view(prefix: str = "", name: str = "current window over the input", extra=()) -> rrb.Spatial2DView:
    p = f"{prefix}/" if prefix else ""
    return rrb.Spatial2DView(
        name=name,
        origin="/",
        contents=[f"/{p}input/image", f"/{p}passes/*/window/**", f"/{p}tangles/**", "/truth/**", *extra],
    )


def detector_blueprint() -> rrb.Blueprint:
    """Left: the window scanning the input, with contours, curves and crosshair; the final
    tangles. Right: the eight edge maps and binary images at a glance. Bottom: the decision
    log and the confidence of every decision, one colour per pass."""
    edges = rrb.Grid(
        *[
            rrb.Spatial2DView(
                name=f"{d} edges", origin=f"/passes/{d}", contents=[f"/passes/{d}/edges", f"/passes/{d}/window/**"]
            )
            for d in DIRECTIONS
        ],
        grid_columns=4,
        name="edge maps",
    )
    binaries = rrb.Grid(
        *[
            rrb.Spatial2DView(
                name=f"{d} binary", origin=f"/passes/{d}", contents=[f"/passes/{d}/binary", f"/passes/{d}/window/**"]
            )
            for d in DIRECTIONS
        ],
        grid_columns=4,
        name="Otsu binary",
    )
    inputs = rrb.Tabs(
        rrb.Spatial2DView(name="filtered colour", origin="/input", contents=["/input/filtered"]),
        rrb.Spatial2DView(name="wire mask", origin="/input", contents=["/input/image", "/input/mask"]),
        rrb.Spatial2DView(name="blurred", origin="/input", contents=["/input/blurred"]),
        rrb.TextDocumentView(name="parameters", origin="/params"),
        name="input stages",
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Vertical(overlay_view(), inputs, row_shares=[3, 1]),
                rrb.Vertical(edges, binaries),
                column_shares=[1, 1],
            ),
            rrb.Horizontal(
                rrb.TextLogView(name="decisions", origin="/decisions"),
                rrb.TimeSeriesView(name="confidence per decision", origin="/plots/confidence"),
                rrb.TimeSeriesView(name="Otsu threshold per pass", origin="/plots/threshold"),
                column_shares=[2, 1, 1],
            ),
            row_shares=[4, 1],
        ),
        *side_panels(),
    )


def strands_blueprint() -> rrb.Blueprint:
    """The `strands` method: the skeleton, its junctions and the crossing candidates over the
    input with the final tangles; the wire mask; the cues each crossing was decided by."""
    overlay = rrb.Spatial2DView(
        name="skeleton, crossings and tangles over the input",
        origin="/",
        contents=[
            "/input/image",
            "/strands/skeleton/**",
            "/strands/junctions/**",
            "/tangles/**",
            "/knots/lines",  # the tangles left out for a printed line through them
            "/truth/**",
        ],  # the traced strands and the plan have a tab of their own: here they would hide the input
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            overlay,
            rrb.Vertical(
                rrb.Tabs(
                    rrb.TextDocumentView(name="knot diagram", origin="/knots/summary"),
                    rrb.Spatial2DView(name="wire mask", origin="/", contents=["/strands/mask"]),
                    rrb.Spatial2DView(
                        name="wires: kept and dropped",
                        origin="/",
                        contents=[
                            "/input/image",
                            "/strands/wires/dropped",
                            "/strands/wires/kept",
                            "/strands/wires/regions",
                        ],
                    ),
                    rrb.Spatial2DView(
                        name="wires: P(wire)",
                        origin="/",
                        contents=["/strands/wires/probability", "/strands/wires/dropped"],
                    ),
                    rrb.Spatial2DView(
                        name="wires: tube contrast", origin="/", contents=["/strands/wires/tube_contrast"]
                    ),
                    rrb.TextDocumentView(name="wires: why dropped", origin="/strands/wires/summary"),
                    rrb.Spatial2DView(name="colour difference", origin="/", contents=["/strands/score"]),
                    rrb.Spatial2DView(
                        name="wire network",
                        origin="/",
                        contents=["/strands/net_probability", "/strands/net_added", "/strands/net_shadow"],
                    ),
                    rrb.Spatial2DView(name="skeleton", origin="/", contents=["/strands/skeleton"]),
                    rrb.Spatial2DView(
                        name="strands, crossings and plan",
                        origin="/",
                        contents=["/input/image", "/knots/**", "-/knots/reduction/**"],
                    ),
                    rrb.Spatial2DView(
                        name="reduction (timeline: reduction)",
                        origin="/",
                        contents=["/input/image", "/knots/strands", "/knots/reduction/**"],
                    ),
                    rrb.TextDocumentView(name="reduction step", origin="/knots/reduction/step"),
                    rrb.TextDocumentView(name="parameters", origin="/params"),
                ),
                rrb.TextDocumentView(name="cues per crossing", origin="/strands/cues"),
                rrb.TimeSeriesView(name="cue scores and P(A on top)", origin="/plots/strands"),
                row_shares=[2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        *side_panels(),
    )


def blueprint_for(method: str | None) -> rrb.Blueprint:
    """The default layout of a recording of `method` (None: the default method)."""
    import detector

    return strands_blueprint() if (method or detector.DEFAULT_METHOD) == "strands" else detector_blueprint()


def compare_blueprint(name_a: str = "a", name_b: str = "b") -> rrb.Blueprint:
    """Two runs of one image side by side (`tangle-viz compare`): run a's overlay left, run b's
    right, both on the same `step` timeline, with the tangles only one of them found
    (`a/only`, `b/only`) ringed; below, the summary of differences and both confidence plots."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                overlay_view("a", name=f"a: {name_a}", extra=["/a/only/**"]),
                overlay_view("b", name=f"b: {name_b}", extra=["/b/only/**"]),
            ),
            rrb.Horizontal(
                rrb.Tabs(
                    rrb.TextDocumentView(name="differences", origin="/compare"),
                    rrb.TextDocumentView(name="a parameters", origin="/a/params"),
                    rrb.TextDocumentView(name="b parameters", origin="/b/params"),
                ),
                rrb.TimeSeriesView(name="a: confidence per decision", origin="/a/plots/confidence"),
                rrb.TimeSeriesView(name="b: confidence per decision", origin="/b/plots/confidence"),
                column_shares=[2, 1, 1],
            ),
            row_shares=[3, 1],
        ),
        *side_panels(),
    )


def review_blueprint() -> rrb.Blueprint:
    """`eval --review`: truth and result side by side over the input; the detector's own layout
    in a second tab."""
    side_by_side = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="ground truth", origin="/", contents=["/input/image", "/truth/**", "/review/**"]),
            rrb.Spatial2DView(
                name="detector result", origin="/", contents=["/input/image", "/tangles/**", "/review/**"]
            ),
        ),
        rrb.Horizontal(
            rrb.TextDocumentView(name="what went wrong", origin="/review/summary"),
            rrb.TextLogView(name="decisions", origin="/decisions"),
        ),
        row_shares=[3, 1],
        name="truth vs result",
    )
    return rrb.Blueprint(
        rrb.Tabs(side_by_side, detector_blueprint().root_container),
        rrb.TimePanel(state="expanded", timeline="step"),
        collapse_panels=False,
    )


def metrics_blueprint() -> rrb.Blueprint:
    """`tangle-viz eval --record`: the metrics per image on the `image` timeline above; the
    totals, accuracy per confidence bin and the log of images below."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(name="rates per image", origin="/metrics/image/rates"),
                rrb.TimeSeriesView(name="counts per image", origin="/metrics/image/counts"),
                rrb.TimeSeriesView(name="time per image (ms)", origin="/metrics/image/time_ms"),
            ),
            rrb.Horizontal(
                rrb.TextDocumentView(name="totals", origin="/metrics/totals"),
                rrb.BarChartView(
                    name="fraction right per confidence bin (equal counts)", origin="/metrics/confidence/right"
                ),
                rrb.BarChartView(name="tangles per confidence bin (0.1 wide)", origin="/metrics/confidence/count"),
                rrb.TextLogView(name="images", origin="/metrics/log"),
            ),
        ),
        rrb.TimePanel(state="expanded", timeline="image"),
        collapse_panels=False,
    )


def sweep_blueprint(axes, n_trials: int) -> rrb.Blueprint:
    """Top: the metrics per trial (rates on a fixed 0..1 axis, so plots compare at a glance).
    Bottom: the value of each swept key per trial, the table of trials best first, the log.
    Every plot spans all planned trials with a trial's margin, so none sits on the edge.
    `axes`: the swept keys (`tangle_viz.evaluation.sweep.Axis`)."""
    trials = rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rr.TimeRangeBoundary.absolute(seq=-1), end=rr.TimeRangeBoundary.absolute(seq=n_trials)
        )
    )

    unit = rrb.ScalarAxis(range=(0.0, 1.04), zoom_lock=False)  # a little headroom: 100 % stays visible
    # legends where the points rarely are: detection rates of the paper's method sit low, the
    # over/under and per-window accuracies high
    low_legend, high_legend = rrb.PlotLegend(rrb.Corner2D.LeftBottom), rrb.PlotLegend(rrb.Corner2D.LeftTop)
    settings = [
        rrb.TimeSeriesView(
            name=f"{a.key} per trial",
            origin=f"/sweep/setting/{a.key}",
            axis_x=trials,
            plot_legend=rrb.PlotLegend(visible=False),
        )
        for a in axes
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="detection: F1, precision, recall",
                    origin="/sweep/detection",
                    axis_x=trials,
                    axis_y=unit,
                    plot_legend=high_legend,
                ),
                rrb.TimeSeriesView(
                    name="strand on top: over/under accuracy",
                    origin="/sweep/over_under",
                    axis_x=trials,
                    axis_y=unit,
                    plot_legend=low_legend,
                ),
                rrb.TimeSeriesView(
                    name="time per image (ms)",
                    origin="/sweep/time",
                    axis_x=trials,
                    plot_legend=rrb.PlotLegend(visible=False),
                ),
            ),
            rrb.Horizontal(
                rrb.Vertical(*settings, name="swept values"),
                rrb.Tabs(
                    rrb.TextDocumentView(name="trials, best first", origin="/sweep/table"),
                    rrb.TextDocumentView(name="parameters", origin="/sweep/params"),
                ),
                rrb.TextLogView(name="trials", origin="/sweep/log"),
                column_shares=[1, 2, 1],
            ),
            row_shares=[3, 2],
        ),
        *side_panels("trial"),
    )
