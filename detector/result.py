"""What the detector returns: one `Tangle` per crossing, inside a `Result`.

`Result.to_dict(image=...)` is the JSON line `tangle-viz detect` prints (README: What the output
means), `Result.to_json(image=...)` the same as text: the command line builds its output with them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

# how the JSON lines are spaced: {"x": 1, "y": 2}
JSON_SEPARATORS = (", ", ": ")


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
        """This tangle as an object of the JSON line's "tangles" list (rounded, "pass" for pass_name)."""
        d = asdict(self)
        d["pass"] = d.pop("pass_name")
        d["passes"] = list(self.passes)
        for k in ("x", "y", "over_angle_deg", "under_angle_deg"):
            d[k] = round(float(d[k]), 2)
        for k in ("over_angle_deg", "under_angle_deg"):  # in [0, 180): 179.999 rounds to 180.0, which is 0
            d[k] = d[k] % 180.0
        d["confidence"] = round(float(d["confidence"]), 4)
        if d["crossing_confidence"] is not None:
            d["crossing_confidence"] = round(float(d["crossing_confidence"]), 4)
        return d


@dataclass(frozen=True)
class Result:
    """The tangles of one image. `params` and `elapsed_ms` are filled in by `detector.detect`
    (the parameters used, and the detection time including any trace's logging)."""

    width: int
    height: int
    method: str
    tangles: tuple[Tangle, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    params: Any = field(default=None, compare=False)  # detector.Params
    elapsed_ms: float | None = field(default=None, compare=False)
    strands: tuple = ()  # `detector.strands.tracing.Strand`: every wire followed through its crossings
    groups: tuple = ()  # `detector.strands.knots.Group`: connected strands, their knot diagram and plan

    def to_dict(self, image: str | None = None) -> dict:
        """The JSON line of `tangle-viz detect` as a dict, in its order: image (when given), width,
        height, method, params, elapsed_ms, tangles, and warnings when there are any."""
        d: dict[str, Any] = {} if image is None else {"image": str(image)}
        d.update(width=int(self.width), height=int(self.height), method=self.method)
        if self.params is not None:
            d["params"] = self.params.to_dict()
        if self.elapsed_ms is not None:
            d["elapsed_ms"] = round(float(self.elapsed_ms), 2)
        d["tangles"] = [t.to_json() for t in self.tangles]
        d["strands"] = [s.to_json() for s in self.strands]
        d["groups"] = [g.to_json() for g in self.groups]
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d

    def to_json(self, image: str | None = None) -> str:
        """`to_dict` as one line of JSON, exactly as `tangle-viz detect` prints it."""
        return json.dumps(self.to_dict(image), separators=JSON_SEPARATORS)
