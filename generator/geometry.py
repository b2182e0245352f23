"""Pure geometry shared by every stage: homographies, oriented boxes, angles.

Conventions (DESIGN.md): ground frame X east, Y north, Z up, metres; yaw is
counter-clockwise from +X in radians; plate pixels have u right, v down. Box
corners are always front-left, front-right, rear-right, rear-left.

Every function takes numpy arrays, checks shapes first and returns new arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "levenberg_marquardt",
    "apply_homography",
    "box_corners",
    "wrap_angle",
    "check_points",
    "fit_homography_dlt",
    "collinear_triples",
]


def check_points(points: np.ndarray, name: str = "points", dim: int = 2) -> np.ndarray:
    """Return ``points`` as a float64 array of shape ``(n, dim)``.

    A single point of shape ``(dim,)`` is accepted and returned as ``(1, dim)``.
    Raises ValueError naming ``name`` for any other shape.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name}: expected shape (n, {dim}), got {arr.shape}")
    return arr


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points through a 3x3 homography.

    Args:
        H: ``(3, 3)`` homography, ``dst ~ H @ [x, y, 1]``.
        points: ``(..., 2)`` source points.

    Returns:
        ``(..., 2)`` float64 destination points. Points mapped to infinity
        (w == 0) come back as NaN.
    """
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3):
        raise ValueError(f"H: expected shape (3, 3), got {H.shape}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1] != 2:
        raise ValueError(f"points: expected last axis of size 2, got shape {pts.shape}")
    flat = pts.reshape(-1, 2)
    w = flat @ H[2, :2] + H[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (flat @ H[0, :2] + H[0, 2]) / w
        y = (flat @ H[1, :2] + H[1, 2]) / w
    out = np.stack([x, y], axis=-1)
    out[w == 0] = np.nan
    return out.reshape(pts.shape)


def box_corners(
    center_xy: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray, width_m: np.ndarray
) -> np.ndarray:
    """Corners of oriented boxes in the ground frame.

    Args:
        center_xy: ``(n, 2)`` box centres C, metres (X east, Y north).
        yaw_rad: ``(n,)`` yaw, CCW from +X.
        length_m: ``(n,)`` or scalar, along the body axis.
        width_m: ``(n,)`` or scalar, across it.

    Returns:
        ``(n, 4, 2)`` corners in DESIGN order: front-left, front-right,
        rear-right, rear-left ("left" is +90 degrees from the heading).
    """
    c = check_points(center_xy, "center_xy")
    n = c.shape[0]
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (n,))
    half_l = np.broadcast_to(np.asarray(length_m, dtype=np.float64), (n,)) / 2.0
    half_w = np.broadcast_to(np.asarray(width_m, dtype=np.float64), (n,)) / 2.0
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)
    signs = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])  # (along, across)
    return (
        c[:, None, :]
        + signs[None, :, 0:1] * (half_l[:, None, None] * fwd[:, None, :])
        + signs[None, :, 1:2] * (half_w[:, None, None] * left[:, None, :])
    )


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=np.float64)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def _normalising_transform(points: np.ndarray) -> np.ndarray:
    """Hartley normalisation: centroid to the origin, mean distance sqrt(2)."""
    centroid = points.mean(axis=0)
    mean_dist = np.sqrt(((points - centroid) ** 2).sum(axis=1)).mean()
    s = np.sqrt(2.0) / mean_dist if mean_dist > 0 else 1.0
    return np.array([[s, 0.0, -s * centroid[0]], [0.0, s, -s * centroid[1]], [0.0, 0.0, 1.0]])


def fit_homography_dlt(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Normalised DLT homography ``dst ~ H src`` solved by SVD (Hartley & Zisserman, alg. 4.2).

    This is the paper's eqs. 9-15 with the points normalised first, which keeps
    the linear system well conditioned for pixel coordinates in the thousands.

    Args:
        src: ``(n, 2)`` source points, n >= 4.
        dst: ``(n, 2)`` destination points.
        weights: optional ``(n,)`` non-negative row weights (e.g. for IRLS).

    Returns:
        ``(3, 3)`` float64 homography scaled so that ``H[2, 2] == 1`` where possible.

    Raises:
        ValueError: on mismatched shapes, fewer than 4 points or a degenerate
            (rank-deficient) configuration.
    """
    s = check_points(src, "src")
    d = check_points(dst, "dst")
    if s.shape != d.shape:
        raise ValueError(f"src and dst must have the same shape, got {s.shape} and {d.shape}")
    n = s.shape[0]
    if n < 4:
        raise ValueError(f"a homography needs at least 4 point pairs, got {n}")
    Ts, Td = _normalising_transform(s), _normalising_transform(d)
    sn = apply_homography(Ts, s)
    dn = apply_homography(Td, d)
    zeros = np.zeros((n, 3))
    ones = np.ones((n, 1))
    sh = np.hstack([sn, ones])
    a_rows = np.hstack([zeros, -sh, dn[:, 1:2] * sh])
    b_rows = np.hstack([sh, zeros, -dn[:, 0:1] * sh])
    A = np.empty((2 * n, 9))
    A[0::2] = a_rows
    A[1::2] = b_rows
    if weights is not None:
        w = np.sqrt(np.repeat(np.asarray(weights, dtype=np.float64), 2))
        A = A * w[:, None]
    _, sv, vt = np.linalg.svd(A)
    if sv.shape[0] >= 8 and sv[7] <= 1e-12 * max(sv[0], 1e-300):
        raise ValueError("degenerate point configuration: the DLT system is rank deficient")
    Hn = vt[-1].reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    if abs(H[2, 2]) > 1e-12:
        H = H / H[2, 2]
    return H


