"""Colours and class ids shared by every recording (logged once, as static data)."""

from __future__ import annotations

import rerun as rr

from detector.common.compass import DIRECTIONS
from tangle_viz.palette import CROSSHAIR, OVER, TRUTH, UNDER  # noqa: F401  (the shared colours)

# one hue per compass pass, 45 degrees apart like the masks
PASS_COLORS = {
    d: tuple(int(c) for c in rgb)
    for d, rgb in zip(
        DIRECTIONS,
        [
            (230, 25, 75),
            (245, 130, 48),
            (255, 225, 25),
            (60, 180, 75),
            (70, 240, 240),
            (0, 130, 200),
            (145, 30, 180),
            (240, 50, 230),
        ],
    )
}

# patches in a window: ids 1.. get distinct colours; id 0 is the background
_PATCH_COLORS = [
    (255, 99, 71),
    (30, 144, 255),
    (50, 205, 50),
    (255, 215, 0),
    (238, 130, 238),
    (0, 206, 209),
    (255, 140, 0),
    (173, 255, 47),
    (220, 20, 60),
    (135, 206, 250),
]

ANNOTATIONS = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))] + [
    rr.AnnotationInfo(id=i + 1, label=f"patch {i + 1}", color=c) for i, c in enumerate(_PATCH_COLORS)
]

# traced strands, by id (cycled)
STRAND_COLORS = [
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
]
REMOVED = (255, 40, 40)  # crossings a Reidemeister move removed
PLAN = (255, 255, 255)  # the plan's arrows
DROPPED = (0, 0, 0)  # traced strands not reported: on what stood out from the floor, mostly light
LINE_TANGLE = (150, 150, 150)  # tangles not reported for a printed line through them
