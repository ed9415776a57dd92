"""One pixel limit (`max_megapixels`) for every image a command reads: detect's images and
masks, eval's images, label images and masks. The size is read from the header and a file
claiming too many pixels is refused before anything is decoded: the tests make every decoder
fail (cv2.imdecode and cv2.imread raise), so a refusal that came from a decode would show.

The files are tiny crafted headers claiming huge sizes (decoding them took gigabytes)."""

from __future__ import annotations

import json
import struct
import zlib

import cv2
import numpy as np
import pytest

from helpers import write_labelled_set
from tangle_viz import cli
from tangle_viz.imageio import header_size, read_image

SMALL = np.full((48, 64, 3), 90, np.uint8)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_claiming(w: int, h: int, color_type: int = 0) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, 8, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", zlib.compress(b"\0" * (1 + w)))


def jpeg_with_stray_byte(w: int, h: int) -> bytes:
    """A real JPEG, its frame size rewritten, and one stray byte between two segments before the
    frame header (libjpeg skips it with a warning and decodes the claimed size)."""
    data = cv2.imencode(".jpg", SMALL)[1].tobytes()
    i = data.index(b"\xff\xc0")
    data = data[: i + 5] + struct.pack(">HH", h, w) + data[i + 9 :]
    return data[:i] + b"\x00" + data[i:]


def jpeg_hiding_its_frame(w: int, h: int) -> bytes:
    """FF 00 before the frame header: libjpeg skips those bytes and decodes the real frame (w x h).
    Read as a segment instead, the next two bytes are a "length" that jumps over the frame into
    an APP1 segment, which libjpeg skips whole, onto a decoy frame of 8x8."""
    data = cv2.imencode(".jpg", SMALL)[1].tobytes()
    i = data.index(b"\xff\xc0")
    end = i + 2 + struct.unpack(">H", data[i + 2 : i + 4])[0]
    real = data[i : i + 5] + struct.pack(">HH", h, w) + data[i + 9 : end]
    decoy = real[:5] + struct.pack(">HH", 8, 8) + real[9:]
    jump = b"\xff\x00" + struct.pack(">H", 2 + len(real) + 4)
    app1 = b"\xff\xe1" + struct.pack(">H", 2 + len(decoy)) + decoy
    return data[:i] + jump + real + app1 + data[end:]


def webp_lossless(w: int, h: int) -> bytes:
    data = bytearray(cv2.imencode(".webp", SMALL, [cv2.IMWRITE_WEBP_QUALITY, 101])[1].tobytes())
    assert data[12:16] == b"VP8L"
    bits = struct.unpack_from("<I", data, 21)[0] & ~((1 << 28) - 1)
    struct.pack_into("<I", data, 21, bits | (w - 1) | (h - 1) << 14)
    return bytes(data)


def webp_lossy(w: int, h: int) -> bytes:
    data = bytearray(cv2.imencode(".webp", SMALL, [cv2.IMWRITE_WEBP_QUALITY, 80])[1].tobytes())
    assert data[12:16] == b"VP8 "
    struct.pack_into("<HH", data, 26, w, h)
    return bytes(data)


def webp_extended(w: int, h: int) -> bytes:
    vp8x = b"VP8X" + struct.pack("<I", 10) + bytes(4) + (w - 1).to_bytes(3, "little") + (h - 1).to_bytes(3, "little")
    body = b"WEBP" + vp8x + webp_lossless(64, 48)[12:]
    return b"RIFF" + struct.pack("<I", len(body)) + body


def gif_screen(w: int, h: int, frame: tuple[int, int] = (1, 1)) -> bytes:
    screen = b"GIF89a" + struct.pack("<HHBBB", w, h, 0x80, 0, 0) + bytes(6)  # 2-colour global table
    image = b"\x2c" + struct.pack("<HHHHB", 0, 0, *frame, 0) + b"\x02\x02\x44\x01\x00"
    return screen + image + b"\x3b"


def tiff_claiming(w: int, h: int) -> bytes:
    data = bytearray(cv2.imencode(".tiff", SMALL)[1].tobytes())
    order = "<" if data[:2] == b"II" else ">"
    at = struct.unpack_from(order + "I", data, 4)[0]
    for k in range(struct.unpack_from(order + "H", data, at)[0]):
        e = at + 2 + 12 * k
        tag, kind = struct.unpack_from(order + "HH", data, e)
        if tag in (256, 257):
            struct.pack_into(order + ("H" if kind == 3 else "I"), data, e + 8, w if tag == 256 else h)
    return bytes(data)


