"""Plate -> roadside homography: normalised DLT by SVD (paper eqs. 9-15), RANSAC, geometric refinement.

The paper solves ``A h = 0`` (eq. 14) by SVD on all hand-picked points. Here the same DLT
(``truebox.generator.geometry.fit_homography_dlt``, Hartley-normalised) is run inside RANSAC
(every 4-point subset when there are few points, seeded random subsets otherwise), refitted
on the inliers, then refined by Levenberg-Marquardt on the transfer error in the destination
image. Residuals, leave-one-out errors and the condition number say how far to trust it.

Points are ``(n, 2)`` arrays in pixels; ``dst ~ H @ [src, 1]``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from truebox.generator.geometry import _normalising_transform, apply_homography, check_points, fit_homography_dlt, levenberg_marquardt

__all__ = ["CorrespondenceError", "HomographyFit", "check_correspondences", "fit_homography", "fit_homography_plain"]

_MAX_EXHAUSTIVE = 5000


class CorrespondenceError(ValueError):
    """Correspondences that cannot give a homography; the message names the rows."""


@dataclass(frozen=True)
class HomographyFit:
    """A fitted homography and how well the points support it.

    Attributes:
        H: ``(3, 3)``, ``dst ~ H @ [src, 1]``, ``H[2, 2] == 1``.
        residuals_px: ``(n,)`` transfer error ``|H src - dst|`` per row, destination pixels.
        loo_px: ``(n,)`` leave-one-out error: the row's transfer error under the homography
            fitted on the other inliers (NaN where fewer than 4 would remain).
        inliers: ``(n,)`` bool, rows used in the final fit.
        threshold_px: the inlier threshold used.
        condition_number: ratio of the largest to the second smallest singular value of the
            normalised DLT system on the inliers (large: the solution is poorly determined).
        rms_px: RMS transfer error of the inliers.
        whitened: ``(n,)`` transfer error in units of the click noise (see ``src_noise_ratio``).
    """

    H: np.ndarray
    residuals_px: np.ndarray
    loo_px: np.ndarray
    inliers: np.ndarray
    threshold_px: float
    condition_number: float
    rms_px: float
    whitened: np.ndarray

    @property
    def outliers(self) -> np.ndarray:
        """Row indices rejected as outliers, ``(k,)`` int."""
        return np.flatnonzero(~self.inliers)


def check_correspondences(
    src: np.ndarray,
    dst: np.ndarray,
    *,
    dst_size: tuple[int, int] | None = None,
    src_size: tuple[int, int] | None = None,
    source: str = "correspondences",
    min_separation_px: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Validate point pairs; return them as float64 ``(n, 2)`` arrays.

    Raises CorrespondenceError (naming ``source`` and the row indices) for fewer than 4
    rows, non-finite values, points outside the image (when a size ``(width, height)`` is
    given), repeated points, or all points on one line.
    """
    try:
        s = check_points(src, f"{source} (source points)")
        d = check_points(dst, f"{source} (destination points)")
    except ValueError as exc:
        raise CorrespondenceError(str(exc)) from exc
    if s.shape[0] != d.shape[0]:
        raise CorrespondenceError(f"{source}: {s.shape[0]} source points but {d.shape[0]} destination points")
    n = s.shape[0]
    if n < 4:
        raise CorrespondenceError(f"{source}: a homography needs at least 4 point pairs, got {n} (rows 0..{n - 1})")
    bad = np.flatnonzero(~(np.isfinite(s).all(1) & np.isfinite(d).all(1)))
    if bad.size:
        raise CorrespondenceError(f"{source}: rows {bad.tolist()} are not finite")
    for pts, size, which in ((d, dst_size, "destination"), (s, src_size, "source")):
        if size is None:
            continue
        w, h = size
        out = np.flatnonzero(~((pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)))
        if out.size:
            detail = ", ".join(f"[{i}] ({pts[i, 0]:.1f}, {pts[i, 1]:.1f})" for i in out)
            raise CorrespondenceError(f"{source}: {which} points outside the {w}x{h} image at rows {detail}")
    for pts, which in ((s, "source"), (d, "destination")):
        dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        i, j = np.nonzero(np.triu(dist <= min_separation_px, k=1))
        if i.size:
            pairs = ", ".join(f"{a} and {b}" for a, b in zip(i.tolist(), j.tolist()))
            raise CorrespondenceError(f"{source}: repeated {which} points at rows {pairs}")
        centred = pts - pts.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] <= 1e-3 * sv[0]:
            raise CorrespondenceError(
                f"{source}: the {which} points of rows 0..{n - 1} are collinear; a homography needs points spread over the plane"
            )
    return s, d


