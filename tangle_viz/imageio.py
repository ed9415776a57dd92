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

from tangle_viz.errors import InputError, shown

# Most bytes per pixel of any file we accept (16-bit BGRA, uncompressed), plus room for metadata:
# a bigger file cannot hold an image under the pixel limit, so it is refused before it is read.
MAX_BYTES_PER_PIXEL = 8
METADATA_SLACK_BYTES = 16 << 20


def _stat_error(path, e: OSError) -> InputError:
    if e.errno == errno.ENOENT:
        return InputError(f"{shown(path)}: no such file")
    if e.errno == errno.ENOTDIR:
        return InputError(f"{shown(path)}: no such file (a part of the path is a file, not a folder)")
    return InputError(f"{shown(path)}: cannot open ({(e.strerror or str(e)).lower()})")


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
            raise InputError(f"{shown(path)}: is a directory, not an image")
        if not stat.S_ISREG(st.st_mode):
            kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
            raise InputError(f"{shown(path)}: not a regular file ({kind})")
        if max_bytes is not None and st.st_size > max_bytes:
            raise InputError(
                f"{shown(path)}: file is {st.st_size / 1e6:.0f} MB, too big for an image under the pixel limit"
            )
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)
    except OSError as e:
        raise InputError(f"{shown(path)}: cannot read ({(e.strerror or str(e)).lower()})") from None
    finally:
        os.close(fd)


def header_size(data: bytes) -> tuple[str, int | None, int | None] | None:
    """(format, width, height) from the header of an image, without decoding it.

    Width and height are None when the format is known but its header is cut short or malformed,
    or is one whose size is not read here (AVIF, OpenEXR); None for data in no format recognised
    here (the signatures of OpenCV's decoders). Under a pixel limit, neither reaches the decoder
    (`read_image`)."""
    for kind, magic in _MAGIC:
        if data.startswith(magic) if isinstance(magic, bytes) else magic(data):
            size = _SIZE_READERS.get(kind, lambda _: None)(data)
            return (kind, *size) if size else (kind, None, None)
    return None


def _u(fmt: str, data: bytes, at: int) -> tuple | None:
    """struct.unpack_from, or None when the data ends first."""
    return struct.unpack_from(fmt, data, at) if at + struct.calcsize(fmt) <= len(data) else None


def _png_size(data):
    return _u(">II", data, 16) if data[12:16] == b"IHDR" else None


def _bmp_size(data):
    header = _u("<I", data, 14)
    if header == (12,):  # OS/2 1.x BITMAPCOREHEADER: 16-bit unsigned width and height
        return _u("<HH", data, 18)
    wh = _u("<ii", data, 18)
    return (abs(wh[0]), abs(wh[1])) if wh else None  # negative height = rows stored top-down


def _gif_size(data):
    """The logical screen, or a frame reaching beyond it (the decoder allocates both)."""
    screen = _u("<HH", data, 6)
    if not screen or len(data) < 13:
        return None
    w, h = screen
    i = 13 + (3 << ((data[10] & 7) + 1) if data[10] & 0x80 else 0)
    while i < len(data) and data[i] != 0x3B:  # trailer
        if data[i] == 0x2C:  # image descriptor: left, top, width, height, flags
            frame = _u("<HHHHB", data, i + 1)
            if not frame:
                break
            w, h = max(w, frame[0] + frame[2]), max(h, frame[1] + frame[3])
            i += 10 + (3 << ((frame[4] & 7) + 1) if frame[4] & 0x80 else 0) + 1  # + LZW code size
        elif data[i] == 0x21:  # extension: label, then sub-blocks
            i += 2
        else:
            return None  # not a block: a frame could hide behind it
        while i < len(data) and data[i]:  # sub-blocks, each led by its length, up to an empty one
            i += 1 + data[i]
        i += 1
    return w, h


def _webp_size(data):
    chunk = data[12:16]
    if chunk == b"VP8 " and data[23:26] == b"\x9d\x01\x2a":  # lossy: after the frame tag and start code
        wh = _u("<HH", data, 26)
        return (wh[0] & 0x3FFF, wh[1] & 0x3FFF) if wh else None
    if chunk == b"VP8L" and data[20:21] == b"\x2f":  # lossless: 14 bits each, minus one
        bits = _u("<I", data, 21)
        return ((bits[0] & 0x3FFF) + 1, ((bits[0] >> 14) & 0x3FFF) + 1) if bits else None
    if chunk == b"VP8X" and len(data) >= 30:  # extended: the canvas, 24 bits each, minus one
        return 1 + int.from_bytes(data[24:27], "little"), 1 + int.from_bytes(data[27:30], "little")
    return None


