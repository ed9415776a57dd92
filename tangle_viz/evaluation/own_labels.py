"""Labels of one's own photos: a mask per wire, or crossings written by hand (docs/evaluation.md).

- **Wire masks**: ``NAME.jpg`` (or .png) beside ``NAME_mask_0.png``, ``NAME_mask_1.png``, ...,
  one binary mask per wire (non-zero = wire). The masks are put together into an instance-label
  image, and its crossings found as for mBEST's labels (`datasets.crossings_from_labels`): where
  the masks show what is visible (the lower wire's mask has a gap where the upper one lies on it),
  the strand on top comes from that gap. Where two masks overlap (masks of whole wires, hidden
  parts included), the overlap is a crossing whose top the masks cannot tell (scored for
  detection only, like mBEST's self-crossings).
- **crossings.json**: a list of ``{"image": "a.jpg", "x": 120, "y": 88, "over_angle_deg": 30}``
  (``under_angle_deg`` optional; ``over_angle_deg`` null or absent: top unknown); an image with
  no crossing is listed as ``{"image": "b.jpg"}``. Images are relative to the file's folder.

Errors in one image's labels (no masks, a mask that cannot be read or has another size, a
crossing naming a missing image) become that sample's `Truth.error`: the evaluation reports
them as that image's one-line error and scores the rest. A file that is not labels at all
raises ValueError.
"""

from __future__ import annotations

import json
import math
import os
import re

import cv2
import numpy as np

from tangle_viz.errors import InputError, shown
from tangle_viz.evaluation import datasets as D
from tangle_viz.imageio import read_image

CROSSINGS_JSON = "crossings.json"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
_MASK = re.compile(r"^(?P<stem>.+)_mask_(?P<k>\d+)\.png$", re.IGNORECASE)


def is_mask_set(folder: str) -> bool:
    return any(_MASK.match(n) for n in os.listdir(folder))


def is_crossings_set(folder: str) -> bool:
    return os.path.isfile(os.path.join(folder, CROSSINGS_JSON))


def _images(folder: str) -> list[str]:
    names = [n for n in os.listdir(folder) if n.lower().endswith(IMAGE_SUFFIXES) and not _MASK.match(n)]
    return sorted(names, key=D._numeric_key)


def _failed(image: str, message: str) -> D.Sample:
    return D.Sample(image, D.Truth(0, 0, (), (), "labels", None, error=message))


# --- a mask per wire ----------------------------------------------------------------------------


def load_mask_set(folder: str, limit=None, max_megapixels=None) -> list[D.Sample]:
    masks: dict[str, list[tuple[int, str]]] = {}
    for n in os.listdir(folder):
        m = _MASK.match(n)
        if m:
            masks.setdefault(m.group("stem"), []).append((int(m.group("k")), n))
    samples = []
    for name in _images(folder)[:limit]:
        image = os.path.join(folder, name)
        stem = os.path.splitext(name)[0]
        files = [os.path.join(folder, n) for _, n in sorted(masks.get(stem, []))]
        if not files:
            samples.append(_failed(image, f"{image}: no masks (expected {os.path.join(folder, stem)}_mask_0.png, ...)"))
            continue
        try:
            samples.append(D.Sample(image, truth_from_masks(files, max_megapixels=max_megapixels)))
        except ValueError as e:
            samples.append(_failed(image, f"{image}: {e}"))
    return samples


def read_masks(files, max_megapixels: float | None = None) -> list[np.ndarray]:
    out = []
    for f in files:
        try:
            m = read_image(f, max_megapixels)
        except InputError as e:
            raise ValueError(f"mask {e}") from None
        m = m.max(axis=2) if m.ndim == 3 else m
        if out and m.shape != out[0].shape:
            raise ValueError(
                f"{f}: mask is {m.shape[1]}x{m.shape[0]} but {files[0]} is {out[0].shape[1]}x{out[0].shape[0]}"
            )
        out.append(m > 0)
    return out


def truth_from_masks(files, min_area: int = 30, max_megapixels: float | None = None) -> D.Truth:
    """The crossings of one image from its wire masks (see the module docstring); strand ids
    are the mask numbers + 1 (NAME_mask_0.png is strand 1)."""
    masks = read_masks(files, max_megapixels)
    if len(masks) > 254:
        raise ValueError(f"{len(masks)} masks: at most 254 wires per image")
    h, w = masks[0].shape
    labels = instance_labels(masks)
    crossings = list(D.crossings_from_labels(labels, min_area))
    crossings += _overlap_crossings(masks, np.sum(masks, axis=0) >= 2, min_area)
    ids = tuple(k + 1 for k, m in enumerate(masks) if m.any())
    return D.Truth(w, h, tuple(crossings), ids, "labels", files[0], {"masks": tuple(files)})