def collinear_triples(points: np.ndarray, tol: float = 1e-3) -> bool:
    """True when all points lie (within ``tol`` relative area) on one line."""
    p = check_points(points, "points")
    if p.shape[0] < 3:
        return True
    centred = p - p.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return bool(sv[1] <= tol * max(sv[0], 1e-300))


def levenberg_marquardt(
    fun, p: np.ndarray, *, jacobian=None, iterations: int = 50, rtol: float = 1e-12, step_tol: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise ``|r(p)|^2`` from ``p`` with Marquardt-damped Gauss-Newton steps.

    Args:
        fun: ``p -> (r, J)``, the residual vector ``(m,)`` and its Jacobian ``(m, n)``;
            with ``jacobian`` given, ``p -> r`` only.
        p: ``(n,)`` start.
        jacobian: ``(p, r) -> J``, asked for at accepted steps only (e.g. finite differences).
        iterations: steps tried at most.
        rtol: a step that lowers the cost by less than this fraction of it ends the search.
        step_tol: a step whose largest component is below this ends the search.
    Returns:
        ``(p, r, J)``: the solution, its residual and the Jacobian there.
    """

    def evaluate(q: np.ndarray):
        return fun(q) if jacobian is None else (fun(q), None)

    p = np.asarray(p, dtype=np.float64)
    r, J = evaluate(p)
    if J is None:
        J = jacobian(p, r)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        A, g = J.T @ J, J.T @ r
        try:
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
        except np.linalg.LinAlgError:
            break
        r_new, J_new = evaluate(p + step)
        cost_new = float(r_new @ r_new)
        if np.isfinite(cost_new) and cost_new < cost:
            done = cost - cost_new <= rtol * max(cost, 1e-30) or np.abs(step).max() < step_tol
            p, r, cost, lam = p + step, r_new, cost_new, max(lam / 10.0, 1e-12)
            J = J_new if J_new is not None else jacobian(p, r)
            if done:
                break
        else:
            lam *= 10.0
            if lam > 1e8:
                break
    return p, r, J