def _tiff_size(data):
    """The largest width and height over the chain of image directories (tags 256 and 257)."""
    order = "<" if data[:2] == b"II" else ">"
    at, seen, w, h = _u(order + "I", data, 4), set(), None, None
    at = at[0] if at else 0
    while at and at not in seen and len(seen) < 1000:
        seen.add(at)
        count = _u(order + "H", data, at)
        if not count:
            return None
        for k in range(count[0]):
            entry = _u(order + "HHI4s", data, at + 2 + 12 * k)
            if not entry:
                return None
            tag, kind, _, value = entry
            if tag in (256, 257):
                v = struct.unpack(order + ("H" if kind == 3 else "I"), value[: 2 if kind == 3 else 4])[0]
                w, h = (max(w or 0, v), h) if tag == 256 else (w, max(h or 0, v))
        nxt = _u(order + "I", data, at + 2 + 12 * count[0])
        at = nxt[0] if nxt else 0
    return (w, h) if w is not None and h is not None else None


# start-of-frame markers (baseline, progressive, lossless, ...) carry the frame size; C4, C8 and
# CC are other segments that share the range
_JPEG_SOF = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Walk the JPEG segments up to the first start-of-frame marker. Stray bytes between
    segments are skipped up to the next 0xFF, as libjpeg does (with a warning)."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            i = data.find(b"\xff", i)
            if i < 0:
                return None
            continue
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x00, 0x01) or 0xD0 <= marker <= 0xD8:  # no length (FF 00 is no marker: libjpeg skips it)
            i += 2
            continue
        if marker in _JPEG_SOF:
            hw = _u(">HH", data, i + 5)
            return (hw[1], hw[0]) if hw else None
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        i += 2 + struct.unpack(">H", data[i + 2 : i + 4])[0]
    return None


_PNM_TOKEN = re.compile(rb"(?:\s|#[^\n]*\n?)*(\d+)")


def _pnm_size(data):
    """Netpbm (P1-P6, PF/Pf: width and height after the magic, comments allowed; P7: WIDTH and
    HEIGHT lines)."""
    if data[:2] == b"P7":
        head = data[: data.find(b"ENDHDR")] if b"ENDHDR" in data[:4096] else b""
        w, h = re.search(rb"\nWIDTH\s+(\d+)", head), re.search(rb"\nHEIGHT\s+(\d+)", head)
        return (int(w.group(1)), int(h.group(1))) if w and h else None
    w = _PNM_TOKEN.match(data, 2)
    h = w and _PNM_TOKEN.match(data, w.end())
    return (int(w.group(1)), int(h.group(1))) if h else None


def _jpeg2000_size(data):
    """The reference grid less its offset, from the SIZ segment after the start of the
    codestream: the file's start, or in a JP2 file the contiguous-codestream box (boxes walked)."""
    at, i = (0 if data.startswith(b"\xff\x4f\xff\x51") else None), 0
    while at is None and i + 8 <= len(data):
        length, kind = struct.unpack_from(">I4s", data, i)
        head = 8
        if length == 1:  # a 64-bit length follows
            length, head = (_u(">Q", data, i + 8) or (0,))[0], 16
        elif length == 0:  # up to the end of the file
            length = len(data) - i
        if kind == b"jp2c":
            at = i + head
        elif length < head:
            return None
        i += length
    siz = _u(">HHIIII", data, at + 4) if at is not None and data[at : at + 4] == b"\xff\x4f\xff\x51" else None
    return (max(0, siz[2] - siz[4]), max(0, siz[3] - siz[5])) if siz else None  # Lsiz Rsiz Xsiz Ysiz XOsiz YOsiz


def _hdr_size(data):
    """Radiance: header lines, an empty line, then '-Y height +X width' (the one layout OpenCV reads)."""
    m = re.search(rb"\n\n-Y (\d+) \+X (\d+)", data[:65536])
    return (int(m.group(2)), int(m.group(1))) if m else None


def _is_avif(data):
    return data[4:8] == b"ftyp" and data[8:12] in (b"avif", b"avis")


