"""Reading images with clear one-line errors, and writing files atomically."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import stat
import struct
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from tangle_viz.errors import InputError

# Most bytes per pixel of any file we accept (16-bit BGRA, uncompressed), plus room for metadata:
# a bigger file cannot hold an image under the pixel limit, so it is refused before it is read.
MAX_BYTES_PER_PIXEL = 8
METADATA_SLACK_BYTES = 16 << 20


def _stat_error(path, e: OSError) -> InputError:
    if e.errno == errno.ENOENT:
        return InputError(f"{path}: no such file")
    if e.errno == errno.ENOTDIR:
        return InputError(f"{path}: no such file (a part of the path is a file, not a folder)")
    return InputError(f"{path}: cannot open ({(e.strerror or str(e)).lower()})")


def _read_regular_file(path, max_bytes: int | None) -> bytes:
    """The bytes of the regular file at `path`; InputError for anything else.

    Opened non-blocking and checked with fstat, so a FIFO or a device is refused rather than
    waited on (and nothing can swap the file between the check and the read)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise _stat_error(path, e) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{path}: is a directory, not an image")
        if not stat.S_ISREG(st.st_mode):
            kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
            raise InputError(f"{path}: not a regular file ({kind})")
        if max_bytes is not None and st.st_size > max_bytes:
            raise InputError(f"{path}: file is {st.st_size / 1e6:.0f} MB, too big for an image under the pixel limit")
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({(e.strerror or str(e)).lower()})") from None
    finally:
        os.close(fd)


def header_size(data: bytes) -> tuple[str, int, int] | None:
    """(format, width, height) from a PNG, JPEG or BMP header, without decoding; else None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return "PNG", w, h
    if data[:2] == b"BM" and len(data) >= 26:
        w, h = struct.unpack("<ii", data[18:26])
        return "BMP", abs(w), abs(h)  # negative height = rows stored top-down
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    return None


# start-of-frame markers (baseline, progressive, lossless, ...) carry the frame size; C4, C8 and
# CC are other segments that share the range
_JPEG_SOF = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_size(data: bytes) -> tuple[str, int, int] | None:
    """Walk the JPEG segments up to the first start-of-frame marker."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None  # not a marker where one must be: let the decoder judge
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            i += 2
            continue
        if marker in _JPEG_SOF and i + 9 <= len(data):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return "JPEG", w, h
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        i += 2 + struct.unpack(">H", data[i + 2 : i + 4])[0]
    return None


def _pixel_limit_error(path, w: int, h: int, max_megapixels: float) -> InputError:
    return InputError(
        f"{path}: image is {w}x{h} = {w * h / 1e6:.1f} Mpx, above the limit of "
        f"{max_megapixels:g} Mpx (raise it with --set max_megapixels=N)"
    )


@contextlib.contextmanager
def _quiet_stderr(out: list):
    """Send what C libraries write to fd 2 (libpng, libjpeg, OpenCV's log) into `out`.

    Their warnings would otherwise appear on the user's stderr next to our own one-line error;
    we turn the useful part of them into that message instead."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to keep clean
        out.append("")
        yield
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            out.append(sink.read().decode("utf-8", "replace"))


_OPENCV_LOG_PREFIX = re.compile(r"^\[\s*\w+:\S+\]\s+global\s+\S+\s+(\S+\s+)?")


def _decoder_note(text: str) -> str:
    """The first thing the decoder complained about, as a short phrase ('' for nothing)."""
    for line in text.splitlines():
        line = _OPENCV_LOG_PREFIX.sub("", line.strip()).strip()
        if line and "OpenCV(" not in line:  # an internal assertion's source path says nothing to a user
            return line if len(line) <= 120 else line[:117] + "..."
    return ""


def read_image(path, max_megapixels: float | None = None, warnings: list | None = None) -> np.ndarray:
    """Decode the image at `path` as is (8/16-bit, gray/BGR/BGRA); InputError when it can't be.

    Above `max_megapixels` the image is refused; for PNG, JPEG and BMP this is decided from
    the header, before anything is decoded (so a small file that would inflate to gigabytes is
    never decoded). Decoder complaints about an image that still decodes go to `warnings`.
    """
    max_bytes = None
    if max_megapixels is not None:
        max_bytes = int(max_megapixels * 1e6 * MAX_BYTES_PER_PIXEL) + METADATA_SLACK_BYTES
    data = _read_regular_file(path, max_bytes)
    if not data:
        raise InputError(f"{path}: empty file (0 bytes)")
    header = header_size(data)
    if header and max_megapixels is not None and header[1] * header[2] > max_megapixels * 1e6:
        raise _pixel_limit_error(path, header[1], header[2], max_megapixels)
    kind = header[0] if header else None
    # JPEGs are 8-bit without alpha: decode them as colour, which applies the EXIF orientation
    # (a camera's portrait photo is stored sideways); everything else exactly as stored
    flags = cv2.IMREAD_COLOR if kind == "JPEG" else cv2.IMREAD_UNCHANGED
    said: list[str] = []
    with _quiet_stderr(said):
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    note = _decoder_note(said[0] if said else "")
    if img is None:  # name the likely cause: a file cut short lacks its closing marker
        if kind == "PNG" and b"IEND" not in data[-16:]:
            raise InputError(f"{path}: truncated PNG (no IEND chunk at the end)")
        if kind == "JPEG" and b"\xff\xd9" not in data[-16:]:
            raise InputError(f"{path}: truncated JPEG (no end-of-image marker)")
        if kind:
            raise InputError(f"{path}: truncated or corrupt {kind}" + (f" ({note})" if note else ""))
        raise InputError(f"{path}: not an image OpenCV can decode")
    if kind == "JPEG" and "premature end" in note:  # libjpeg pads a cut-off scan with grey
        raise InputError(f"{path}: truncated or corrupt JPEG ({note})")
    if max_megapixels is not None and img.shape[0] * img.shape[1] > max_megapixels * 1e6:
        raise _pixel_limit_error(path, img.shape[1], img.shape[0], max_megapixels)
    if note and warnings is not None:
        warnings.append(f"decoder: {note}")
    return img


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside `path`; it replaces `path` only if the block completes."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes it private; the result is an ordinary file
        yield Path(tmp)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def current_umask() -> int:
    """The process umask (reading it means setting it, so it is put straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text_atomic(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path, obj) -> None:
    """`obj` as indented JSON (and a newline), replacing `path` only when complete. Streamed:
    json.dumps with an indent joins hundreds of thousands of small strings (about 15 MB for an
    evaluation of 1000 images, whose text is 1.5 MB), json.dump writes them as they come."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1)
            f.write("\n")
