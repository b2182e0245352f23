import numpy as np
import pytest

from truebox.generator.evaluation.polygons import (
    convex_intersection_area,
    polygon_area,
    polygon_iou_matrix,
    polygon_iou_pairs,
)


def square(x0, y0, s):
    return np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]], float)


def test_area_of_known_polygons():
    tri = np.array([[[0, 0], [4, 0], [0, 3]]], float)
    assert polygon_area(tri) == pytest.approx([6.0])
    assert polygon_area(square(1, 1, 2)[None]) == pytest.approx([4.0])


@pytest.mark.parametrize(
    "a, b, iou",
    [
        (square(0, 0, 2), square(0, 0, 2), 1.0),
        (square(0, 0, 2), square(1, 0, 2), 2 / 6),  # half overlap: 2 / (4 + 4 - 2)
        (square(0, 0, 2), square(1, 1, 2), 1 / 7),
        (square(0, 0, 2), square(3, 0, 2), 0.0),
        (square(0, 0, 2), square(2, 0, 2), 0.0),  # touching edges
        (square(0, 0, 4), square(1, 1, 2), 4 / 16),  # contained
    ],
)
def test_iou_of_squares(a, b, iou):
    assert polygon_iou_pairs(a[None], b[None])[0] == pytest.approx(iou, abs=1e-12)
    # Vertex order (clockwise or not) and start vertex do not matter.
    assert polygon_iou_pairs(a[None, ::-1], np.roll(b, 1, axis=0)[None])[0] == pytest.approx(iou, abs=1e-12)


def test_rotated_square_in_square():
    # A diamond with vertices on the mid-points of a 2x2 square has area 2.
    diamond = np.array([[1, 0], [2, 1], [1, 2], [0, 1]], float)
    assert convex_intersection_area(diamond[None], square(0, 0, 2)[None])[0] == pytest.approx(2.0)
    assert polygon_iou_pairs(diamond[None], square(0, 0, 2)[None])[0] == pytest.approx(0.5)
    # Two squares rotated 45 degrees to each other about the same centre: an octagon
    # of area 8 (sqrt(2) - 1) * s^2 / ... for side 2: 8 * (sqrt 2 - 1).
    c = np.array([1.0, 1.0])
    r = np.sqrt(2)
    ang = np.deg2rad([0, 90, 180, 270])
    rot = np.c_[c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)]
    inter = convex_intersection_area(rot[None], square(0, 0, 2)[None])[0]
    assert inter == pytest.approx(8 * (np.sqrt(2) - 1))


def test_crowd_divides_by_detection_area():
    got = polygon_iou_pairs(square(0, 0, 1)[None], square(0, 0, 4)[None], crowd=np.array([True]))
    assert got[0] == pytest.approx(1.0)


def test_matrix_matches_pairs_and_degenerate_is_zero():
    rng = np.random.default_rng(0)
    a = np.stack([square(*rng.uniform(0, 5, 2), rng.uniform(1, 3)) for _ in range(5)])
    b = np.stack([square(*rng.uniform(0, 5, 2), rng.uniform(1, 3)) for _ in range(4)])
    m = polygon_iou_matrix(a, b)
    for i in range(5):
        for j in range(4):
            assert m[i, j] == pytest.approx(polygon_iou_pairs(a[i : i + 1], b[j : j + 1])[0])
    flat = np.array([[[0, 0], [1, 0], [2, 0], [3, 0]]], float)
    assert polygon_iou_pairs(flat, square(0, 0, 3)[None])[0] == 0.0


def test_bad_shape_is_named():
    with pytest.raises(ValueError, match=r"a: expected shape \(n, K>=3, 2\)"):
        polygon_iou_pairs(np.zeros((2, 4)), np.zeros((2, 4, 2)))
