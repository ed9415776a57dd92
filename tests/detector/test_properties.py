"""Property tests: `detector.detect` takes any array and answers with a Result or a ValueError;
the image reader takes any bytes and answers with an image or an InputError; and turning or
mirroring a drawn crossing moves the tangle with it and keeps the same strand on top."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import detector
from detector.common.convert import MIN_SIDE_PX
from tangle_viz.errors import InputError
from tangle_viz.imageio import header_size, read_image
from tangle_viz.scenes import draw

QUICK = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

ANY_DTYPE = st.sampled_from(
    [
        np.uint8,
        np.uint16,
        np.bool_,
        np.int8,
        np.int16,
        np.int32,
        np.int64,
        np.uint32,
        np.float16,
        np.float32,
        np.float64,
        np.complex64,
    ]
)
ANY_SHAPE = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=12)
# half the examples look like images (HxW or HxWxC of an accepted dtype), so detection really runs
IMAGE_DTYPE = st.sampled_from([np.uint8, np.uint16, np.bool_])
SIDE = st.one_of(st.integers(3, 40), st.integers(0, 3))  # mostly usable, sometimes too thin or empty
IMAGE_SHAPE = st.tuples(SIDE, SIDE, st.sampled_from([(), (1,), (3,), (4,), (2,)])).map(lambda t: (t[0], t[1], *t[2]))
ARRAYS = st.one_of(hnp.arrays(IMAGE_DTYPE, IMAGE_SHAPE), hnp.arrays(ANY_DTYPE, ANY_SHAPE))


def _documented_as_accepted(image) -> bool:
    """What `detect`'s docstring (and detector.common.convert) promise to accept."""
    if image.ndim == 3 and image.shape[2] in (1, 3, 4):
        h, w = image.shape[:2]
    elif image.ndim == 2:
        h, w = image.shape
    else:
        return False
    return image.dtype in (np.uint8, np.uint16, np.bool_) and min(h, w) >= MIN_SIDE_PX


@QUICK
@given(ARRAYS)
def test_any_array_gives_a_result_or_a_value_error(image):
    """Accepted arrays give a Result, every other array a ValueError with a message: a
    ValueError from deep inside on an accepted array would be a bug, and fails here."""
    if not _documented_as_accepted(image):
        event("refused")
        with pytest.raises(ValueError, match="image"):
            detector.detect(image)
        return
    event("accepted")
    result = detector.detect(image)
    assert isinstance(result, detector.Result)
    assert (result.height, result.width) == image.shape[:2]
    for t in result.tangles:
        assert 0 <= t.x < image.shape[1] + 1 and 0 <= t.y < image.shape[0] + 1


@QUICK
@given(st.one_of(st.none(), st.integers(), st.text(max_size=5), st.lists(st.lists(st.integers(0, 255)), max_size=4)))
def test_anything_but_an_array_is_a_value_error(thing):
    with pytest.raises(ValueError):
        detector.detect(thing)


