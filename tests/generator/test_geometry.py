"""Pure geometry: homographies, box corners, angle wrapping."""

from __future__ import annotations

import numpy as np
import pytest

from truebox.generator.geometry import apply_homography, box_corners, collinear_triples, fit_homography_dlt, wrap_angle


def _random_homography(rng: np.random.Generator) -> np.ndarray:
    H = np.eye(3) + rng.normal(0, [[0.05, 0.05, 20], [0.05, 0.05, 20], [1e-5, 1e-5, 0]])
    return H / H[2, 2]


def test_box_corners_follow_design_order_and_yaw_sign() -> None:
    # Heading north (yaw = +90 deg): front is +Y, the vehicle's left is -X (west).
    c = box_corners([[10.0, 20.0]], [np.pi / 2], 4.0, 2.0)[0]
    np.testing.assert_allclose(c, [[9, 22], [11, 22], [11, 18], [9, 18]], atol=1e-12)
    # Heading east: front-left is north-east.
    c = box_corners([[0.0, 0.0]], [0.0], 4.0, 2.0)[0]
    np.testing.assert_allclose(c, [[2, 1], [2, -1], [-2, -1], [-2, 1]], atol=1e-12)


def test_box_corners_batch_and_shape_check() -> None:
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(5, 2))
    yaw = rng.uniform(-np.pi, np.pi, 5)
    out = box_corners(centres, yaw, np.full(5, 4.5), np.full(5, 1.8))
    assert out.shape == (5, 4, 2)
    np.testing.assert_allclose(out.mean(axis=1), centres, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out[:, 0] - out[:, 3], axis=1), 4.5)  # FL - RL = length
    with pytest.raises(ValueError, match=r"center_xy: expected shape \(n, 2\)"):
        box_corners(np.zeros((3, 3)), yaw[:3], 1, 1)


def test_apply_homography_round_trip_and_shape() -> None:
    rng = np.random.default_rng(1)
    H = _random_homography(rng)
    pts = rng.uniform(0, 1000, size=(7, 3, 2))
    back = apply_homography(np.linalg.inv(H), apply_homography(H, pts))
    assert back.shape == pts.shape
    np.testing.assert_allclose(back, pts, atol=1e-8)
    with pytest.raises(ValueError, match="last axis of size 2"):
        apply_homography(H, np.zeros((4, 3)))


def test_dlt_recovers_exact_homography_in_pixel_ranges() -> None:
    rng = np.random.default_rng(2)
    H = _random_homography(rng)
    src = rng.uniform(0, 3840, size=(12, 2))
    est = fit_homography_dlt(src, apply_homography(H, src))
    np.testing.assert_allclose(est, H, rtol=1e-7, atol=1e-9)


def test_dlt_rejects_degenerate_and_too_few_points() -> None:
    with pytest.raises(ValueError, match="at least 4"):
        fit_homography_dlt(np.zeros((3, 2)), np.zeros((3, 2)))
    line = np.stack([np.arange(5.0), 2 * np.arange(5.0)], axis=1)
    assert collinear_triples(line)
    with pytest.raises(ValueError, match="degenerate"):
        fit_homography_dlt(line, line)


def test_wrap_angle_range() -> None:
    a = np.array([-3 * np.pi, -np.pi, 0.0, np.pi, 3 * np.pi + 0.1, 7.0])
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert w[1] == np.pi and w[3] == np.pi


def test_levenberg_marquardt_fits_a_curve_with_either_jacobian():
    from truebox.generator.geometry import levenberg_marquardt

    t = np.linspace(0.0, 2.0, 40)
    y = 3.0 * np.exp(-1.3 * t) + 0.5

    def resid(p):
        return p[0] * np.exp(-p[1] * t) + p[2] - y

    def both(p):
        e = np.exp(-p[1] * t)
        return resid(p), np.stack([e, -p[0] * t * e, np.ones_like(t)], axis=1)

    p, r, J = levenberg_marquardt(both, np.array([1.0, 0.5, 0.0]), iterations=100)
    assert np.allclose(p, [3.0, 1.3, 0.5], atol=1e-6) and np.abs(r).max() < 1e-8 and J.shape == (40, 3)
    numeric = lambda p, r: np.stack([(resid(p + d) - r) / 1e-7 for d in np.eye(3) * 1e-7], axis=1)  # noqa: E731
    q, _, _ = levenberg_marquardt(resid, np.array([1.0, 0.5, 0.0]), jacobian=numeric, iterations=100)
    assert np.allclose(q, [3.0, 1.3, 0.5], atol=1e-4)
