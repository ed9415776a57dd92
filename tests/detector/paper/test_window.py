"""Section V.A: the sliding window in raster-scan order."""

import math

import pytest

from detector.paper.window import diagonal, window_boxes


def test_raster_order_left_to_right_then_top_to_bottom():
    boxes = window_boxes(100, 60, 40, 30, 20)
    xs = sorted({b[0] for b in boxes})
    ys = sorted({b[1] for b in boxes})
    assert xs == [0, 20, 40, 60] and ys == [0, 20, 30]
    assert boxes == [(x, y, x + 40, y + 30) for y in ys for x in xs]


def test_windows_overlap_when_stride_is_smaller():
    boxes = window_boxes(128, 64, 64, 64, 32)
    assert boxes == [(0, 0, 64, 64), (32, 0, 96, 64), (64, 0, 128, 64)]
    a, b = boxes[0], boxes[1]
    assert a[2] - b[0] == 32  # consecutive windows share half their width


def test_stride_equal_to_size_tiles_without_overlap():
    boxes = window_boxes(96, 64, 32, 32, 32)
    assert len(boxes) == 6
    covered = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in boxes)
    assert covered == 96 * 64


@pytest.mark.parametrize(
    "width,height,win,stride", [(100, 70, 32, 32), (101, 64, 64, 32), (640, 480, 64, 48), (77, 91, 20, 7)]
)
def test_last_window_of_each_row_and_column_touches_the_border(width, height, win, stride):
    boxes = window_boxes(width, height, win, win, stride)
    assert max(b[2] for b in boxes) == width
    assert max(b[3] for b in boxes) == height
    for x0, y0, x1, y1 in boxes:
        assert 0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height
        assert (x1 - x0, y1 - y0) == (win, win)  # moved back, not cut short
    # every pixel is covered
    covered = [[False] * width for _ in range(height)]
    for x0, y0, x1, y1 in boxes:
        for y in range(y0, y1):
            covered[y][x0:x1] = [True] * (x1 - x0)
    assert all(all(r) for r in covered)
    # every row of windows ends flush with the right border, in order
    rows = {}
    for b in boxes:
        rows.setdefault(b[1], []).append(b)
    for row in rows.values():
        assert [b[0] for b in row] == sorted(b[0] for b in row)
        assert row[-1][2] == width


def test_image_smaller_than_the_window_gets_one_clipped_window():
    assert window_boxes(20, 10, 64, 64, 32) == [(0, 0, 20, 10)]
    assert window_boxes(64, 64, 64, 64, 32) == [(0, 0, 64, 64)]
    # smaller in one direction only: one row, clipped in height
    assert window_boxes(100, 10, 64, 64, 32) == [(0, 0, 64, 10), (32, 0, 96, 10), (36, 0, 100, 10)]


def test_diagonal():
    assert diagonal((0, 0, 3, 4)) == 5.0
    assert diagonal((10, 20, 74, 84)) == pytest.approx(64 * math.sqrt(2))
