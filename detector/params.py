"""Every knob of the detector, with its unit, allowed range and a one-line meaning.

`Params` is a frozen dataclass; `Params.from_dict` / `Params.with_updates` validate and
reject unknown keys or out-of-range values with a message naming the key and the range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


def _knob(default, unit: str, meaning: str, *, lo=None, hi=None, choices=None):
    return field(
        default=default,
        metadata={"unit": unit, "meaning": meaning, "lo": lo, "hi": hi, "choices": choices},
    )


@dataclass(frozen=True)
class Params:
    # --- Section III: wire of interest -------------------------------------------------
    colors: tuple[str, ...] = _knob(
        (), "names or #rrggbb", "colours of the wires of interest; empty = whole image in grayscale"
    )
    color_mode: str = _knob(
        "hue", "-", "colour test: 'hue' (hue and chroma in Lab, copes with shading) or 'rgb' (the paper's per-channel check)",
        choices=("hue", "rgb"),
    )
    rgb_tolerance: float = _knob(60.0, "0..255 per channel", "'rgb' mode: max |channel - target|", lo=0, hi=255)
    hue_tolerance_deg: float = _knob(25.0, "deg", "'hue' mode: max hue difference in the Lab a-b plane", lo=0, hi=180)
    min_chroma: float = _knob(18.0, "Lab units", "'hue' mode: pixels below this chroma count as grey", lo=0, hi=128)
    lightness_tolerance: float = _knob(60.0, "Lab L (0..255)", "'hue' mode, grey targets: max |L - target L|", lo=0, hi=255)
    # --- Section III, eq. 1: Gaussian blur -----------------------------------------------
    blur_sigma: float = _knob(1.5, "px", "standard deviation of the Gaussian of eq. 1 (0 = no blur)", lo=0, hi=20)
    blur_ksize: int = _knob(0, "px (odd)", "kernel size; 0 = 2*ceil(3*sigma)+1", lo=0, hi=99)
    # --- Section V.A: sliding window ------------------------------------------------------
    window_width: int = _knob(64, "px", "sliding window width w", lo=8, hi=4096)
    window_height: int = _knob(64, "px", "sliding window height h", lo=8, hi=4096)
    window_stride: int = _knob(32, "px", "step between window positions (< size = overlapping)", lo=1, hi=4096)
    # --- Section V.B: patches ---------------------------------------------------------------
    min_patch_pixels: int = _knob(12, "px", "edge patches smaller than this are noise and ignored", lo=1, hi=100000)
    max_border_fraction: float = _knob(
        0.5, "0..1", "patches with more of their contour on the window's border are slivers cut off an edge outside it",
        lo=0, hi=1,
    )
    max_patches_per_window: int = _knob(
        8, "count", "windows with more patches are clutter, not a crossing, and are skipped", lo=2, hi=1000
    )
    # --- Section VI: polynomial fit -----------------------------------------------------------
    max_degree: int = _knob(5, "-", "first degree m tried by the paper's loop (5 down to 1)", lo=1, hi=9)
    fit_tolerance_px: float = _knob(1.0, "px", "a fit 'fits the data' when its RMS residual is at most this", lo=0.01, hi=50)
    min_fit_points: int = _knob(6, "count", "patches with fewer mid-points are not fitted", lo=2, hi=10000)
    # --- Section VI: intersection and decision ----------------------------------------------
    intersection_margin: float = _knob(
        0.25, "fraction of window size", "intersections further than this outside the window are ignored", lo=0, hi=5
    )
    min_crossing_angle_deg: float = _knob(
        20.0, "deg", "curves meeting at a smaller angle are one strand, not a crossing", lo=0, hi=90
    )
    on_curve_tolerance_px: float = _knob(
        3.0, "px", "a patch takes part in a crossing when its curve passes this close to the intersection", lo=0, hi=100
    )
    # --- merging (one tangle per crossing) ---------------------------------------------------
    merge_radius_px: float = _knob(24.0, "px", "decisions closer than this are the same crossing", lo=0, hi=10000)
    min_confidence: float = _knob(0.0, "0..1", "decisions below this confidence are dropped", lo=0, hi=1)
    min_passes: int = _knob(3, "count", "a tangle must be seen by at least this many of the 8 passes", lo=1, hi=8)
    # --- input limits -------------------------------------------------------------------------
    max_megapixels: float = _knob(50.0, "Mpx", "larger images are refused", lo=0.0001, hi=10000)

    # ------------------------------------------------------------------------------------------
    @classmethod
    def knobs(cls) -> list[dataclasses.Field]:
        return list(dataclasses.fields(cls))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in self.knobs()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "Params":
        return cls().with_updates(**values)

    def with_updates(self, **values: Any) -> "Params":
        fields = {f.name: f for f in self.knobs()}
        clean = {}
        for key, value in values.items():
            if key not in fields:
                raise ValueError(f"unknown parameter {key!r} (see 'tangle-viz params')")
            clean[key] = _coerce(fields[key], value)
        new = dataclasses.replace(self, **clean)
        new.check()
        return new

    def check(self) -> None:
        if self.blur_ksize and self.blur_ksize % 2 == 0:
            raise ValueError(f"blur_ksize must be 0 or odd, got {self.blur_ksize}")


def _coerce(f: dataclasses.Field, value: Any) -> Any:
    """Convert `value` to the type of field `f` and check its range."""
    meta, name = f.metadata, f.name
    default = f.default
    if isinstance(default, tuple):
        if isinstance(value, str):
            value = [v for v in (s.strip() for s in value.split(",")) if v]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{name} must be a list of strings, got {value!r}")
        from .color import parse_color  # local: params must not depend on colour at import time

        for v in value:
            parse_color(v)
        return tuple(value)
    if isinstance(default, bool):
        raise AssertionError("no boolean knobs")
    try:
        if isinstance(default, int):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            value = int(value)
        elif isinstance(default, float):
            if isinstance(value, bool):
                raise ValueError
            value = float(value)
            if value != value:  # NaN
                raise ValueError
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise ValueError
    except (TypeError, ValueError):
        kind = type(default).__name__
        raise ValueError(f"{name} must be {kind}{_range(meta)}, got {value!r}") from None
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ValueError(f"{name} must be one of {', '.join(meta['choices'])}, got {value!r}")
    if (meta["lo"] is not None and value < meta["lo"]) or (meta["hi"] is not None and value > meta["hi"]):
        raise ValueError(f"{name} must be in{_range(meta)}, got {value!r}")
    return value


def _range(meta) -> str:
    if meta["lo"] is None:
        return ""
    return f" [{meta['lo']}, {meta['hi']}]"