def _transfer_errors(H: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    err = np.linalg.norm(apply_homography(H, src) - dst, axis=1)
    return np.where(np.isfinite(err), err, np.inf)


def _h_jacobians(H: np.ndarray, src: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` homographies, ``(n, 2)`` points -> ``(..., n, 2, 2)`` d(dst)/d(src)."""
    x, y = src[:, 0], src[:, 1]
    h = H[..., None, :, :]
    w = h[..., 2, 0] * x + h[..., 2, 1] * y + h[..., 2, 2]
    u = (h[..., 0, 0] * x + h[..., 0, 1] * y + h[..., 0, 2]) / w
    v = (h[..., 1, 0] * x + h[..., 1, 1] * y + h[..., 1, 2]) / w
    J = np.empty(w.shape + (2, 2))
    J[..., 0, 0] = (h[..., 0, 0] - u * h[..., 2, 0]) / w
    J[..., 0, 1] = (h[..., 0, 1] - u * h[..., 2, 1]) / w
    J[..., 1, 0] = (h[..., 1, 0] - v * h[..., 2, 0]) / w
    J[..., 1, 1] = (h[..., 1, 1] - v * h[..., 2, 1]) / w
    return J


def _covariances(H: np.ndarray, src: np.ndarray, src_ratio: float, dst_jac: np.ndarray | None) -> np.ndarray:
    """Transfer-error covariance per point, in units of the destination click noise: ``(..., n, 2, 2)``.

    ``C = r^2 J_H J_H^T + J_d J_d^T``: source clicks (noise ``r`` times the destination's)
    carried through H, plus destination clicks carried through ``J_d`` (identity when the
    destination points are the measured ones; the undistortion Jacobian when they were
    undistorted first). First order (Sampson-like) errors-in-both-images model.
    """
    n = src.shape[0]
    D = np.broadcast_to(np.eye(2), (n, 2, 2)) if dst_jac is None else dst_jac
    C = D @ np.swapaxes(D, -1, -2)
    if src_ratio > 0:
        J = _h_jacobians(H, src)
        C = C + src_ratio**2 * (J @ np.swapaxes(J, -1, -2))
    return np.broadcast_to(C, np.broadcast_shapes(C.shape, np.shape(H)[:-2] + (n, 2, 2)))


def _whitened(e: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``(..., 2)`` errors and ``(..., 2, 2)`` covariances -> ``(..., 2)`` errors whitened by the Cholesky factor."""
    l11 = np.sqrt(C[..., 0, 0])
    l21 = C[..., 1, 0] / l11
    l22 = np.sqrt(np.maximum(C[..., 1, 1] - l21 * l21, 1e-300))
    z1 = e[..., 0] / l11
    return np.stack([z1, (e[..., 1] - l21 * z1) / l22], axis=-1)


def _whitened_errors(H: np.ndarray, src: np.ndarray, dst: np.ndarray, src_ratio: float, dst_jac: np.ndarray | None) -> np.ndarray:
    e = apply_homography(H, src) - dst
    z = np.linalg.norm(_whitened(e, _covariances(H, src, src_ratio, dst_jac)), axis=-1)
    return np.where(np.isfinite(z), z, np.inf)


def _condition(src: np.ndarray, dst: np.ndarray) -> float:
    Ts, Td = _normalising_transform(src), _normalising_transform(dst)
    sn, dn = apply_homography(Ts, src), apply_homography(Td, dst)
    n = src.shape[0]
    sh = np.hstack([sn, np.ones((n, 1))])
    A = np.vstack([np.hstack([sh, np.zeros((n, 3)), -dn[:, :1] * sh]), np.hstack([np.zeros((n, 3)), sh, -dn[:, 1:] * sh])])
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[0] / max(sv[7], 1e-300))


def _refine_lm(
    H: np.ndarray, src: np.ndarray, dst: np.ndarray, src_ratio: float = 0.0, dst_jac: np.ndarray | None = None, iterations: int = 50
) -> np.ndarray:
    """Levenberg-Marquardt on the (whitened) transfer error, in normalised coordinates.

    Normalisation keeps h33 away from 0, so it is fixed to 1 (8 parameters, no scale gauge).
    The whitening (see :func:`_covariances`) is taken at the starting H.
    """
    C = _covariances(H, src, src_ratio, dst_jac)
    l11 = np.sqrt(C[:, 0, 0])
    l21 = C[:, 1, 0] / l11
    l22 = np.sqrt(np.maximum(C[:, 1, 1] - l21 * l21, 1e-300))
    Ts, Td = _normalising_transform(src), _normalising_transform(dst)
    sn, dn = apply_homography(Ts, src), apply_homography(Td, dst)
    Hn = Td @ H @ np.linalg.inv(Ts)
    if abs(Hn[2, 2]) < 1e-6 * np.linalg.norm(Hn):
        return H  # h33 ~ 0 even after normalising: keep the linear solution
    h = (Hn / Hn[2, 2]).ravel()[:8]
    x, y = sn[:, 0], sn[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)

    def residual_and_jacobian(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = p[6] * x + p[7] * y + 1.0
        u = (p[0] * x + p[1] * y + p[2]) / w
        v = (p[3] * x + p[4] * y + p[5]) / w
        ju = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y], axis=1) / w[:, None]
        jv = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y], axis=1) / w[:, None]
        z1 = (u - dn[:, 0]) / l11
        z2 = (v - dn[:, 1] - l21 * z1) / l22
        jz1 = ju / l11[:, None]
        jz2 = (jv - l21[:, None] * jz1) / l22[:, None]
        return np.concatenate([z1, z2]), np.vstack([jz1, jz2])

    h = levenberg_marquardt(residual_and_jacobian, h, iterations=iterations, rtol=1e-14, step_tol=1e-13)[0]
    Hr = np.linalg.inv(Td) @ np.append(h, 1.0).reshape(3, 3) @ Ts
    return Hr / Hr[2, 2] if abs(Hr[2, 2]) > 1e-12 else Hr


def _check_singular(H: np.ndarray, src: np.ndarray, dst: np.ndarray, rows: np.ndarray, source: str) -> None:
    Ts, Td = _normalising_transform(src[rows]), _normalising_transform(dst[rows])
    Hn = Td @ H @ np.linalg.inv(Ts)
    sv = np.linalg.svd(Hn, compute_uv=False)
    if not np.all(np.isfinite(sv)) or sv[2] <= 1e-4 * sv[0]:
        raise CorrespondenceError(
            f"{source}: the homography fitted on rows {rows.tolist()} is near-singular "
            f"(singular values {sv.tolist()}); the points may lie close to a line in one view"
        )


def _fit(src: np.ndarray, dst: np.ndarray, refine: bool, src_ratio: float = 0.0, dst_jac: np.ndarray | None = None) -> np.ndarray:
    H = fit_homography_dlt(src, dst)
    if not refine or src.shape[0] <= 4:
        return H
    for _ in range(2):  # re-take the whitening at the refined H once
        H = _refine_lm(H, src, dst, src_ratio, dst_jac)
    return H


def fit_homography_plain(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The paper's fit: one DLT by SVD on every point (eqs. 13-15), no normalisation, no outlier rejection.

    ``(n, 2), (n, 2) -> (3, 3)``. Kept as the baseline the robust fit is measured against.
    """
    s, d = check_points(src, "src"), check_points(dst, "dst")
    n = s.shape[0]
    sh = np.hstack([s, np.ones((n, 1))])
    A = np.empty((2 * n, 9))
    A[0::2] = np.hstack([sh, np.zeros((n, 3)), -d[:, :1] * sh])
    A[1::2] = np.hstack([np.zeros((n, 3)), sh, -d[:, 1:] * sh])
    H = np.linalg.svd(A)[2][-1].reshape(3, 3)
    return H / H[2, 2]


def _triangle_ok(p: np.ndarray) -> np.ndarray:
    """``(m, 4, 2)`` minimal samples -> ``(m,)`` True where no three points are (nearly) collinear."""
    ok = np.ones(p.shape[0], dtype=bool)
    for i, j, k in itertools.combinations(range(4), 3):
        a, b, c = p[:, i], p[:, j], p[:, k]
        area = np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        scale = np.maximum(np.maximum(np.sum((b - a) ** 2, 1), np.sum((c - a) ** 2, 1)), 1e-24)
        ok &= area >= 1e-3 * scale
    return ok


def _minimal_homographies(sn: np.ndarray, dn: np.ndarray, subsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched 4-point DLT in normalised coordinates: ``(m, 4)`` index rows -> ``(m, 3, 3)`` and validity ``(m,)``."""
    a, b = sn[subsets], dn[subsets]  # (m, 4, 2)
    ok = _triangle_ok(a) & _triangle_ok(b)
    m = subsets.shape[0]
    ah = np.concatenate([a, np.ones((m, 4, 1))], axis=2)
    z = np.zeros((m, 4, 3))
    A = np.empty((m, 8, 9))
    A[:, 0::2] = np.concatenate([ah, z, -b[:, :, :1] * ah], axis=2)
    A[:, 1::2] = np.concatenate([z, ah, -b[:, :, 1:] * ah], axis=2)
    _, sv, vt = np.linalg.svd(A)
    ok &= sv[:, 7] > 1e-10 * sv[:, 0]
    return vt[:, -1].reshape(m, 3, 3), ok


def fit_homography(
    src: np.ndarray,
    dst: np.ndarray,
    *,
    threshold_px: float = 4.0,
    ransac: bool = True,
    refine: bool = True,
    src_noise_ratio: float = 0.0,
    dst_jacobians: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    max_iterations: int = 2000,
    source: str = "correspondences",
    dst_size: tuple[int, int] | None = None,
) -> HomographyFit:
    """Robust homography ``dst ~ H src`` from ``(n, 2)`` point pairs (pixels).

    Args:
        src, dst: ``(n, 2)`` pairs, n >= 4.
        threshold_px: inlier threshold on the (whitened) transfer error, in destination
            click-noise pixels. The final threshold is the larger of this and 3 sigma of
            the inlier noise.
        ransac: reject outliers (a mis-click); every 4-subset is tried when there are at
            most 5000 of them, else ``max_iterations`` random ones drawn from ``rng``.
        refine: Levenberg-Marquardt on the whitened transfer error after the linear fit.
        src_noise_ratio: click noise of the source points relative to the destination's
            (0: source exact, plain transfer error; 1: both images clicked alike). Source
            noise is carried through H, so points where H magnifies weigh less.
        dst_jacobians: ``(n, 2, 2)`` d(dst)/d(measured pixel) when ``dst`` was derived from
            the measured pixels (e.g. undistorted); None for identity.
        rng: random generator for the random-subset case (required only then).
        source: name used in error messages (a spec key).
        dst_size: ``(width, height)``: destination points must lie inside it.

    Raises:
        CorrespondenceError: bad input (see :func:`check_correspondences`), fewer than 4
            inliers, or a near-singular solution, naming the rows.
    """
    s, d = check_correspondences(src, dst, dst_size=dst_size, source=source)
    n = s.shape[0]
    if src_noise_ratio < 0:
        raise ValueError(f"src_noise_ratio must be >= 0, got {src_noise_ratio}")
    Dj = None if dst_jacobians is None else np.asarray(dst_jacobians, dtype=np.float64).reshape(n, 2, 2)
    r = float(src_noise_ratio)

    def fit(rows: np.ndarray) -> np.ndarray:
        return _fit(s[rows], d[rows], refine, r, None if Dj is None else Dj[rows])

    def errors(H: np.ndarray) -> np.ndarray:
        return _whitened_errors(H, s, d, r, Dj)

    inl = np.ones(n, dtype=bool)
    if ransac and n > 4:
        if _n_subsets(n) <= _MAX_EXHAUSTIVE:
            subsets = np.array(list(itertools.combinations(range(n), 4)))
        else:
            if rng is None:
                raise ValueError("fit_homography: rng is required for random RANSAC subsets (more than 5000 four-point subsets)")
            subsets = np.argsort(rng.random((max_iterations, n)), axis=1)[:, :4]
        Ts, Td = _normalising_transform(s), _normalising_transform(d)
        sn, dn = apply_homography(Ts, s), apply_homography(Td, d)
        Hs, valid = _minimal_homographies(sn, dn, subsets)
        Hs = np.linalg.inv(Td) @ Hs[valid] @ Ts
        if Hs.shape[0] == 0:
            raise CorrespondenceError(f"{source}: every 4-row subset is degenerate (three points on a line)")
        sh = np.hstack([s, np.ones((n, 1))])
        proj = np.einsum("mij,nj->mni", Hs, sh)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = proj[..., :2] / proj[..., 2:] - d[None]
            err = np.linalg.norm(_whitened(e, _covariances(Hs, s, r, Dj)), axis=-1)
        err = np.where(np.isfinite(err), err, np.inf)
        counts = (err < threshold_px).sum(axis=1)
        cost = np.minimum(err, threshold_px).sum(axis=1)  # MSAC tie-break
        best = np.lexsort((cost, -counts))[0]
        if counts[best] < 4:
            raise CorrespondenceError(f"{source}: no 4 rows agree on a homography within {threshold_px} px")
        inl = errors(Hs[best]) < threshold_px
        thr = threshold_px
        for _ in range(3):
            try:
                H = fit(inl)
            except ValueError:
                break
            err = errors(H)
            dof = max(2 * int(inl.sum()) - 8, 1)
            sigma = float(np.sqrt(np.sum(err[inl] ** 2) / dof))
            thr = max(threshold_px, 3.0 * sigma)
            new = err < thr
            if new.sum() < 4 or np.array_equal(new, inl):
                break
            inl = new
    else:
        thr = float("inf")
    rows = np.flatnonzero(inl)
    try:
        H = fit(inl)
    except ValueError as exc:
        raise CorrespondenceError(f"{source}: rows {rows.tolist()}: {exc}") from exc
    _check_singular(H, s, d, rows, source)
    err = _transfer_errors(H, s, d)
    loo = np.full(n, np.nan)
    for i in range(n):
        keep = inl.copy()
        keep[i] = False
        if keep.sum() < 4:
            continue
        try:
            loo[i] = _transfer_errors(fit(keep), s[i : i + 1], d[i : i + 1])[0]
        except ValueError:
            continue
    return HomographyFit(
        H=H,
        residuals_px=err,
        loo_px=loo,
        inliers=inl,
        threshold_px=float(thr),
        condition_number=_condition(s[inl], d[inl]),
        rms_px=float(np.sqrt(np.mean(err[inl] ** 2))),
        whitened=errors(H),
    )


def _n_subsets(n: int) -> int:
    from math import comb

    return comb(n, 4)
