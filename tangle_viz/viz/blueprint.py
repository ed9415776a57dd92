"""The default layout every recording opens with, built in one place."""

from __future__ import annotations

import rerun.blueprint as rrb

from detector.common.compass import DIRECTIONS


def side_panels(timeline: str = "step") -> tuple:
    """Time panel, blueprint and selection panels collapsed: the views get the room, and the
    time bar still scrubs `timeline`."""
    return (rrb.TimePanel(state="collapsed", timeline=timeline), rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"))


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
    edges = rrb.Grid(*[rrb.Spatial2DView(name=f"{d} edges", origin=f"/passes/{d}",
                                         contents=[f"/passes/{d}/edges", f"/passes/{d}/window/**"])
                       for d in DIRECTIONS], grid_columns=4, name="edge maps")
    binaries = rrb.Grid(*[rrb.Spatial2DView(name=f"{d} binary", origin=f"/passes/{d}",
                                            contents=[f"/passes/{d}/binary", f"/passes/{d}/window/**"])
                          for d in DIRECTIONS], grid_columns=4, name="Otsu binary")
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
    overlay = rrb.Spatial2DView(name="skeleton, crossings and tangles over the input", origin="/",
                                contents=["/input/image", "/strands/skeleton/**", "/strands/junctions/**",
                                          "/tangles/**", "/truth/**"])
    return rrb.Blueprint(
        rrb.Horizontal(
            overlay,
            rrb.Vertical(
                rrb.Tabs(
                    rrb.Spatial2DView(name="wire mask", origin="/", contents=["/strands/mask"]),
                    rrb.Spatial2DView(name="wires: kept and dropped", origin="/",
                                      contents=["/input/image", "/strands/wires/dropped", "/strands/wires/kept",
                                                "/strands/wires/regions"]),
                    rrb.Spatial2DView(name="wires: P(wire)", origin="/",
                                      contents=["/strands/wires/probability", "/strands/wires/dropped"]),
                    rrb.Spatial2DView(name="wires: tube contrast", origin="/",
                                      contents=["/strands/wires/tube_contrast"]),
                    rrb.TextDocumentView(name="wires: why dropped", origin="/strands/wires/summary"),
                    rrb.Spatial2DView(name="colour difference", origin="/", contents=["/strands/score"]),
                    rrb.Spatial2DView(name="skeleton", origin="/", contents=["/strands/skeleton"]),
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
