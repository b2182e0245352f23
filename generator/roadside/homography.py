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

from truebox.generator.geometry import _normalising_transform, apply_homography, check_points, fit_homography_dlt

__all__ = ["CorrespondenceError", "HomographyFit", "check_correspondences", "fit_homography", "fit_homography_plain"]

_MAX_EXHAUSTIVE = 3000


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
    """

    H: np.ndarray
    residuals_px: np.ndarray
    loo_px: np.ndarray
    inliers: np.ndarray
    threshold_px: float
    condition_number: float
    rms_px: float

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


def _condition(src: np.ndarray, dst: np.ndarray) -> float:
    Ts, Td = _normalising_transform(src), _normalising_transform(dst)
    sn, dn = apply_homography(Ts, src), apply_homography(Td, dst)
    n = src.shape[0]
    sh = np.hstack([sn, np.ones((n, 1))])
    A = np.vstack([np.hstack([sh, np.zeros((n, 3)), -dn[:, :1] * sh]), np.hstack([np.zeros((n, 3)), sh, -dn[:, 1:] * sh])])
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[0] / max(sv[7], 1e-300))


def _refine_lm(H: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt on the destination transfer error, in normalised coordinates."""
    from scipy.optimize import least_squares

    Ts, Td = _normalising_transform(src), _normalising_transform(dst)
    sn, dn = apply_homography(Ts, src), apply_homography(Td, dst)
    Hn = Td @ H @ np.linalg.inv(Ts)
    if abs(Hn[2, 2]) < 1e-6 * np.linalg.norm(Hn):
        return H  # h33 ~ 0 in normalised coordinates: keep the linear solution
    Hn = Hn / Hn[2, 2]

    def resid(h: np.ndarray) -> np.ndarray:
        return (apply_homography(np.append(h, 1.0).reshape(3, 3), sn) - dn).ravel()

    # Normalised coordinates keep h33 away from 0, so fixing it removes the scale gauge.
    sol = least_squares(resid, Hn.ravel()[:8], method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
    Hr = np.linalg.inv(Td) @ np.append(sol.x, 1.0).reshape(3, 3) @ Ts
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


def _fit(src: np.ndarray, dst: np.ndarray, refine: bool) -> np.ndarray:
    H = fit_homography_dlt(src, dst)
    return _refine_lm(H, src, dst) if refine and src.shape[0] > 4 else H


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


def _minimal_ok(pts: np.ndarray) -> bool:
    for tri in itertools.combinations(range(4), 3):
        a, b, c = pts[list(tri)]
        area = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        scale = max(np.linalg.norm(b - a), np.linalg.norm(c - a), 1e-12)
        if area < 1e-3 * scale * scale:
            return False
    return True


def fit_homography(
    src: np.ndarray,
    dst: np.ndarray,
    *,
    threshold_px: float = 4.0,
    ransac: bool = True,
    refine: bool = True,
    rng: np.random.Generator | None = None,
    max_iterations: int = 2000,
    source: str = "correspondences",
    dst_size: tuple[int, int] | None = None,
) -> HomographyFit:
    """Robust homography ``dst ~ H src`` from ``(n, 2)`` point pairs (pixels).

    Args:
        src, dst: ``(n, 2)`` pairs, n >= 4.
        threshold_px: inlier threshold on the destination transfer error. The final
            threshold is the larger of this and 3 sigma of the inlier noise.
        ransac: reject outliers (a mis-click); every 4-subset is tried when there are at
            most 3000 of them, else ``max_iterations`` random ones drawn from ``rng``.
        refine: Levenberg-Marquardt on the transfer error after the linear fit.
        rng: random generator for the random-subset case (required only then).
        source: name used in error messages (a spec key).
        dst_size: ``(width, height)``: destination points must lie inside it.

    Raises:
        CorrespondenceError: bad input (see :func:`check_correspondences`), fewer than 4
            inliers, or a near-singular solution, naming the rows.
    """
    s, d = check_correspondences(src, dst, dst_size=dst_size, source=source)
    n = s.shape[0]
    inl = np.ones(n, dtype=bool)
    if ransac and n > 4:
        best_count, best_cost, best_H = -1, np.inf, None
        if _n_subsets(n) <= _MAX_EXHAUSTIVE:
            subsets = itertools.combinations(range(n), 4)
        else:
            if rng is None:
                raise ValueError("fit_homography: rng is required for random RANSAC subsets (more than 3000 four-point subsets)")
            subsets = (rng.choice(n, 4, replace=False) for _ in range(max_iterations))
        for sub in subsets:
            idx = np.asarray(sub)
            if not (_minimal_ok(s[idx]) and _minimal_ok(d[idx])):
                continue
            try:
                H = fit_homography_dlt(s[idx], d[idx])
            except ValueError:
                continue
            err = _transfer_errors(H, s, d)
            ok = err < threshold_px
            count = int(ok.sum())
            cost = float(np.minimum(err, threshold_px).sum())  # MSAC tie-break
            if count > best_count or (count == best_count and cost < best_cost):
                best_count, best_cost, best_H = count, cost, H
        if best_H is None or best_count < 4:
            raise CorrespondenceError(f"{source}: no 4 rows agree on a homography within {threshold_px} px")
        inl = _transfer_errors(best_H, s, d) < threshold_px
        thr = threshold_px
        for _ in range(3):
            H = _fit(s[inl], d[inl], refine)
            err = _transfer_errors(H, s, d)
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
        H = _fit(s[inl], d[inl], refine)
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
            loo[i] = _transfer_errors(_fit(s[keep], d[keep], refine), s[i : i + 1], d[i : i + 1])[0]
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
    )


def _n_subsets(n: int) -> int:
    from math import comb

    return comb(n, 4)
