"""Every knob of the detector, with its unit, allowed range and a one-line meaning.

`Params` is a frozen dataclass, validated on construction: `Params(blur_sigma=-1)` raises
ValueError with the message the command line prints ("blur_sigma must be a number in [0, 20]
(px), got -1"). `Params.from_dict` / `Params.with_updates` validate the same way and also reject
unknown keys. `colors` takes one string (`"red"`, `"red, blue"`) or a sequence of them.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Sequence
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
        "hue",
        "-",
        "colour test: 'hue' (hue and chroma in Lab, copes with shading) or 'rgb' (the paper's per-channel check)",
        choices=("hue", "rgb"),
    )
    rgb_tolerance: float = _knob(60.0, "0..255 per channel", "'rgb' mode: max |channel - target|", lo=0, hi=255)
    hue_tolerance_deg: float = _knob(25.0, "deg", "'hue' mode: max hue difference in the Lab a-b plane", lo=0, hi=180)
    min_chroma: float = _knob(18.0, "Lab units", "'hue' mode: pixels below this chroma count as grey", lo=0, hi=128)
    lightness_tolerance: float = _knob(
        60.0, "Lab L (0..255)", "'hue' mode, grey targets: max |L - target L|", lo=0, hi=255
    )
    color_close_px: int = _knob(
        3,
        "px",
        "closing radius of the colour mask: fills highlights and dark rims the colour test misses (0 = off)",
        lo=0,
        hi=50,
    )
    # --- Section III, eq. 1: Gaussian blur -----------------------------------------------
    blur_sigma: float = _knob(1.5, "px", "standard deviation of the Gaussian of eq. 1 (0 = no blur)", lo=0, hi=20)
    blur_ksize: int = _knob(0, "px (odd)", "kernel size; 0 = 2*ceil(3*sigma)+1", lo=0, hi=99)
    # --- Section V.A: sliding window ------------------------------------------------------
    window_width: int = _knob(64, "px", "sliding window width w", lo=8, hi=4096)
    window_height: int = _knob(64, "px", "sliding window height h", lo=8, hi=4096)
    window_stride: int = _knob(32, "px", "step between window positions (< size = overlapping)", lo=1, hi=4096)
    max_window_wire_fraction: float = _knob(
        0.9,
        "0..1",
        "with a wire filter (colours or a mask): windows it passes more of than this show no wire "
        "against a background, only what the filter let through, and are skipped (1 = off)",
        lo=0,
        hi=1,
    )
    # --- Section V.B: patches ---------------------------------------------------------------
    min_patch_pixels: int = _knob(12, "px", "edge patches smaller than this are noise and ignored", lo=1, hi=100000)
    max_border_fraction: float = _knob(
        0.5,
        "0..1",
        "patches with more of their contour on the window's border are slivers cut off an edge outside it",
        lo=0,
        hi=1,
    )
    max_patches_per_window: int = _knob(
        8, "count", "windows with more patches are clutter, not a crossing, and are skipped", lo=2, hi=1000
    )
    # --- Section VI: polynomial fit -----------------------------------------------------------
    max_degree: int = _knob(5, "-", "first degree m tried by the paper's loop (5 down to 1)", lo=1, hi=9)
    fit_tolerance_px: float = _knob(
        1.0, "px", "a fit 'fits the data' when its RMS residual is at most this", lo=0.01, hi=50
    )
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
    max_memory_mb: int = _knob(
        4096,
        "MB",
        "paper: settings whose windows are estimated to need more memory than this are refused "
        "(a small window_stride on a large image)",
        lo=16,
        hi=10**7,
    )
    # --- method `strands` (detector/skeleton.py): skeleton crossings and over/under cues ---------
    # The four wire-mask knobs in px hold on images whose shorter side is 480 px or more; on
    # smaller ones they are scaled down with the image, the areas with its square
    # (`detector.strands.mask.pixel_scale`)
    strands_close_px: int = _knob(
        2,
        "px",
        "strands: wire-mask closing radius; bridges dark rim lines a top tube draws across the one below"
        " (scaled down on images under 480 px on the shorter side)",
        lo=0,
        hi=50,
    )
    strands_min_width_px: int = _knob(
        5,
        "px",
        "strands: Otsu or --color wire-mask parts narrower than this (grout lines, grain, scratches) are "
        "opened away (not the network's mask: it tells grain from thin wires itself); scaled down on images "
        "under 480 px on the shorter side",
        lo=0,
        hi=100,
    )
    strands_max_hole_px: int = _knob(
        300,
        "px",
        "strands: holes in the wire mask smaller than this (highlights, rope grooves) are filled (in the wire "
        "network's mask: half this; its holes are mostly floor between wires crossing close together; in an "
        "external mask: a tenth, the seams instance labels leave where one tube hides another); all "
        "scaled down on images under 480 px on the shorter side",
        lo=0,
        hi=10**7,
    )
    strands_min_area_px: int = _knob(
        300,
        "px",
        "strands: wire-mask components smaller than this are specks and dropped (scaled down on images "
        "under 480 px on the shorter side)",
        lo=0,
        hi=10**7,
    )
    strands_wire_mask: str = _knob(
        "net",
        "-",
        "strands, without --mask or --color: 'net' (P(wire) per pixel from a small convolutional network, "
        "detector/strands/net.py, where Otsu's mask does not look like wires) or 'otsu' (Otsu's threshold on "
        "the colour difference to the background, always)",
        choices=("net", "otsu"),
    )
    strands_net_threshold: float = _knob(
        0.6, "0..1", "strands, 'net' wire mask: pixels with P(wire) at least this are wire", lo=0.01, hi=0.99
    )
    strands_net_support: float = _knob(
        0.2,
        "0..1",
        "strands, 'net' wire mask: Otsu's pixels within 3 working pixels of P(wire) at least this agree with "
        "the network",
        lo=0.01,
        hi=1.0,
    )
    strands_net_agreement: float = _knob(
        0.75,
        "0..1",
        "strands, 'net' wire mask: Otsu's mask is used where at least this share of it agrees with the network "
        "(a plain floor), the network's otherwise (a busy one)",
        lo=0.0,
        hi=1.0,
    )
    strands_otsu_separability: float = _knob(
        0.8,
        "0..1",
        "strands, 'net' wire mask: Otsu's mask is kept only where it splits the colour difference cleanly, its "
        "between-class variance at least this share of the total (wires on a plain floor: 0.9 and more); below it "
        "the network's mask is used",
        lo=0.0,
        hi=1.0,
    )
    strands_net_keep: float = _knob(
        0.5,
        "0..1",
        "strands: a skeleton branch of Otsu's mask is kept, whatever its shape, where the wire network was asked "
        "and its median P(wire) along the branch is at least this",
        lo=0.05,
        hi=1.0,
    )
    strands_band_swap: float = _knob(
        0.3,
        "-2..2",
        "strands: a 3-way junction whose widest arm holds two wires is a crossing where their colours swap sides "
        "through it by at least this (detector/strands/bands.py; above 2: never)",
        lo=-2.0,
        hi=2.01,
    )
    strands_tee_confidence: float = _knob(
        0.5,
        "0..1",
        "strands: a 3-way junction where the wire below is lost on one side (a T) is reported as a crossing "
        "from this crossing_confidence up, and from min_crossing_confidence (detector/strands/tees.py; above 1: never)",
        lo=0.0,
        hi=1.01,
    )
    strands_min_wire_probability: float = _knob(
        0.3,
        "0..1",
        "strands: skeleton branches of the wire mask less likely than this to be wire (tube shading, "
        "constant width, paired edges, elongation: detector/strands/wires.py) leave the mask with the pixels "
        "around them (0 = keep the mask as Otsu made it)",
        lo=0,
        hi=1,
    )
    strands_min_strand_confidence: float = _knob(
        0.5,
        "0..1",
        "strands: a traced strand that crosses nothing is not reported when its wire_confidence (P(it is a "
        "wire): P(wire) along it, its length and width, detector/strands/tracing.py) is below this "
        "(0 = report every strand)",
        lo=0,
        hi=1,
    )
    strands_thin_strand_confidence: float = _knob(
        0.3,
        "0..1",
        "strands: a tangle on a traced strand thinner than 0.8 tube widths whose wire_confidence is below this "
        "is a printed line crossing a wire, and is not reported (detector/strands/tracing.py; 0 = report it)",
        lo=0,
        hi=1,
    )
    strands_max_wire_width_px: float = _knob(
        40.0,
        "px at 640x480 (scaled by the image diagonal)",
        "strands: mask regions wider than this over "
        "more than a crossing's area are background, not wire, and are dropped",
        lo=4,
        hi=10000,
    )
    min_crossing_confidence: float = _knob(
        0.5,
        "0..1",
        "strands: crossing candidates less likely than this to be a real crossing "
        "(crossing_confidence, detector/strands/crossing.py) are not reported",
        lo=0,
        hi=1,
    )
    strands_spur_widths: float = _knob(
        1.2,
        "tube widths",
        "strands: skeleton branches with a free end shorter than this are spurs and pruned",
        lo=0,
        hi=20,
    )
    strands_gap_widths: float = _knob(
        2.0,
        "tube widths",
        "strands: a free skeleton end facing wire across a smaller gap is joined to it "
        "(the shadow line a top tube draws across the one below)",
        lo=0,
        hi=10,
    )
    strands_bridge_widths: float = _knob(
        4.5, "tube widths", "strands: two 3-way junctions joined by a shorter branch are one crossing", lo=0, hi=20
    )
    strands_arm_from_widths: float = _knob(
        0.8,
        "tube widths",
        "strands: arm samples for a strand's direction start this far from the junction",
        lo=0,
        hi=20,
    )
    strands_arm_to_widths: float = _knob(
        2.0,
        "tube widths",
        "strands: ... and end this far (short: a tight bend beyond does not turn the arm)",
        lo=0.5,
        hi=40,
    )
    strands_fit_to_widths: float = _knob(
        3.0,
        "tube widths",
        "strands: centre-line samples for a strand's fitted axis run this far from the junction",
        lo=0.5,
        hi=40,
    )
    strands_max_bend_deg: float = _knob(
        95.0, "deg", "strands: a strand's two arms may turn at most this much through a crossing", lo=0, hi=180
    )
    strands_min_angle_deg: float = _knob(
        12.0, "deg", "strands: strands meeting at a smaller angle are not reported as a crossing", lo=0, hi=90
    )
    strands_colour_noise: float = _knob(
        15.0,
        "Lab units (L halved)",
        "strands: colour differences of this size count as noise for the colour cue",
        lo=0.1,
        hi=100,
    )
    strands_parmar_weight: float = _knob(
        0.0,
        "x its fitted weight",
        "strands: the paper's own decision (Section VI) in a window at each crossing as a sixth "
        "over/under cue, weighed this many times its fitted weight; 0: not asked, and its compass "
        "edge maps not made (it changed no strand on top of the development sets and mbest, and "
        "took a fifth of the time)",
        lo=0,
        hi=5,
    )

    # ------------------------------------------------------------------------------------------
    def __post_init__(self) -> None:
        for f in self.knobs():
            object.__setattr__(self, f.name, _coerce(f, getattr(self, f.name)))
        self.check()

    @classmethod
    def knobs(cls) -> list[dataclasses.Field]:
        return list(dataclasses.fields(cls))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in self.knobs()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Params:
        return cls().with_updates(**values)

    def with_updates(self, **values: Any) -> Params:
        fields = {f.name: f for f in self.knobs()}
        for key in values:
            if key not in fields:
                raise ValueError(f"unknown parameter {key!r}{_suggest(key, fields)} (see 'tangle-viz params')")
        return dataclasses.replace(self, **values)  # __post_init__ converts and checks

    def check(self) -> None:
        if self.blur_ksize and self.blur_ksize % 2 == 0:
            raise ValueError(f"blur_ksize must be 0 or odd, got {self.blur_ksize}")


def _coerce(f: dataclasses.Field, value: Any) -> Any:
    """Convert `value` to the type of field `f` and check its range."""
    meta, name = f.metadata, f.name
    default, raw = f.default, value
    if isinstance(default, tuple):
        if isinstance(value, str):
            value = [v for v in (s.strip() for s in value.split(",")) if v]
        if not isinstance(value, Sequence) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{name} must be a list of colour names or #rrggbb strings, got {_show(raw)}")
        from detector.common.color import parse_color  # local: params must not depend on colour at import time

        for v in value:
            try:
                parse_color(v)
            except ValueError as e:
                raise ValueError(f"{name}: {e}") from None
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
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be {_expected(f)}, got {_show(raw)}") from None
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ValueError(f"{name} must be {_expected(f)}, got {_show(raw)}")
    if (meta["lo"] is not None and value < meta["lo"]) or (meta["hi"] is not None and value > meta["hi"]):
        raise ValueError(f"{name} must be {_expected(f)}, got {_show(raw)}")
    return value


def _show(value: Any, limit: int = 40) -> str:
    """repr of a bad value, cut short so that one line stays one line."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def range_text(f: dataclasses.Field) -> str:
    """The allowed values of a knob, e.g. `[0, 20]`, `hue | rgb` or `list`."""
    meta = f.metadata
    if meta["choices"] is not None:
        return " | ".join(meta["choices"])
    if meta["lo"] is not None:
        return f"[{meta['lo']:g}, {meta['hi']:g}]"
    return "list" if isinstance(f.default, tuple) else "any"


def _expected(f: dataclasses.Field) -> str:
    """What a knob accepts, for error messages: 'an integer in [8, 4096] (px)'."""
    meta = f.metadata
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    kind = "an integer" if isinstance(f.default, int) else "a number" if isinstance(f.default, float) else "a string"
    unit = f" ({meta['unit']})" if meta["unit"] not in ("", "-") and ".." not in meta["unit"] else ""
    return f"{kind} in {range_text(f)}{unit}" if meta["lo"] is not None else kind


def _suggest(key: str, names) -> str:
    """' (did you mean 'blur_sigma'?)' for a key that looks like a knob's name."""
    key_l = str(key).lower()
    close = [n for n in names if key_l and key_l in n] or difflib.get_close_matches(key_l, list(names), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(n) for n in close[:3])}?" if close else ""
