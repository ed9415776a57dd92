"""The `strands` method (the default): crossings from the wires' skeleton, over/under from cues.

The stages, one module each: `mask` (the wire mask), `skeleton` (thinning, graph, spurs, gaps),
`junctions` (crossing candidates, arms paired into strands), `cues` (six over/under cues),
`combine` (their logistic combination); `method` runs them in order.
"""

from detector.strands.method import NAME, STAGES, detect

__all__ = ["NAME", "STAGES", "detect"]
