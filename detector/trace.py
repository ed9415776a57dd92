"""The trace interface: how the detector reports what it computes.

A trace is any callable `trace(event, **data)`. The detector calls it only when one is given
(`if trace is not None`), and builds the data of per-window events only then, so running with
no trace costs nothing. `detector` never imports rerun: `tangle_viz.viz.stream` turns these
events into Rerun entities.

Events, in the order they are emitted (arrays are numpy; points are (x, y) in image px):

- `input`      image (BGR uint8)
- `color`      filtered (BGR, non-matching pixels black), mask (bool HxW)
- `blur`       image (uint8 gray, blurred)
- `pass_begin` pass_index, direction, mask (3x3 int kernel)
- `edges`      pass_index, direction, edge_map (uint8), threshold (float), binary (bool)
- `window`     pass_index, direction, window_index, box (x0, y0, x1, y1), n_patches
               (emitted for every window position, also empty ones)
- `patches`    pass_index, window_index, patches: list of `Patch` (see `detector.paper.fit`)
- `crossing`   pass_index, window_index, decision: `Decision` (see `detector.paper.decide`)
- `tangles`    tangles: tuple of `Tangle` (final, after merging)

Method `strands` (`detector.strands.method`) emits `input`, then these, then `tangles`:

- `working_size` width, height (px): emitted where the image's shorter side is under
                `strands.method.WORKING_MIN_PX`; the events up to `strands` are then of the image
                enlarged to this size, and `strands` and `tangles` in the image's own pixels

- `strand_mask` mask (bool HxW, the wire pixels), score (uint8 HxW colour difference to the
                estimated background, which Otsu's threshold split; None with an external mask),
                threshold (float, nan with an external mask), source ("otsu", "net": the wire
                network's mask, where Otsu's did not look like wires, "color": Otsu's pixels of
                the `--color` colours, or "mask"), probability (float32 HxW P(wire) from the
                wire network, or None), agreement (the share of Otsu's mask near the network's
                wires, or None), added (bool HxW: the network's wires joined to Otsu's mask, or
                None), separability (how cleanly Otsu's threshold splits the score: between-class
                over total variance, or None with an external mask), shadow (bool HxW: Otsu's
                pixels dropped as a wire's shadow where the network was asked, or None)
- `skeleton`    skeleton (bool HxW, after spur pruning), junctions ((J, 2) int: pixels with 3+
                skeleton neighbours), endpoints ((E, 2) float: free line ends), width (px, the
                median tube width), bridges (list of (x0, y0, x1, y1): gaps in the mask that
                were closed, a free end joined to the wire it faces)
- `junctions`   clusters ((C, 2) float: junction cluster centres), degrees (branches at each),
                candidates (list of `Candidate`, see `detector.strands.junctions`: the crossing,
                its four arms and the two fitted strand axes), rejected (list of dicts x, y,
                clusters, why: junctions that looked like a crossing but were not taken), bands
                (`detector.strands.bands.SharedBand`), tees (`detector.strands.tees.Tee`);
                emitted once the candidates' crossing_confidence is known (a T-junction beside
                candidates that are all rejected is judged then: `tees.beside_rejected`)
- `cues`        one per candidate: index, candidate (`Candidate`), cues (dict cue name ->
                `CueResult`, see `detector.strands.cues`: score > 0 says strand A on top, and
                the samples it looked at), features (dict cue name -> clipped score), probability
                (P(strand A on top) from `detector.strands.combine`), over (0: A, 1: B on top),
                crossing_features, crossing_confidence, kept (at least `min_crossing_confidence`),
                tangle (the index of the tangle it became in the result, or None: below
                `min_crossing_confidence`, a printed line through it, or one crossing with a
                tangle of higher crossing_confidence within half a tube width), line (True: kept,
                but a strand through it is a printed line, `strands.tracing.printed_lines`);
                emitted once all are decided and the strands traced
- `strands`     strands (tuple of `detector.strands.tracing.Strand`), groups (tuple of
                `detector.strands.knots.Group`: Gauss codes, the Reidemeister moves, verdict, plan),
                tangles (labelled with over_strand / under_strand), gaps (list of (x0, y0, x1, y1):
                strand ends joined across a gap), dropped (tuple of `Strand`, id -1: traced, crossing
                nothing, below `strands_min_strand_confidence`, not reported), lines (list of dicts
                x, y, wire_confidence, width_ratio: tangles not reported, a strand through them a
                printed line: thinner than `tracing.THIN_WIDTHS` tube widths and below
                `strands_thin_strand_confidence`; the strands traced again without them). Emitted before
                `tangles` by `strands`; not by `paper` (its tangles are attached to the strands'
                tracing after its trace ends)
"""

from __future__ import annotations

from typing import Any, Protocol


class Trace(Protocol):
    def __call__(self, event: str, **data: Any) -> None: ...


class Recorder:
    """A trace that keeps every event in a list; handy in tests and notebooks."""

    def __init__(self) -> None:
        self.events: list[tuple[str, dict[str, Any]]] = []

    def __call__(self, event: str, **data: Any) -> None:
        self.events.append((event, data))

    def of(self, event: str) -> list[dict[str, Any]]:
        return [d for e, d in self.events if e == event]
