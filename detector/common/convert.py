"""Input: bring any accepted image to BGR uint8, or refuse it with a clear ValueError."""

from __future__ import annotations

import numpy as np

# The compass masks of Section IV are 3x3: a thinner image has no pixel with a full
# neighbourhood, and no room for two strands to cross.
MIN_SIDE_PX = 3
# OpenCV's remap (the wire stage's sampling) takes no image with a side of 32767 px or more
MAX_SIDE_PX = 32766


def as_bgr8(image, max_megapixels: float = 50.0) -> np.ndarray:
    """Convert `image` to a contiguous HxWx3 BGR uint8 array.

    Accepted: 2-D grayscale, HxWx1, HxWx3 (BGR) and HxWx4 (BGRA, alpha dropped) arrays of
    dtype uint8, uint16 (scaled by 1/257) or bool, MIN_SIDE_PX to MAX_SIDE_PX each way and at
    most `max_megapixels` in all. Anything else raises ValueError.
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    a = image
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        channels = 1
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        channels = a.shape[2]
    else:
        raise ValueError(f"image must be HxW, HxWx1, HxWx3 or HxWx4, got shape {a.shape}")
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f"image is empty ({w}x{h})")
    if min(h, w) < MIN_SIDE_PX:
        raise ValueError(f"image is {w}x{h} px: too thin for a crossing (at least {MIN_SIDE_PX} px each way)")
    if max(h, w) > MAX_SIDE_PX:
        raise ValueError(f"image is {w}x{h} px: at most {MAX_SIDE_PX} px each way")
    if h * w > max_megapixels * 1e6:
        raise ValueError(
            f"image is {w}x{h} = {h * w / 1e6:.1f} Mpx, above the limit of {max_megapixels:g} Mpx (max_megapixels)"
        )
    if a.dtype == np.uint8:
        pass
    elif a.dtype == np.uint16:
        a = ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)
    elif a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    else:
        raise ValueError(f"image dtype must be uint8, uint16 or bool, got {a.dtype}")
    if channels == 1:
        a = np.repeat(a[:, :, None], 3, axis=2)
    elif channels == 4:
        a = a[:, :, :3]
    return np.ascontiguousarray(a)
