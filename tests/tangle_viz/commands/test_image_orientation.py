"""A JPEG's EXIF orientation is applied, so images line up with their labels."""

from pathlib import Path

import cv2
import pytest

from tangle_viz.imageio import read_image

MBEST = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "mbest"


@pytest.mark.skipif(not MBEST.exists(), reason="../shared/data/mbest is not here")
def test_rotated_jpeg_matches_its_label():
    # S2 img8 is stored sideways with an orientation tag; its label is upright
    img = read_image(MBEST / "S2" / "images" / "img8.jpg")
    label = cv2.imread(str(MBEST / "S2" / "labels" / "img8.png"), cv2.IMREAD_UNCHANGED)
    raw = cv2.imread(str(MBEST / "S2" / "images" / "img8.jpg"), cv2.IMREAD_UNCHANGED)
    assert raw.shape[:2] != label.shape[:2]  # the case this test is about
    assert img.shape[:2] == label.shape[:2]
