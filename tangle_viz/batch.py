"""`tangle-viz detect` over a batch of images: where each output goes, and the per-image loop.

- `picture_targets`: the `--draw` file of each image (one file; a folder; a `{stem}` pattern).
- `mask_targets`: the `--write-mask` file of each image (one file; a `{stem}` pattern relative
  to each image's folder, as `--mask` reads it back), and `WireMaskCatch`, the trace that keeps
  the wire mask the method found.
- `MaskSource`: the `--mask` of each image (one file for all, or a `{stem}` pattern relative to
  each image's folder), read and checked per image: a missing or wrong-sized mask is that
  image's error, and the rest of the batch runs.
- `run`: the loop. JSON Lines out, recordings, pictures, a one-line summary per image and a
  progress bar on a terminal. Returns the exit code (0 all done, 1 some images failed).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from pathlib import Path

import cv2
import numpy as np

import detector
from tangle_viz import memory, progress, testhook
from tangle_viz.annotate import PICTURE_SUFFIXES, draw_result, summary_line, write_picture
from tangle_viz.errors import InputError, UsageError, one_line, shown
from tangle_viz.imageio import atomic_path, output_target, read_image
from tangle_viz.report import dumps, error_record, result_record

STEM = "{stem}"
_FIELD = re.compile(r"\{[^}]*\}")


def check_output(path, option: str) -> None:
    """Refuse an output path that cannot be written before any work is done (`output_target`:
    a device or a FIFO is written as it is, a directory or a socket never)."""
    try:
        target, direct = output_target(path)
    except InputError as e:
        raise UsageError(f"{option} {e}") from None
    if direct:
        return
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise UsageError(f"{option} {shown(path)}: a part of the path is a file, not a folder") from None
    except OSError as e:
        why = (e.strerror or str(e)).lower()
        raise UsageError(f"{option} {shown(path)}: cannot create its folder ({why})") from None
    if not os.access(target.parent, os.W_OK):
        raise UsageError(f"{option} {shown(path)}: its folder is not writable")


def _check_pattern(option: str, pattern: str) -> None:
    bad = [f for f in _FIELD.findall(pattern) if f != STEM]
    if bad:
        raise UsageError(f"{option} {pattern}: unknown field {bad[0]} (only {STEM}, the image's name without suffix)")


def _stem(path) -> str:
    return Path(path).stem


def picture_targets(option: str, where: str, images) -> list[Path]:
    """Where `--draw` writes each image's picture: `where` itself for one image; with several a
    folder (`where/<stem>.png`), or a pattern with `{stem}`. Clashes and unwritable places are
    bad usage, found before any work."""
    _check_pattern(option, where)
    if STEM in where:
        targets = [Path(where.replace(STEM, _stem(p))) for p in images]
    elif len(images) == 1 and not Path(where).is_dir() and not where.endswith(os.sep):
        targets = [Path(where)]
    elif Path(where).suffix.lower() in PICTURE_SUFFIXES:
        raise UsageError(
            f"{option} {where}: {len(images)} images need a folder or a pattern such as '{STEM}_drawn.png'"
        )
    else:
        targets = [Path(where) / f"{_stem(p)}.png" for p in images]
    wrong = f"a picture must end in {', '.join(PICTURE_SUFFIXES)}"
    return _checked_targets(option, images, targets, PICTURE_SUFFIXES, wrong, "be drawn to")


def mask_targets(option: str, where: str, images) -> list[Path]:
    """Where `--write-mask` writes each image's wire mask: `where` itself for one image; with
    several a pattern with `{stem}`, relative to each image's folder as `--mask` reads it (so that
    `--mask` with the same pattern reads back what was written). PNG only: a JPEG's artefacts
    would read back as wire. Clashes and unwritable places are bad usage, found before any work."""
    _check_pattern(option, where)
    if STEM in where:
        targets = [Path(image).parent / where.replace(STEM, _stem(image)) for image in images]
    elif len(images) == 1:
        targets = [Path(where)]
    else:
        raise UsageError(
            f"{option} {where}: {len(images)} images need a pattern such as '{STEM}_mask.png' "
            "(beside each image, where --mask reads it)"
        )
    wrong = "a mask is written as PNG (a name ending in .png)"
    return _checked_targets(option, images, targets, (".png",), wrong, "write")


def _checked_targets(option, images, targets, suffixes, wrong_suffix: str, clash: str) -> list[Path]:
    """`targets` (one per image), each checked: its suffix among `suffixes`, not the image itself,
    not another image's target, and writable (`check_output`); else bad usage."""
    seen: dict[Path, str] = {}
    for image, target in zip(images, targets):
        if target.suffix.lower() not in suffixes:
            raise UsageError(f"{option} {target}: {wrong_suffix}")
        key = Path(os.path.abspath(target))
        if key == Path(os.path.abspath(image)):
            raise UsageError(f"{option} {target}: would overwrite the input image")
        if key in seen:
            raise UsageError(f"{option}: {seen[key]} and {image} would both {clash} {target}")
        seen[key] = image
        check_output(target, option)
    return targets


class WireMaskCatch:
    """A trace that keeps the last wire mask the strands method reports (`strand_mask`, then
    `wires` where its branches were judged as wires: the mask the skeleton and the crossings
    come from) and passes every event on to `trace`."""

    def __init__(self, trace=None):
        self.trace, self.mask = trace, None

    def __call__(self, event, **data):
        if event in ("strand_mask", "wires"):
            self.mask = data["mask"]
        if self.trace is not None:
            self.trace(event, **data)