# every signature OpenCV's decoders accept (imgcodecs: m_signature / checkSignature of each)
_MAGIC = [
    ("PNG", b"\x89PNG\r\n\x1a\n"),
    ("JPEG", b"\xff\xd8"),
    ("BMP", b"BM"),
    ("GIF", b"GIF8"),
    ("WebP", lambda d: d[:4] == b"RIFF" and d[8:12] == b"WEBP"),
    ("TIFF", b"II*\x00"),
    ("TIFF", b"MM\x00*"),
    ("BigTIFF", b"II+\x00"),
    ("BigTIFF", b"MM\x00+"),
    ("PNM", lambda d: len(d) > 2 and d[0:1] == b"P" and d[1:2] in b"1234567Ff" and d[2:3].isspace()),
    ("Sun raster", b"\x59\xa6\x6a\x95"),
    ("JPEG 2000", b"\x00\x00\x00\x0cjP  \r\n\x87\n"),
    ("JPEG 2000", b"\xff\x4f\xff\x51"),
    ("AVIF", _is_avif),
    ("Radiance HDR", b"#?RADIANCE"),
    ("Radiance HDR", b"#?RGBE"),
    ("OpenEXR", b"\x76\x2f\x31\x01"),
]
_SIZE_READERS = {
    "PNG": _png_size,
    "JPEG": _jpeg_size,
    "BMP": _bmp_size,
    "GIF": _gif_size,
    "WebP": _webp_size,
    "TIFF": _tiff_size,
    "PNM": _pnm_size,
    "Sun raster": lambda d: _u(">II", d, 4),
    "JPEG 2000": _jpeg2000_size,
    "Radiance HDR": _hdr_size,
}


