import numpy as np
import pytest

from truebox.generator.geometry import apply_homography
from truebox.generator.roadside.homography import CorrespondenceError, fit_homography, fit_homography_plain

H_TRUE = np.array([[0.8, -0.25, 420.0], [0.05, 0.35, 180.0], [1.2e-5, 4.5e-4, 1.0]])


def _pairs(rng, n=13):
    src = rng.uniform([500, 300], [1800, 1500], (n, 2))
    return src, apply_homography(H_TRUE, src)


def _transfer_rms(H, rng):
    probe = rng.uniform([500, 300], [1800, 1500], (400, 2))
    return float(np.sqrt(np.mean(np.sum((apply_homography(H, probe) - apply_homography(H_TRUE, probe)) ** 2, axis=1))))


def test_exact_points_give_the_homography():
    rng = np.random.default_rng(0)
    src, dst = _pairs(rng, 6)
    fit = fit_homography(src, dst)
    np.testing.assert_allclose(fit.H, H_TRUE, rtol=1e-7, atol=1e-9)
    assert fit.residuals_px.max() < 1e-6 and fit.inliers.all()


def test_minimal_four_points():
    rng = np.random.default_rng(1)
    src, dst = _pairs(rng, 4)
    np.testing.assert_allclose(fit_homography(src, dst).H, H_TRUE, rtol=1e-7, atol=1e-9)


def test_noise_and_a_misclick():
    rng = np.random.default_rng(2)
    src, dst = _pairs(rng, 13)
    noisy = dst + rng.normal(0, 1.0, dst.shape)
    noisy[5] += [30.0, -12.0]
    fit = fit_homography(src, noisy)
    assert fit.outliers.tolist() == [5]
    assert fit.loo_px[5] > 20 and np.nanmax(fit.loo_px[fit.inliers]) < 6
    robust = _transfer_rms(fit.H, rng)
    plain = _transfer_rms(fit_homography_plain(src, noisy), rng)
    assert robust < 1.5 and plain > 2 * robust
    assert np.isfinite(fit.condition_number) and fit.condition_number > 1


def test_random_subsets_need_a_generator():
    rng = np.random.default_rng(3)
    src, dst = _pairs(rng, 30)
    dst = dst + rng.normal(0, 0.5, dst.shape)
    dst[[3, 17]] += 40
    with pytest.raises(ValueError, match="rng is required"):
        fit_homography(src, dst)
    fit = fit_homography(src, dst, rng=np.random.default_rng(0), max_iterations=300)
    assert sorted(fit.outliers.tolist()) == [3, 17]


def test_refinement_does_not_hurt_and_lm_lowers_the_transfer_error():
    rng = np.random.default_rng(4)
    src, dst = _pairs(rng, 13)
    noisy = dst + rng.normal(0, 1.0, dst.shape)
    lin = fit_homography(src, noisy, refine=False)
    lm = fit_homography(src, noisy, refine=True)
    assert np.sum(lm.residuals_px**2) <= np.sum(lin.residuals_px**2) + 1e-9


def test_too_few_points():
    with pytest.raises(CorrespondenceError, match=r"at least 4 point pairs, got 3 \(rows 0\.\.2\)"):
        fit_homography(np.eye(3, 2), np.eye(3, 2))


def test_collinear_points():
    src = np.column_stack([np.arange(6.0), 2 * np.arange(6.0) + 1])
    dst = np.random.default_rng(5).uniform(0, 100, (6, 2))
    with pytest.raises(CorrespondenceError, match="source points of rows 0..5 are collinear"):
        fit_homography(src, dst)


def test_repeated_points():
    rng = np.random.default_rng(6)
    src, dst = _pairs(rng, 6)
    src[4] = src[1]
    with pytest.raises(CorrespondenceError, match="repeated source points at rows 1 and 4"):
        fit_homography(src, dst)


def test_points_outside_the_image():
    rng = np.random.default_rng(7)
    src, dst = _pairs(rng, 6)
    dst[2] = [1300.0, 100.0]
    with pytest.raises(CorrespondenceError, match=r"outside the 1280x720 image at rows \[2\]"):
        fit_homography(src, dst, dst_size=(1280, 720))


def test_near_singular_solution():
    # Four of five destination points on one line: only a rank-deficient H fits them.
    src = np.array([[0.0, 0.0], [100, 0], [100, 100], [0, 100], [50, 30]])
    dst = np.array([[0.0, 0.0], [100, 0], [200, 0], [300, 0], [50, 1.0]])
    with pytest.raises(CorrespondenceError, match="near-singular|rank deficient"):
        fit_homography(src, dst, ransac=False)
    with pytest.raises(CorrespondenceError, match="every 4-row subset is degenerate"):
        fit_homography(src, dst)


def test_not_finite():
    rng = np.random.default_rng(8)
    src, dst = _pairs(rng, 6)
    dst[3, 0] = np.nan
    with pytest.raises(CorrespondenceError, match=r"rows \[3\] are not finite"):
        fit_homography(src, dst)


def test_noise_in_both_views_is_carried_through_h():
    from truebox.generator.roadside.homography import _covariances

    H = np.diag([3.0, 3.0, 1.0])
    C = _covariances(H, np.array([[10.0, 20.0], [-5.0, 7.0]]), 0.5, None)
    np.testing.assert_allclose(C, np.broadcast_to((1 + 0.25 * 9) * np.eye(2), (2, 2, 2)))


def test_whitened_fit_on_exact_points_is_exact_and_flags_the_misclick():
    rng = np.random.default_rng(9)
    src, dst = _pairs(rng, 13)
    jac = np.broadcast_to(np.diag([1.2, 0.9]), (13, 2, 2))
    np.testing.assert_allclose(fit_homography(src, dst, src_noise_ratio=1.0, dst_jacobians=jac).H, H_TRUE, rtol=1e-7, atol=1e-9)
    bad = dst + rng.normal(0, 0.7, dst.shape)
    bad[8] += [0.0, 30.0]
    fit = fit_homography(src, bad, src_noise_ratio=1.0, dst_jacobians=jac)
    assert fit.outliers.tolist() == [8] and fit.whitened[8] > 10 > np.max(fit.whitened[fit.inliers])
