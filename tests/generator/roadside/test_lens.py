import cv2
import numpy as np
import pytest

from truebox.generator.roadside.lens import LensError, LensModel

from ._camera import DIST, K, SIZE


def _cam_points(rng, n=300):
    return rng.uniform([-8, -4, 4], [8, 4, 60], (n, 3))


def test_projection_matches_opencv():
    rng = np.random.default_rng(1)
    pts = _cam_points(rng)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, DIST)
    got = LensModel(K, DIST).project(pts)
    inside = (ref[:, 0, 0] > -200) & (ref[:, 0, 0] < 1500)
    np.testing.assert_allclose(got[inside], ref[inside, 0], atol=1e-9)


def test_fisheye_matches_opencv():
    rng = np.random.default_rng(2)
    pts = _cam_points(rng)
    d = np.array([0.05, -0.01, 0.002, -0.0005])
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
    np.testing.assert_allclose(LensModel(K, d, fisheye=True).project(pts), ref[:, 0], atol=1e-9)


@pytest.mark.parametrize("fisheye", [False, True])
def test_distortion_round_trip(fisheye):
    rng = np.random.default_rng(3)
    lens = LensModel(K, np.array([0.05, -0.01, 0.002, -0.0005]) if fisheye else DIST, fisheye=fisheye)
    raw = rng.uniform([0, 0], SIZE, (500, 2))
    ideal = lens.undistort_pixels(raw)
    assert np.abs(ideal - raw).max() > 5  # the lens does distort
    np.testing.assert_allclose(lens.distort_pixels(ideal), raw, atol=1e-8)


def test_undistort_agrees_with_opencv():
    rng = np.random.default_rng(4)
    raw = rng.uniform([0, 0], SIZE, (200, 2))
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    ref = cv2.undistortPoints(raw.reshape(-1, 1, 2), K, DIST, P=K, criteria=crit)[:, 0]
    np.testing.assert_allclose(LensModel(K, DIST).undistort_pixels(raw), ref, atol=1e-6)


def test_points_far_outside_never_fold_into_the_image():
    lens = LensModel(K, np.array([-0.45, 0.1, 0.0, 0.0, 0.0]))  # folds at about r = 1.1
    r = np.linspace(0.0, 8.0, 4000)
    rd = np.hypot(*lens.distort_normalized(np.column_stack([r, 0.5 * r])).T)
    assert np.all(np.diff(rd) > 0)
    assert lens.r_limit < 1.6


def test_rectify_maps_invert_the_distortion():
    lens = LensModel(K, DIST)
    mx, my = lens.rectify_maps(SIZE)
    u, v = 900, 600
    np.testing.assert_allclose(lens.undistort_pixels(np.array([mx[v, u], my[v, u]], float)), [u, v], atol=1e-3)


def test_bad_coefficient_count():
    with pytest.raises(LensError, match="expected 4, 5 or 8 coefficients"):
        LensModel(K, np.zeros(6))
    with pytest.raises(LensError, match="fisheye model takes 4"):
        LensModel(K, np.zeros(5), fisheye=True)


def test_lens_that_folds_inside_the_image():
    with pytest.raises(LensError, match="folds over inside the 1280x720 image"):
        LensModel(K, np.array([-1.2, 0.0, 0.0, 0.0, 0.0])).check_image(SIZE)
