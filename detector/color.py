"""Section III: separate the wire of interest by its colour.

Pixels that match one of the colours keep their value; the rest go black. Two tests:
- `rgb`: the paper's check, every channel within `rgb_tolerance` of the target's.
- `hue`: hue and chroma in CIE Lab, so that a wire keeps matching where shading makes it
  darker or a highlight makes it lighter (real wires are lit unevenly). Grey targets (white,
  black, grey) have no hue and are matched by low chroma and lightness instead.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

# RGB values of the named colours (as a person would call a wire).
NAMED_COLORS: dict[str, tuple[int, int, int]] = {
    "red": (220, 40, 40),
    "green": (40, 170, 60),
    "blue": (40, 90, 220),
    "yellow": (230, 210, 40),
    "orange": (240, 130, 30),
    "purple": (130, 50, 170),
    "pink": (240, 120, 170),
    "cyan": (40, 200, 220),
    "magenta": (210, 40, 200),
    "brown": (185, 122, 87),  # the paper's example
    "white": (240, 240, 240),
    "gray": (128, 128, 128),
    "grey": (128, 128, 128),
    "black": (15, 15, 15),
}

_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_color(spec: str) -> tuple[int, int, int]:
    """`#rrggbb` or a name from NAMED_COLORS -> (r, g, b). Raises ValueError otherwise."""
    if not isinstance(spec, str):
        raise ValueError(f"colour must be a string, got {spec!r}")
    s = spec.strip().lower()
    if s in NAMED_COLORS:
        return NAMED_COLORS[s]
    m = _HEX.match(s)
    if m:
        v = int(m.group(1), 16)
        return (v >> 16) & 255, (v >> 8) & 255, v & 255
    names = ", ".join(sorted(NAMED_COLORS))
    raise ValueError(f"unknown colour {spec!r}: use #rrggbb or one of {names}")


def _lab(bgr: np.ndarray) -> np.ndarray:
    lab = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB).astype(np.float32)
    lab[..., 1:] -= 128.0
    return lab


def color_mask(image: np.ndarray, colors, params) -> np.ndarray:
    """Boolean HxW mask of the pixels whose colour matches any of `colors`."""
    mask = np.zeros(image.shape[:2], bool)
    if params.color_mode == "hue":
        # the Lab planes and the chroma once for all colours, each plane contiguous (fast to scan)
        lum, a, b_ = (plane.astype(np.float32) for plane in cv2.split(cv2.cvtColor(image, cv2.COLOR_BGR2LAB)))
        a -= 128.0  # as _lab does
        b_ -= 128.0
        chroma = np.hypot(a, b_)
        colourful = chroma >= params.min_chroma
    for spec in colors:
        r, g, b = parse_color(spec)
        if params.color_mode == "rgb":
            target = np.array([b, g, r], np.int16)
            diff = np.abs(image.astype(np.int16) - target).max(axis=2)
            mask |= diff <= params.rgb_tolerance
            continue
        tl = _lab(np.array([[[b, g, r]]], np.uint8))[0, 0]
        t_chroma = float(np.hypot(tl[1], tl[2]))
        if t_chroma < params.min_chroma:  # a grey target: no hue to compare
            mask |= ~colourful & (np.abs(lum - tl[0]) <= params.lightness_tolerance)
            continue
        cos_d = (a * tl[1] + b_ * tl[2]) / np.maximum(chroma * t_chroma, 1e-6)
        mask |= colourful & (cos_d >= np.cos(np.radians(params.hue_tolerance_deg)))
    return mask


def apply_mask(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Keep the pixels under `mask`, paint the rest black."""
    m = np.ascontiguousarray(mask)
    m = m.view(np.uint8) if m.dtype == bool else (m != 0).astype(np.uint8)
    return cv2.bitwise_and(image, image, mask=m)  # much faster than out[~mask] = 0