def instance_labels(masks) -> np.ndarray:
    """The instance-label image of one image's wire masks (bool HxW each), as mBEST's labels:
    0 background, k + 1 where mask k alone is wire; where two or more overlap (a hidden part under
    another wire), 0."""
    count = np.sum(masks, axis=0)
    labels = np.zeros(masks[0].shape, np.uint8)
    for k, m in enumerate(masks):
        labels[m & (count == 1)] = k + 1
    return labels


def _overlap_crossings(masks, both, min_area) -> list[D.TruthCrossing]:
    """One crossing per overlap of two masks: at its centre, with each wire's direction there."""
    if not both.any():
        return []
    n, lab, stats, centres = cv2.connectedComponentsWithStats(both.astype(np.uint8), connectivity=8)
    skeletons: dict[int, np.ndarray] = {}
    out = []
    for c in range(1, n):
        if stats[c, cv2.CC_STAT_AREA] < min_area:
            continue
        region = lab == c
        present = sorted(((int(m[region].sum()), k) for k, m in enumerate(masks)), reverse=True)
        pair = [k for area, k in present[:2] if area > 0]
        x, y = (float(v) for v in centres[c])
        radius = 1.5 * math.sqrt(stats[c, cv2.CC_STAT_AREA])
        angles = []
        for k in pair:
            if k not in skeletons:
                skeletons[k] = D.skeletonize(masks[k])
            a = D._skeleton_angle(skeletons[k], x, y, radius)
            if a is not None:
                angles.append(a)
        ids = tuple(k + 1 for k in pair)
        out.append(D.TruthCrossing(x, y, None, None, None, None, False, ids, tuple(angles)))
    return out


# --- crossings by hand ----------------------------------------------------------------------------


def _number(row, key, where, default=None):
    v = row.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: {key} must be a number, got {json.dumps(v)}")
    return float(v)


def load_crossings_json(folder: str, limit=None) -> list[D.Sample]:
    path = os.path.join(folder, CROSSINGS_JSON)
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{shown(path)}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{shown(path)}: not JSON ({e})") from None
    rows = data.get("crossings") if isinstance(data, dict) else data
    if not isinstance(rows, list):
        raise ValueError(f'{path}: expected a list of {{"image": ..., "x": ..., "y": ..., "over_angle_deg": ...}}')
    per_image: dict[str, list] = {}
    errors: dict[str, str] = {}
    for i, row in enumerate(rows, 1):
        where = f"{path}: entry {i}"
        if not isinstance(row, dict) or not isinstance(row.get("image"), str) or not row["image"]:
            raise ValueError(f'{where}: expected an object with "image" (a file name)')
        name = row["image"]
        per_image.setdefault(name, [])
        try:
            crossing = _hand_crossing(row, where)
        except ValueError as e:
            errors.setdefault(name, str(e))
            continue
        if crossing is not None:
            per_image[name].append(crossing)
    samples = []
    for name, crossings in list(per_image.items())[:limit]:
        image = os.path.join(folder, name)
        if name in errors:
            samples.append(_failed(image, errors[name]))
        elif not os.path.isfile(image):
            samples.append(_failed(image, f"{path}: names {name}, which is not in {folder}"))
        else:  # no size: a JPEG's orientation tag turns it as it is read, and the labels were made on that
            samples.append(D.Sample(image, D.Truth(None, None, tuple(crossings), (), "hand", path)))
    return samples


def _hand_crossing(row, where) -> D.TruthCrossing | None:
    x, y = _number(row, "x", where), _number(row, "y", where)
    if x is None and y is None and not ({"over_angle_deg", "under_angle_deg"} & set(row)):
        return None  # the image is listed: it has no crossing (or only other rows name them)
    if x is None or y is None:
        raise ValueError(f"{where}: a crossing needs both x and y")
    over = _number(row, "over_angle_deg", where)
    under = _number(row, "under_angle_deg", where)
    if over is None:  # where the two strands go is unknown: detection only
        return D.TruthCrossing(x, y, None, None, None, None, False, (), ())
    over %= 180.0
    under = (over + 90.0) % 180.0 if under is None else under % 180.0
    return D.TruthCrossing(x, y, 1, 2, over, under, False, (1, 2), (over, under))
