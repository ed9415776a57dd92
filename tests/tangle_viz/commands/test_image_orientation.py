"""A JPEG's EXIF orientation is applied, so images line up with their labels."""

import cv2

from helpers import MBEST, needs_mbest
from tangle_viz.imageio import read_image


@needs_mbest
def test_rotated_jpeg_matches_its_label():
    # S2 img8 is stored sideways with an orientation tag; its label is upright
    img = read_image(MBEST / "S2" / "images" / "img8.jpg")
    label = cv2.imread(str(MBEST / "S2" / "labels" / "img8.png"), cv2.IMREAD_UNCHANGED)
    raw = cv2.imread(str(MBEST / "S2" / "images" / "img8.jpg"), cv2.IMREAD_UNCHANGED)
    assert raw.shape[:2] != label.shape[:2]  # the case this test is about
    assert img.shape[:2] == label.shape[:2]
