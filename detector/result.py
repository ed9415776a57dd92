"""What the detector returns: one `Tangle` per crossing, inside a `Result`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class Tangle:
    """One crossing. Angles are strand directions at the crossing in image coordinates,
    degrees in [0, 180): 0 points along +x (right), 90 along +y (down)."""

    x: float  # px, column
    y: float  # px, row
    confidence: float  # 0..1; paper: (d_w - d_j) / d_w of the deciding window (Section VI); strands: P(right)
    over_angle_deg: float  # direction of the strand on top
    under_angle_deg: float  # direction of the strand below
    pass_name: str  # compass pass that decided it: N, NE, E, SE, S, SW, W, NW
    window: int  # raster index of the deciding window within that pass
    passes: tuple[str, ...] = ()  # every pass that saw this crossing
    votes: int = 1  # window decisions merged into this tangle
    crossing_confidence: float | None = None  # strands: P(this is a real crossing); paper: None
    over_strand: int | None = None  # id of the traced strand on top (`Result.strands`); None: not traced
    under_strand: int | None = None  # id of the strand below (equal to over_strand: a strand crossing itself)

    def to_json(self) -> dict:
        d = asdict(self)
        d["pass"] = d.pop("pass_name")
        d["passes"] = list(self.passes)
        for k in ("x", "y", "over_angle_deg", "under_angle_deg"):
            d[k] = round(float(d[k]), 2)
        d["confidence"] = round(float(d["confidence"]), 4)
        if d["crossing_confidence"] is not None:
            d["crossing_confidence"] = round(float(d["crossing_confidence"]), 4)
        return d


@dataclass(frozen=True)
class Result:
    width: int
    height: int
    method: str
    tangles: tuple[Tangle, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    strands: tuple = ()  # `detector.strands.tracing.Strand`: every wire followed through its crossings
    groups: tuple = ()  # `detector.strands.knots.Group`: connected strands, their knot diagram and plan