def write_mask(path, mask: np.ndarray, size) -> None:
    """`mask` (bool, at the size the method worked at) as a PNG of `size` (w, h), 255 = wire,
    written as a picture is (`write_picture`: `path` replaced only when the whole file is written)."""
    m = mask.view(np.uint8) * np.uint8(255)
    if (m.shape[1], m.shape[0]) != tuple(size):  # an image found enlarged (`strands.method.working_size`)
        m = np.where(cv2.resize(m, tuple(size), interpolation=cv2.INTER_AREA) > 127, 255, 0).astype(np.uint8)
    write_picture(path, m)


class MaskSource:
    """The `--mask` of each image: None, one file for all, or a `{stem}` pattern."""

    def __init__(self, option: str, where: str | None, max_megapixels: float):
        self.where, self.limit, self.option = where, max_megapixels, option
        self.shared = None
        if where is None:
            return
        _check_pattern(option, where)
        if STEM not in where:
            try:
                self.shared = read_image(where, max_megapixels)
            except InputError as e:
                raise UsageError(f"{option} {e}") from None

    def path_for(self, image) -> Path | None:
        if self.where is None:
            return None
        if STEM in self.where:
            return Path(image).parent / self.where.replace(STEM, _stem(image))
        return Path(self.where)

    def for_image(self, image_path, image):
        """The mask for this image, checked against its size; InputError naming the mask file
        (the caller puts the image's name before it)."""
        if self.where is None:
            return None
        path = self.path_for(image_path)
        try:
            mask = self.shared if self.shared is not None else read_image(path, self.limit)
        except InputError as e:
            raise InputError(f"mask {e}") from None
        if mask.shape[:2] != image.shape[:2]:
            raise InputError(
                f"mask {path}: is {mask.shape[1]}x{mask.shape[0]} px but the image is {image.shape[1]}x{image.shape[0]}"
            )
        return mask


def size_warnings(result, params) -> list[str]:
    """The paper method's windows on an image smaller than one (the strands method has none)."""
    if result.method != "paper":
        return []
    if result.width < params.window_width or result.height < params.window_height:
        return [
            f"{result.width}x{result.height} px is smaller than one {params.window_width}x"
            f"{params.window_height} window: searched as one window clipped to the image"
        ]
    return []


class NoRecording:
    def begin(self, index, path):
        return None

    def discard(self):
        pass

    def close(self, anything=True):
        pass


@contextlib.contextmanager
def json_out(where: str):
    """stdout, or a file that appears under its name only once every line is written."""
    if where == "-":
        yield sys.stdout
        return
    with atomic_path(Path(where)) as tmp, open(tmp, "w") as fh:
        yield fh


def run(
    images, params, method, *, json_to="-", sinks=None, masks=None, pictures=None, wire_masks=None, show=None
) -> int:
    """Detect on every image in turn (see the module docstring). `pictures`, `wire_masks`: a
    target per image or None; `show`: progress and summaries on stderr (None: only on a terminal)."""
    sinks = sinks or NoRecording()
    masks = masks or MaskSource("--mask", None, params.max_megapixels)
    human = progress.wanted(show)
    bar = progress.Progress(len(images), human and len(images) > 1, label="detect", unit="images")
    failed, rec = 0, None
    try:
        with json_out(json_to) as out:
            for index, path in enumerate(images):
                notes = []  # warnings about this image
                try:
                    image = read_image(path, params.max_megapixels, notes)
                    mask = masks.for_image(path, image)
                    rec = sinks.begin(index, path)
                    trace = rec.trace if rec else None
                    if wire_masks:
                        trace = WireMaskCatch(trace)
                    result = detector.detect(
                        image, params, trace, method=method, mask=mask, workspace=memory.workspace()
                    )
                    record = result_record(path, result)
                    notes += size_warnings(result, params)
                    if rec:
                        rec.finish(result)
                    if pictures:
                        drawn = {
                            "tangles": result.tangles,
                            "method": result.method,
                            "warnings": [*result.warnings, *notes],
                        }
                        write_picture(pictures[index], draw_result(image, drawn))
                    if wire_masks:
                        write_mask(wire_masks[index], trace.mask, (result.width, result.height))
                except (InputError, ValueError) as e:
                    msg = str(e) if str(e).startswith(shown(path)) else f"{shown(path)}: {e}"
                    bar.line(f"tangle-viz detect: error: {one_line(msg)}")
                    record = error_record(path, msg)
                    failed += 1
                    if rec:
                        rec.abandon()
                rec = None
                said = list(notes)  # the reader's notes always; the method's (in the JSON) for a person too
                if human and "error" not in record:
                    said += result.warnings
                for note in said:
                    bar.line(one_line(f"tangle-viz detect: warning: {shown(path)}: {note}"))
                if notes and "error" not in record:
                    record["warnings"] = record.get("warnings", []) + notes
                if human and "error" not in record:
                    bar.line(summary_line(str(path), result) + (f" -> {pictures[index]}" if pictures else ""))
                out.write(dumps(record) + "\n")
                out.flush()
                bar.update(index + 1)
                testhook.pause_point(index + 1)
        bar.close()
        sinks.close(anything=failed < len(images))  # the shared recording appears under its name here
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM) or failed: no recording may appear half-written
        if rec:
            rec.abandon()
        sinks.discard()
        raise
    return 1 if failed else 0