def _pixel_limit_error(path, w: int, h: int, max_megapixels: float) -> InputError:
    return InputError(
        f"{shown(path)}: image is {w}x{h} = {w * h / 1e6:.1f} Mpx, above the limit of "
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


def _undecodable(path, kind: str, data: bytes, note: str = "") -> InputError:
    """The error for an image of format `kind` that cannot be decoded, naming the likely cause:
    a file cut short lacks its closing marker."""
    if kind == "PNG" and b"IEND" not in data[-16:]:
        return InputError(f"{shown(path)}: truncated PNG (no IEND chunk at the end)")
    if kind == "JPEG" and b"\xff\xd9" not in data[-16:]:
        return InputError(f"{shown(path)}: truncated JPEG (no end-of-image marker)")
    return InputError(f"{shown(path)}: truncated or corrupt {kind}" + (f" ({note})" if note else ""))


def read_image(path, max_megapixels: float | None = None, warnings: list | None = None) -> np.ndarray:
    """Decode the image at `path` as is (8/16-bit, gray/BGR/BGRA); InputError when it can't be.

    With `max_megapixels`, nothing is decoded before its size is read from the header
    (`header_size`) and found within the limit: a small file that would inflate to gigabytes is
    refused in microseconds, and an image whose size cannot be read (cut short, or a format
    not sized here) is refused rather than decoded blind. Decoder complaints about an image
    that still decodes go to `warnings`.
    """
    max_bytes = None
    if max_megapixels is not None:
        max_bytes = int(max_megapixels * 1e6 * MAX_BYTES_PER_PIXEL) + METADATA_SLACK_BYTES
    data = _read_regular_file(path, max_bytes)
    if not data:
        raise InputError(f"{shown(path)}: empty file (0 bytes)")
    kind, w, h = header_size(data) or (None, None, None)
    if max_megapixels is not None:
        if kind is None:
            raise InputError(f"{shown(path)}: not an image (no PNG, JPEG, BMP, GIF, WebP, TIFF or PNM header)")
        if w is None and kind in _SIZE_READERS:
            raise _undecodable(path, kind, data, "no image size in its header")
        if w is None:
            raise InputError(
                f"{shown(path)}: {kind} image, whose size is not read before decoding: refused under the pixel "
                "limit (convert it to PNG)"
            )
        if w * h > max_megapixels * 1e6:
            raise _pixel_limit_error(path, w, h, max_megapixels)
    # JPEGs are 8-bit without alpha: decode them as colour, which applies the EXIF orientation
    # (a camera's portrait photo is stored sideways); everything else exactly as stored
    flags = cv2.IMREAD_COLOR if kind == "JPEG" else cv2.IMREAD_UNCHANGED
    said: list[str] = []
    with _quiet_stderr(said):
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    note = _decoder_note(said[0] if said else "")
    if img is None:
        if kind:
            raise _undecodable(path, kind, data, note)
        raise InputError(f"{shown(path)}: not an image OpenCV can decode")
    if kind == "JPEG" and "premature end" in note:  # libjpeg pads a cut-off scan with grey
        raise InputError(f"{shown(path)}: truncated or corrupt JPEG ({note})")
    if max_megapixels is not None and img.shape[0] * img.shape[1] > max_megapixels * 1e6:
        raise _pixel_limit_error(path, img.shape[1], img.shape[0], max_megapixels)
    if note and warnings is not None:
        warnings.append(f"decoder: {note}")
    return img


def output_target(path) -> tuple[Path, bool]:
    """Where the output named `path` goes, and whether it is written there directly.

    A regular file, or a new name, is replaced atomically (a temporary file beside it, renamed
    over it when complete); through a symbolic link, the link's target is (the link stays a
    link). A character device (/dev/null, a terminal) or a FIFO is written directly: nothing is
    created or renamed. Anything else (a directory, a socket, a block device) is never
    replaced: InputError."""
    if str(path) == "-":
        raise InputError("-: this output cannot go to stdout; name a file")
    try:
        mode = os.stat(path).st_mode  # through symbolic links
    except FileNotFoundError:
        return Path(os.path.realpath(path)), False  # new (a dangling link: its target is created)
    except OSError as e:
        raise InputError(f"{shown(path)}: cannot write ({(e.strerror or str(e)).lower()})") from None
    if stat.S_ISREG(mode):
        return Path(os.path.realpath(path)), False
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return Path(path), True
    kind = "a directory" if stat.S_ISDIR(mode) else "a socket" if stat.S_ISSOCK(mode) else "a block device"
    raise InputError(f"{shown(path)}: is {kind}, not a file to write (not replaced)")


class Output:
    """One output being written (see `output_target`): write to `path`, then `commit()` renames
    it into place, or `discard()` removes it (both do nothing for a direct output).

    `unnamed`: where the system allows (Linux O_TMPFILE), a regular file is written with no name
    (`path` is /proc/self/fd/N) and linked into place by `commit`: a process killed while writing
    it, even by SIGKILL, leaves nothing behind (a long recording); elsewhere a `.NAME.*.tmp`."""

    def __init__(self, name, unnamed: bool = False):
        self.name = name
        self.target, self.direct = output_target(name)
        self.path, self.fd, self.unnamed = self.target, None, False
        if self.direct:
            return
        self.target.parent.mkdir(parents=True, exist_ok=True)
        if unnamed:
            try:
                self.fd = os.open(self.target.parent, os.O_TMPFILE | os.O_WRONLY | os.O_CLOEXEC, 0o600)
                self.path, self.unnamed = Path(f"/proc/self/fd/{self.fd}"), True
                return
            except (AttributeError, OSError):
                self.fd = None  # no unnamed files here: a named temporary one
        fd, tmp = tempfile.mkstemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=self.target.parent)
        os.close(fd)
        self.path = Path(tmp)
        try:
            os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes it private; the result is an ordinary file
        except BaseException:
            self.discard()
            raise

    def commit(self) -> None:
        if self.direct:
            return
        if not self.unnamed:
            os.replace(self.path, self.target)
            return
        os.fchmod(self.fd, 0o666 & ~current_umask())
        tmp = self.target.parent / f".{self.target.name}.{os.getpid()}.{self.fd}.tmp"  # named for a moment
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)  # os.link cannot follow /proc/self/fd/N: linkat(AT_SYMLINK_FOLLOW)
        if libc.linkat(-100, os.fsencode(str(self.path)), -100, os.fsencode(str(tmp)), 0x400) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err), str(self.name))
        try:
            os.replace(tmp, self.target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        self._close()

    def discard(self) -> None:
        if self.direct:
            return
        if self.unnamed:
            self._close()
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)

    def _close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


@contextlib.contextmanager
def atomic_path(path):
    """Yield the path to write the output `path` to (`Output`): it appears under its name only
    if the block completes, and no temporary file stays either way."""
    out = Output(path)
    try:
        yield out.path
        out.commit()
    except OSError as e:  # a write failed (disk full, ...): name the output, not its temporary file
        if e.filename not in (None, str(out.path)):
            raise
        raise OSError(e.errno, e.strerror, str(path)) from None
    finally:
        out.discard()  # after a commit, nothing is left to remove


def current_umask() -> int:
    """The process umask (reading it means setting it, so it is put straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text_atomic(path, text: str) -> None:
    """`text` into the output `path` (`atomic_path`), or onto stdout for '-'."""
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path, obj) -> None:
    """`obj` as indented JSON (and a newline), replacing `path` only when complete. Streamed:
    json.dumps with an indent joins hundreds of thousands of small strings (about 15 MB for an
    evaluation of 1000 images, whose text is 1.5 MB), json.dump writes them as they come. '-': stdout."""
    if str(path) == "-":
        json.dump(obj, sys.stdout, indent=1)
        print(flush=True)
        return
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1)
            f.write("\n")
