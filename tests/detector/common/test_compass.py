"""Section IV, Table 1: the eight Robinson compass masks and their edge maps."""

import math

import numpy as np
import pytest

from detector.common.compass import DIRECTIONS, MASKS, MAX_RESPONSE, edge_map, edge_maps, robinson_masks, rotate45

# Table 1 as printed in the paper, except E: the paper prints its last row as `1 1 -2`,
# which is no rotation of N and not the negative of W; `1 0 -1` is (see PRINTED_E below).
TABLE_1 = {
    "N": [[-1, -2, -1], [0, 0, 0], [1, 2, 1]],
    "S": [[1, 2, 1], [0, 0, 0], [-1, -2, -1]],
    "E": [[1, 0, -1], [2, 0, -2], [1, 0, -1]],
    "W": [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]],
    "NE": [[0, -1, -2], [1, 0, -1], [2, 1, 0]],
    "NW": [[-2, -1, 0], [-1, 0, 1], [0, 1, 2]],
    "SE": [[2, 1, 0], [1, 0, -1], [0, -1, -2]],
    "SW": [[0, 1, 2], [-1, 0, 1], [-2, -1, 0]],
}
PRINTED_E = [[1, 0, -1], [2, 0, -2], [1, 1, -2]]

OPPOSITE = {"N": "S", "NE": "SW", "E": "W", "SE": "NW"}

# Image-coordinate unit vector each direction points to (y grows downwards, so N is -y).
DIRECTION_VECTOR = {
    d: (math.cos(math.radians(a)), -math.sin(math.radians(a)))
    for d, a in zip(("E", "NE", "N", "NW", "W", "SW", "S", "SE"), range(0, 360, 45))
}


def test_eight_directions_in_rotation_order():
    assert DIRECTIONS == ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
    assert set(MASKS) == set(DIRECTIONS)


@pytest.mark.parametrize("i", range(8))
def test_each_mask_is_the_45_degree_rotation_of_the_one_before(i):
    before, this = DIRECTIONS[i - 1], DIRECTIONS[i]
    np.testing.assert_array_equal(rotate45(MASKS[before]), MASKS[this])


def test_rotate45_twice_is_a_clockwise_quarter_turn_and_eight_times_is_identity():
    rng = np.random.default_rng(3)
    m = rng.integers(-9, 10, (3, 3))
    np.testing.assert_array_equal(rotate45(rotate45(m)), np.rot90(m, -1))
    r = m
    for _ in range(8):
        r = rotate45(r)
    np.testing.assert_array_equal(r, m)
    assert rotate45(m)[1, 1] == m[1, 1]  # the centre stays


@pytest.mark.parametrize("d", list(OPPOSITE))
def test_opposite_masks_are_negatives(d):
    np.testing.assert_array_equal(MASKS[OPPOSITE[d]], -MASKS[d])


@pytest.mark.parametrize("d", DIRECTIONS)
def test_masks_equal_table_1(d):
    np.testing.assert_array_equal(MASKS[d], np.array(TABLE_1[d]))


def test_table_1_e_typo_is_only_the_last_row():
    printed, used = np.array(PRINTED_E), MASKS["E"]
    np.testing.assert_array_equal(printed[:2], used[:2])
    assert (printed[2] != used[2]).any()
    # the printed mask cannot be right: it is not -W and no rotation of any other mask
    assert not np.array_equal(printed, -MASKS["W"])
    assert not any(np.array_equal(printed, rotate45(m)) for m in MASKS.values())
    np.testing.assert_array_equal(used, -MASKS["W"])


def test_coefficients_are_0_1_2_and_masks_sum_to_zero():
    for m in robinson_masks().values():
        assert set(np.abs(m).ravel()) == {0, 1, 2}
        assert m.sum() == 0
        assert m[1, 1] == 0
        assert m[m > 0].sum() * 255 == MAX_RESPONSE


def test_edge_maps_equal_edge_map_for_every_direction():
    rng = np.random.default_rng(11)
    gray = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    maps = edge_maps(gray)
    assert list(maps) == list(DIRECTIONS)
    for d in DIRECTIONS:
        assert maps[d].dtype == np.uint8 and maps[d].shape == gray.shape
        np.testing.assert_array_equal(maps[d], edge_map(gray, d))


def test_edge_maps_rotate_with_the_image():
    # np.rot90 turns the image a quarter counter-clockwise: an edge whose dark side faced N
    # now faces W, so pass d of the rotated image is pass d + 90 degrees of the original, rotated
    rng = np.random.default_rng(4)
    gray = rng.integers(0, 256, (23, 31), dtype=np.uint8)
    maps, rotated = edge_maps(gray), edge_maps(np.ascontiguousarray(np.rot90(gray)))
    for i, d in enumerate(DIRECTIONS):
        np.testing.assert_array_equal(rotated[DIRECTIONS[(i - 2) % 8]], np.rot90(maps[d]), err_msg=d)


def test_edge_maps_of_a_flat_image_are_zero():
    for m in edge_maps(np.full((20, 30), 137, np.uint8)).values():
        assert not m.any()


def test_full_contrast_step_saturates_at_255():
    gray = np.zeros((9, 9), np.uint8)
    gray[5:] = 255  # dark above, bright below: the N mask's edge
    assert edge_map(gray, "N").max() == 255
    assert edge_map(gray, "S").max() == 0


def _half_plane(dark_side, size=41, dark=40, bright=160):
    """Bright half-plane on dark, the dark half lying towards `dark_side` (an image vector)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    c = (size - 1) / 2
    toward = (xx - c) * dark_side[0] + (yy - c) * dark_side[1]
    return np.where(toward > 0.5, dark, bright).astype(np.uint8)


@pytest.mark.parametrize("d", DIRECTIONS)
def test_each_direction_responds_most_to_the_edge_whose_dark_side_faces_it(d):
    gray = _half_plane(DIRECTION_VECTOR[d])
    maps = edge_maps(gray)
    strength = {k: int(m.astype(np.int64).sum()) for k, m in maps.items()}
    assert max(strength, key=strength.get) == d, strength
    # the mask of the opposite direction sees the edge with the wrong sign: nothing at all
    assert strength[DIRECTIONS[(DIRECTIONS.index(d) + 4) % 8]] == 0


def test_n_fires_on_the_upper_boundary_of_a_bright_wire():
    gray = np.full((30, 20), 20, np.uint8)
    gray[10:20] = 200  # a horizontal bright band
    rows_n = np.nonzero(edge_map(gray, "N").any(axis=1))[0]
    rows_s = np.nonzero(edge_map(gray, "S").any(axis=1))[0]
    assert set(rows_n) == {9, 10}  # around the upper boundary only
    assert set(rows_s) == {19, 20}  # around the lower boundary only