def os2_bmp(w: int, h: int, pixels: bool = True) -> bytes:
    """An OS/2 1.x bitmap: a 12-byte header with 16-bit width and height, 24-bit pixels (a
    real one, or only the header)."""
    pixels = bytes((3 * w + 3) // 4 * 4 * h if pixels else 4)
    core = struct.pack("<IHHHH", 12, w, h, 1, 24)
    return b"BM" + struct.pack("<IHHI", 26 + len(pixels), 0, 0, 26) + core + pixels


def jpeg2000_claiming(w: int, h: int) -> bytes:
    """A real JP2 file, the reference grid in its codestream's SIZ segment rewritten."""
    data = bytearray(cv2.imencode(".jp2", SMALL)[1].tobytes())
    at = data.index(b"\xff\x4f\xff\x51")
    struct.pack_into(">II", data, at + 8, w, h)
    return bytes(data)


BOMBS = {
    "stray.jpg": (jpeg_with_stray_byte, 20000, 20000),
    "hidden.jpg": (jpeg_hiding_its_frame, 20000, 20000),
    "lossless.webp": (webp_lossless, 16000, 16000),
    "lossy.webp": (webp_lossy, 16000, 16000),
    "extended.webp": (webp_extended, 16000, 16000),
    "screen.gif": (gif_screen, 20000, 20000),
    "big.tiff": (tiff_claiming, 20000, 20000),
    "big.bmp": (lambda w, h: os2_bmp(w, h, pixels=False), 60000, 60000),
    "big.pgm": (lambda w, h: b"P5\n# a comment\n%d %d\n255\n" % (w, h) + bytes(64), 20000, 20000),
    "big.jp2": (jpeg2000_claiming, 20000, 20000),
    "sky.hdr": (lambda w, h: b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y %d +X %d\n" % (h, w) + bytes(64), 30000, 20000),
}


@pytest.fixture
def no_decoding(monkeypatch):
    """Every OpenCV decoder raises: what passes must have been refused from its header."""

    def refuse(*args, **kwargs):
        raise AssertionError("decoded")

    monkeypatch.setattr(cv2, "imdecode", refuse)
    monkeypatch.setattr(cv2, "imread", refuse)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("name", BOMBS)
def test_header_gives_the_claimed_size(name):
    make, w, h = BOMBS[name]
    assert header_size(make(w, h))[1:] == (w, h)


@pytest.mark.parametrize("name", BOMBS)
def test_detect_refuses_a_bomb_before_decoding(name, tmp_path, capsys, no_decoding):
    make, w, h = BOMBS[name]
    path = tmp_path / name
    path.write_bytes(make(w, h))
    assert cli.main(["detect", str(path)]) == 1
    line = one_error_line(capsys)
    assert f"{path}: image is {w}x{h}" in line and "above the limit of 50 Mpx" in line


def test_gif_frame_beyond_its_screen_is_sized_by_the_frame(tmp_path):
    assert header_size(gif_screen(10, 10, frame=(30000, 20000)))[1:] == (30000, 20000)


@pytest.mark.parametrize("ext", ".png .jpg .bmp .gif .webp .tiff .ppm .pfm .ras .jp2 .hdr".split())
def test_real_images_of_every_sized_format_are_read(tmp_path, ext):
    path = tmp_path / f"x{ext}"
    path.write_bytes(cv2.imencode(ext, SMALL)[1].tobytes())
    assert header_size(path.read_bytes())[1:] == (64, 48)
    assert read_image(path, 50).shape[:2] == (48, 64)


def test_os2_bitmap_is_read_with_16_bit_sizes(tmp_path):
    """Its 16-bit width and height were read as 32-bit: 100x80 was refused as 5242980x1572865."""
    path = tmp_path / "os2.bmp"
    path.write_bytes(os2_bmp(100, 80))
    assert read_image(path, 50).shape[:2] == (80, 100)


def test_format_not_sized_is_refused_under_a_limit(tmp_path, capsys, no_decoding):
    path = tmp_path / "photo.avif"
    path.write_bytes(b"\0\0\0\x1cftypavif" + bytes(64))
    assert cli.main(["detect", str(path)]) == 1
    assert f"{path}: AVIF image, whose size is not read before decoding" in one_error_line(capsys)


def test_eval_refuses_a_bomb_image(tmp_path, capsys, no_decoding, x_crossing):
    write_labelled_set(tmp_path / "set", [x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0))])
    (tmp_path / "set" / "img0000.png").write_bytes(png_claiming(20000, 20000))
    assert cli.main(["eval", str(tmp_path / "set"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "img0000.png: image is 20000x20000" in err and "Traceback" not in err


def test_eval_refuses_a_bomb_label_image(tmp_path, capsys, no_decoding):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    (tmp_path / "images" / "0.png").write_bytes(png_claiming(100, 100))
    (tmp_path / "labels" / "0.png").write_bytes(png_claiming(20000, 20000))
    assert cli.main(["eval", str(tmp_path), "--no-progress"]) == 2
    line = one_error_line(capsys)
    assert f"{tmp_path / 'labels' / '0.png'}: image is 20000x20000" in line


def test_eval_refuses_a_bomb_mask(tmp_path, capsys, no_decoding):
    (tmp_path / "a.png").write_bytes(png_claiming(100, 100))
    (tmp_path / "a_mask_0.png").write_bytes(png_claiming(20000, 20000))
    assert cli.main(["eval", str(tmp_path), "--no-progress", "--json", str(tmp_path / "r.json")]) == 1
    (row,) = json.loads((tmp_path / "r.json").read_text())["rows"]
    assert "a_mask_0.png: image is 20000x20000" in row["error"]
    assert "above the limit" in capsys.readouterr().err


def test_compare_refuses_a_bomb(tmp_path, capsys, no_decoding):
    path = tmp_path / "x.jpg"
    path.write_bytes(jpeg_with_stray_byte(20000, 20000))
    (tmp_path / "p.toml").write_text("[params]\n")
    config = ["--config", str(tmp_path / "p.toml")] * 2
    assert cli.main(["compare", str(path), *config, "--save", str(tmp_path / "c.rrd")]) == 1
    assert "image is 20000x20000" in one_error_line(capsys)
