"""Section III as one step: wire of interest (colour or external mask), grayscale, blur."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from detector.common.blur import gaussian_blur
from detector.common.color import apply_mask, color_mask
from detector.workspace import DEFAULT


@dataclass(frozen=True)
class Prepared:
    image: np.ndarray  # BGR uint8 input
    mask: np.ndarray  # bool HxW: pixels of the wire(s) of interest
    filtered: np.ndarray  # BGR, non-matching pixels black
    blurred: np.ndarray  # uint8 gray after eq. 1


def external_mask(mask, shape) -> np.ndarray:
    """A segmenter's mask (HxW or HxWxC, non-zero = wire) as bool, checked against the image size."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m.max(axis=2)
    if m.shape != tuple(shape[:2]):
        raise ValueError(f"mask is {m.shape[1]}x{m.shape[0]} but the image is {shape[1]}x{shape[0]}")
    return m > 0


def select(
    image: np.ndarray, params, mask: np.ndarray | None = None, colored: np.ndarray | None = None, ws=DEFAULT
) -> tuple[np.ndarray, np.ndarray]:
    """(mask, filtered): an external mask wins, then the colours; with neither, everything.
    `colored`, if given, is `color.color_mask`'s answer for these colours, made already."""
    if mask is not None:
        m = external_mask(mask, image.shape)
    elif params.colors:
        m = color_mask(image, params.colors, params, ws=ws) if colored is None else colored
        m = close_mask(m, params.color_close_px)
    else:
        return np.ones(image.shape[:2], bool), image
    return m, apply_mask(image, m)


def close_mask(mask: np.ndarray, radius: int) -> np.ndarray:
    """Morphological closing with a disc: a specular highlight or a dark rim inside a wire fails
    the colour test, and the holes it leaves would trace as edges of their own."""
    if radius <= 0:
        return mask
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_CLOSE, disc).view(bool)


def prepare(image: np.ndarray, params, mask=None, trace=None, colored=None, ws=DEFAULT) -> Prepared:
    m, filtered = select(image, params, mask, colored, ws)
    if trace is not None:
        trace("color", filtered=filtered, mask=m)
    gray = cv2.cvtColor(filtered, cv2.COLOR_BGR2GRAY)
    blurred = gaussian_blur(gray, params.blur_sigma, params.blur_ksize)
    if trace is not None:
        trace("blur", image=blurred)
    return Prepared(image, m, filtered, blurred)
