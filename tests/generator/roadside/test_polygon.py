import numpy as np
import pytest

from truebox.generator.roadside.polygon import clip_by_convex, convex_hull, densify, polygon_area


def test_hull_of_a_square_with_inner_points():
    pts = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5], [2, 1]], float)
    hull = convex_hull(pts)
    assert len(hull) == 4 and polygon_area(hull) == pytest.approx(4.0)


def test_clip_square_by_triangle():
    square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    tri = convex_hull(np.array([[2, -2], [6, 2], [2, 6]], float))
    inter = clip_by_convex(square, tri)
    # Inside the square the triangle's slanted edges lie outside: what is left is [2, 4] x [0, 4].
    assert abs(polygon_area(inter)) == pytest.approx(8.0)
    assert inter[:, 0].min() == pytest.approx(2.0)


def test_clip_non_convex_subject_keeps_the_area():
    u_shape = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)  # area 7
    window = np.array([[0, 2], [3, 2], [3, 4], [0, 4]], float)
    assert abs(polygon_area(clip_by_convex(u_shape, window))) == pytest.approx(2.0)
    assert clip_by_convex(u_shape, window + [10, 0]).shape[0] == 0


def test_densify_spacing():
    sq = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    d = densify(sq, 1.0)
    assert d.shape == (40, 2)
    assert np.linalg.norm(np.diff(np.vstack([d, d[:1]]), axis=0), axis=1).max() <= 1.0 + 1e-12
