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

from detector.workspace import DEFAULT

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


def color_mask(image: np.ndarray, colors, params, lab=None, ws=DEFAULT) -> np.ndarray:
    """Boolean HxW mask of the pixels whose colour matches any of `colors`. `lab`: the image's
    `lab_table`, if made already. In hue mode the test runs on the image's distinct colours
    (`lab_table`, where the C code was built) and is looked up per pixel: a pixel's answer
    depends on its colour alone, and a photo has a few thousand colours in 300,000 pixels."""
    if params.color_mode == "hue":
        if lab is None:
            lab = lab_table(image, ws)
        if lab is None:
            return _hue_mask(cv2.cvtColor(image, cv2.COLOR_BGR2LAB), colors, params)
        index, table = lab
        rows = _hue_mask(table[:, None, :], colors, params)[:, 0]
        return (rows[index] if len(index) else rows).reshape(image.shape[:2])
    mask = np.zeros(image.shape[:2], bool)
    for spec in colors:
        r, g, b = parse_color(spec)
        target = np.array([b, g, r], np.int16)
        diff = np.abs(image.astype(np.int16) - target).max(axis=2)
        mask |= diff <= params.rgb_tolerance
    return mask


def _hue_mask(lab_image: np.ndarray, colors, params) -> np.ndarray:
    """The hue test of `color_mask` on an 8-bit Lab image (HxWx3)."""
    mask = np.zeros(lab_image.shape[:2], bool)
    # the Lab planes and the chroma once for all colours, each plane contiguous (fast to scan)
    lum, a, b_ = (plane.astype(np.float32) for plane in cv2.split(np.ascontiguousarray(lab_image)))
    a -= 128.0  # as _lab does
    b_ -= 128.0
    chroma = np.hypot(a, b_)
    colourful = chroma >= params.min_chroma
    for spec in colors:
        r, g, b = parse_color(spec)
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


_MAX_COLOURS = 16384  # a table of twice as many 8-byte slots: 256 KB; indices fit 16 bits


def lab_table(image: np.ndarray, ws=DEFAULT) -> tuple[np.ndarray, np.ndarray] | None:
    """(index, table): pixel i's Lab colour (OpenCV's 8-bit Lab) is table[index[i]]. A photo
    has far fewer colours than pixels (a few thousand in 300,000, a smooth image a
    few hundred): each distinct colour is converted once (C, `detector.workspace`), the same
    values as converting every pixel. With more than `_MAX_COLOURS` (the look-up table would
    no longer stay in the cache, and converting every pixel is faster) the image is converted
    whole: the index is then empty, which stands for every pixel its own row. None where the
    workspace has no compiled kernels (converting every pixel is then faster)."""
    if ws.lib is None:
        return None
    h, w = image.shape[:2]
    n = h * w
    index = np.empty(n, np.uint16)
    cap = min(n, _MAX_COLOURS)
    colours = np.empty((cap, 3), np.uint8)
    count = ws.lib.colour_index(np.ascontiguousarray(image), n, index, colours, cap)
    if count < 0:
        return np.zeros(0, np.uint16), cv2.cvtColor(image, cv2.COLOR_BGR2LAB).reshape(n, 3)
    return index, np.ascontiguousarray(cv2.cvtColor(colours[None, :count], cv2.COLOR_BGR2LAB)[0])
