"""Section IV, Table 1: the eight Robinson compass masks and the edge maps they give.

The masks are built by rotating the N mask's outer ring of coefficients one place clockwise
per 45 degrees: N, NE, E, SE, S, SW, W, NW. (Table 1 prints the E mask's last row as
`1 1 -2`; the rotation gives `1 0 -1`, which is what is used here.)

Applied as a correlation (cv2.filter2D), mask X responds to edges whose *dark side faces X*:
N fires on horizontal edges that are dark above and bright below (the upper boundary of a
bright wire on a dark background), E on vertical edges dark on the right, NE on diagonal
edges dark towards the upper right, and so on. Opposite masks are negatives of each other,
so four correlations give all eight maps.
"""

from __future__ import annotations

import cv2
import numpy as np

DIRECTIONS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")

# Outer ring of a 3x3 mask, clockwise from the top-left corner.
_RING = ((0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0))
_N_MASK = np.array([[-1, -2, -1], [0, 0, 0], [1, 2, 1]], np.int32)

# Largest response of any mask on 8-bit input: the positive weights sum to 4.
MAX_RESPONSE = 4 * 255


def rotate45(mask: np.ndarray) -> np.ndarray:
    """Rotate a 3x3 mask by 45 degrees clockwise: each ring value moves one place on."""
    out = mask.copy()
    vals = [mask[p] for p in _RING]
    for i, p in enumerate(_RING):
        out[p] = vals[i - 1]
    return out


def robinson_masks() -> dict[str, np.ndarray]:
    """The eight masks of Table 1 keyed by direction, N first, each 45 degrees on."""
    masks, m = {}, _N_MASK
    for d in DIRECTIONS:
        masks[d] = m
        m = rotate45(m)
    return masks


MASKS = robinson_masks()


def edge_maps(gray: np.ndarray) -> dict[str, np.ndarray]:
    """Correlate `gray` with all eight masks; negative responses clip to 0, then scale to 0..255.

    Only N, NE, E and SE are computed: the map of the opposite mask is the clipped negative.
    On 8-bit input the response r is an integer (|r| <= MAX_RESPONSE = 1020, so the scale
    255 / 1020 is 1/4) and the map is floor(r / 4): computed in int16, with the floor as a
    rounding of r / 4 - 3/8 (r / 4 has quarters only, so this never rounds a half), the same
    values as `edge_map` and a third faster on large images (less memory to stream).
    """
    if gray.dtype != np.uint8:
        return {d: edge_map(gray, d) for d in DIRECTIONS}
    maps = {}
    for d, opposite in zip(DIRECTIONS[:4], DIRECTIONS[4:]):
        r = cv2.filter2D(gray, cv2.CV_16S, MASKS[d].astype(np.float32), borderType=cv2.BORDER_REPLICATE)
        maps[d] = cv2.convertScaleAbs(cv2.max(r, 0), alpha=0.25, beta=-0.375)
        maps[opposite] = cv2.convertScaleAbs(cv2.min(r, 0), alpha=0.25, beta=0.375)
    return {d: maps[d] for d in DIRECTIONS}


def edge_map(gray: np.ndarray, direction: str) -> np.ndarray:
    """One mask's edge map, computed directly (the reference for `edge_maps`)."""
    r = cv2.filter2D(
        gray.astype(np.float32), cv2.CV_32F, MASKS[direction].astype(np.float32), borderType=cv2.BORDER_REPLICATE
    )
    return np.clip(r * (255.0 / MAX_RESPONSE), 0, 255).astype(np.uint8)
