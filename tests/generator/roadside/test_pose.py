import numpy as np
import pytest

from truebox.generator.roadside.lens import LensModel
from truebox.generator.roadside.pose import (
    PoseError, camera_angles, focal_from_homography, pose_from_homography, pose_spread, refine_focal_pose, refine_pose,
)  # fmt: skip

from ._camera import DIST, K, R_TRUE, T_TRUE, ground_points, look_at, pinhole_scene, H_GROUND_FROM_PLATE


def _H(R, t, K=K):
    return K @ np.column_stack([R[:, 0], R[:, 1], t])


def test_pose_from_exact_homography():
    H = _H(R_TRUE, T_TRUE) * -3.7  # any scale and sign
    R, t = pose_from_homography(H, K)
    np.testing.assert_allclose(R, R_TRUE, atol=1e-10)
    np.testing.assert_allclose(t, T_TRUE, atol=1e-9)


def test_camera_angles():
    R, t = look_at(np.array([3.0, -20.0, 6.5]), np.radians(80.0), np.radians(15.0), np.radians(2.0))
    a = camera_angles(R, t)
    assert a.height_m == pytest.approx(6.5)
    assert np.degrees(a.pitch_rad) == pytest.approx(15.0)
    assert np.degrees(a.yaw_rad) == pytest.approx(80.0)
    assert np.degrees(a.roll_rad) == pytest.approx(2.0)


def test_focal_from_homography():
    for f in (700.0, 1400.0):
        Kf = np.array([[f, 0, 640], [0, f, 360], [0, 0, 1.0]])
        assert focal_from_homography(_H(R_TRUE, T_TRUE, Kf), (640, 360)) == pytest.approx(f, rel=1e-9)


def test_focal_with_a_vanishing_point_at_infinity():
    # Level roll, heading north: the ground X axis is parallel to the image plane, so its
    # vanishing point is at infinity and the orthogonality constraint alone says nothing.
    R, t = look_at(np.array([0.0, -25.0, 8.0]), np.pi / 2, np.radians(12.0))
    Kf = np.array([[850.0, 0, 640], [0, 850.0, 360], [0, 0, 1.0]])
    H = _H(R, t, Kf)
    assert abs(H[2, 0]) < 1e-12
    assert focal_from_homography(H, (640, 360)) == pytest.approx(850.0, rel=1e-9)


def test_focal_not_observable_for_a_fronto_parallel_plane():
    R, t = look_at(np.array([0.0, 0.0, 30.0]), 0.0, np.pi / 2)  # looking straight down
    with pytest.raises(PoseError, match="not observable: the ground's vanishing line is at infinity"):
        focal_from_homography(_H(R, t), (640, 360))


def test_focal_not_observable_near_straight_down():
    R, t = look_at(np.array([0.0, 0.0, 30.0]), 0.4, np.radians(88.0))
    with pytest.raises(PoseError, match="looks 2.0 deg from straight down"):
        focal_from_homography(_H(R, t), (640, 360))


def test_refine_focal_pose_from_a_wrong_start():
    rng = np.random.default_rng(3)
    K_true, R_true, t_true, corr = pinhole_scene(rng, 1200.0, 16.0)
    g = corr[:, :2] @ H_GROUND_FROM_PLATE[:2, :2].T + H_GROUND_FROM_PLATE[:2, 2]  # affine plate map
    R0, t0 = look_at(-R_true.T @ t_true + [0.4, 0.6, -0.5], np.pi / 2, np.radians(14.0))
    est = refine_focal_pose(1000.0, R0, t0, g, corr[:, 2:], (K_true[0, 2], K_true[1, 2]))
    assert est.focal_px == pytest.approx(1200.0, rel=0.02)
    assert 0 < est.focal_sigma_px < 0.02 * 1200.0 and abs(est.focal_px - 1200.0) < 4 * est.focal_sigma_px
    assert np.linalg.norm(-est.R.T @ est.t - (-R_true.T @ t_true)) < 0.5
    assert 0.5 < est.rms_px < 2.0  # 1 px roadside noise, plate noise not whitened here


def test_mirrored_ground_frame_is_rejected():
    flip = np.diag([1.0, -1.0, 1.0])  # ground Y pointing south
    with pytest.raises(PoseError, match="mirrored"):
        pose_from_homography(_H(R_TRUE, T_TRUE) @ flip, K)


def test_pnp_refinement_reduces_pose_error():
    rng = np.random.default_rng(0)
    lens = LensModel(K, DIST)
    g = ground_points(rng, 13)
    cam = np.column_stack([g, np.zeros(13)]) @ R_TRUE.T + T_TRUE
    raw = lens.project(cam) + rng.normal(0, 1.0, (13, 2))
    # Start from a perturbed pose; PnP on the noisy raw points must land near the truth.
    R0, t0 = look_at(np.array([0.5, -24.0, 8.6]), np.pi / 2 + 0.02, np.radians(19.5))
    R, t = refine_pose(R0, t0, g, raw, lens)
    centre = -R.T @ t
    assert np.linalg.norm(centre - np.array([0.0, -25.0, 8.0])) < 0.3
    assert np.degrees(np.arccos(np.clip((np.trace(R.T @ R_TRUE) - 1) / 2, -1, 1))) < 0.3


def test_pose_spread_matches_the_scatter_of_refitted_poses():
    lens = LensModel(K, DIST)
    g = ground_points(np.random.default_rng(1), 13)
    exact = lens.project(np.column_stack([g, np.zeros(13)]) @ R_TRUE.T + T_TRUE)
    heights, pitches, spreads = [], [], []
    for seed in range(40):
        raw = exact + np.random.default_rng(seed).normal(0, 1.0, exact.shape)
        R, t = refine_pose(R_TRUE, T_TRUE, g, raw, lens)
        a = camera_angles(R, t)
        heights.append(a.height_m)
        pitches.append(a.pitch_rad)
        spreads.append(pose_spread(R, t, g, raw, lens))
    sd_h, sd_p = np.std(heights), np.std(pitches)
    rep_h = np.mean([s.height_sigma_m for s in spreads])
    rep_p = np.mean([s.pitch_sigma_rad for s in spreads])
    assert 0.6 < rep_h / sd_h < 1.6 and 0.6 < rep_p / sd_p < 1.6
    # Freeing the focal length can only widen the spread.
    free = pose_spread(R, t, g, raw, lens, focal_free=True)
    assert free.height_sigma_m > spreads[-1].height_sigma_m