def test_accepted_kinds_are_named_in_the_docs():
    """The ValueError is documented: bad shapes and dtypes say what is accepted."""
    with pytest.raises(ValueError, match="HxW"):
        detector.detect(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(ValueError, match="uint8, uint16 or bool"):
        detector.detect(np.zeros((16, 16), np.float32))


PREFIXES = st.sampled_from(
    [
        b"",
        b"\x89PNG\r\n\x1a\n",
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
        b"\xff\xd8",
        b"\xff\xd8\xff\xc0\x00\x11\x08",
        b"BM",
        b"RIFF\x00\x00\x00\x00WEBP",
        b"II*\x00",
    ]
)


@QUICK
@given(prefix=PREFIXES, body=st.binary(max_size=200))
def test_any_bytes_give_an_image_or_an_input_error(tmp_path_factory, prefix, body):
    path = tmp_path_factory.mktemp("bytes") / "file.img"
    path.write_bytes(prefix + body)
    header_size(prefix + body)  # must not raise either
    try:
        img = read_image(path, max_megapixels=1.0)
    except InputError as e:
        assert str(e).startswith(str(path))
        return
    assert isinstance(img, np.ndarray) and img.size > 0


# --- equivariance under the 8 symmetries of the square ----------------------------------------

SIZE = 256  # (SIZE - window) is a multiple of the stride, so the window grid maps onto itself
LAST = SIZE - 1


def _angle(a: float) -> float:
    return a % 180.0


# name -> (image transform, point transform, direction transform); directions in degrees, image
# coordinates (y down), modulo 180
TRANSFORMS = {
    "rot90": (lambda im: cv2.rotate(im, cv2.ROTATE_90_CLOCKWISE), lambda x, y: (LAST - y, x), lambda a: a + 90),
    "rot180": (lambda im: cv2.rotate(im, cv2.ROTATE_180), lambda x, y: (LAST - x, LAST - y), lambda a: a),
    "rot270": (lambda im: cv2.rotate(im, cv2.ROTATE_90_COUNTERCLOCKWISE), lambda x, y: (y, LAST - x), lambda a: a - 90),
    "mirror_lr": (lambda im: cv2.flip(im, 1), lambda x, y: (LAST - x, y), lambda a: -a),
    "mirror_ud": (lambda im: cv2.flip(im, 0), lambda x, y: (x, LAST - y), lambda a: -a),
    "transpose": (lambda im: cv2.transpose(im), lambda x, y: (y, x), lambda a: 90 - a),
}


def _turn(a: float, b: float) -> float:
    """Angle between two undirected directions, 0..90 degrees."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def _strand_on_top(tangle, a: float, b: float) -> str:
    """Which of the two drawn directions (a, b) the detector puts on top: the labelling of
    (over, under) that fits the reported angles better."""
    fits_a = _turn(tangle.over_angle_deg, a) + _turn(tangle.under_angle_deg, b)
    fits_b = _turn(tangle.over_angle_deg, b) + _turn(tangle.under_angle_deg, a)
    return "a" if fits_a < fits_b else "b"


def _nearest(result, x, y):
    assert result.tangles, "no tangle found"
    t = min(result.tangles, key=lambda t: math.hypot(t.x - x, t.y - y))
    return t, math.hypot(t.x - x, t.y - y)


@settings(max_examples=8, deadline=None, derandomize=True)
@given(
    under_angle=st.floats(0, 180, exclude_max=True),
    crossing_angle=st.floats(60, 120),
    cx=st.floats(96, 160),
    cy=st.floats(96, 160),
    transform=st.sampled_from(sorted(TRANSFORMS)),
)
def test_turning_or_mirroring_moves_the_tangle_and_keeps_the_top_strand(under_angle, crossing_angle, cx, cy, transform):
    """Draw strand a, then strand b on top of it; detect on the drawing and on its transform.
    In both, the tangle sits at the crossing (moved by the transform) and b is the one on top."""
    a, b = under_angle, _angle(under_angle + crossing_angle)
    scene = draw.x_crossing(size=(SIZE, SIZE), center=(cx, cy), angles=(a, b), length=200, widths=(14.0, 14.0))
    (truth,) = scene.crossings
    image_of, point_of, direction_of = TRANSFORMS[transform]

    before = detector.detect(scene.image)
    after = detector.detect(image_of(scene.image))

    t0, d0 = _nearest(before, truth.x, truth.y)
    x1, y1 = point_of(truth.x, truth.y)
    t1, d1 = _nearest(after, x1, y1)
    assert d0 < 12 and d1 < 12, (d0, d1)
    # the tangle moved with the image: the detections agree with each other, not only with the truth
    assert math.hypot(*np.subtract(point_of(t0.x, t0.y), (t1.x, t1.y))) < 12
    assert _strand_on_top(t0, a, b) == "b"
    assert _strand_on_top(t1, _angle(direction_of(a)), _angle(direction_of(b))) == "b"
