"""Roadside camera pose from the ground-plane homography and the intrinsics.

Frames: ground/world X east, Y north, Z up (metres); camera OpenCV (x right, y down,
z forward). The pose ``(R, t)`` maps world to camera: ``X_cam = R @ X_world + t``;
the camera centre is ``C = -R.T @ t``.

For points on the ground (Z = 0), ``[u, v, 1]_ideal ~ K [r1 r2 t] [X, Y, 1]``, so the
ideal-pixel homography ``H_img_from_ground`` gives ``[r1 r2 t] ~ K^-1 H`` (Zhang 2000;
Hartley & Zisserman 8.8 for the focal length from the orthogonality of r1 and r2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from truebox.generator.roadside.lens import LensModel

__all__ = ["PoseError", "CameraAngles", "pose_from_homography", "refine_pose", "focal_from_homography", "camera_angles"]


class PoseError(ValueError):
    """A homography that does not correspond to a camera looking at the ground."""


@dataclass(frozen=True)
class CameraAngles:
    """Human-checkable camera attitude.

    Attributes:
        height_m: camera centre above the ground plane (Z of C).
        center_m: ``(3,)`` camera centre in the ground frame.
        pitch_rad: optical axis below the horizon (positive looking down).
        yaw_rad: heading of the optical axis, CCW from +X (east).
        roll_rad: rotation about the optical axis, positive when the image's right side is up.
    """

    height_m: float
    center_m: np.ndarray
    pitch_rad: float
    yaw_rad: float
    roll_rad: float


def _orthonormalise(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def pose_from_homography(H_img_from_ground: np.ndarray, K: np.ndarray, ground_xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Decompose ``(3, 3)`` ideal-pixel <- ground-metre homography with ``(3, 3)`` K into ``(R (3, 3), t (3,))``.

    The sign is chosen so that the ground points ``ground_xy`` ``(n, 2)`` (default: the
    ground point seen at the image centre) lie in front of the camera. ``R = [r1 r2 r1 x r2]``
    orthonormalised by SVD.

    Raises:
        PoseError: when the camera would sit below the ground plane (a mirrored ground
            frame, e.g. Y pointing south) or the homography is degenerate.
    """
    H = np.asarray(H_img_from_ground, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if H.shape != (3, 3) or K.shape != (3, 3):
        raise ValueError(f"H and K must be (3, 3), got {H.shape} and {K.shape}")
    M = np.linalg.solve(K, H)
    n1, n2 = np.linalg.norm(M[:, 0]), np.linalg.norm(M[:, 1])
    if not (n1 > 0 and n2 > 0) or not np.isfinite(M).all():
        raise PoseError("ground homography is degenerate: a ground axis maps to nothing")
    M = M * (2.0 / (n1 + n2))
    if ground_xy is None:
        g = np.linalg.solve(H, np.array([K[0, 2], K[1, 2], 1.0]))
        ground_xy = (g[:2] / g[2])[None, :]
    g = np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2)
    depth = M[2, 0] * g[:, 0] + M[2, 1] * g[:, 1] + M[2, 2]
    if np.median(depth) < 0:
        M = -M
    R = _orthonormalise(np.column_stack([M[:, 0], M[:, 1], np.cross(M[:, 0], M[:, 1])]))
    t = M[:, 2]
    centre = -R.T @ t
    if centre[2] <= 0:
        raise PoseError(
            f"the decomposed camera sits {centre[2]:.2f} m relative to the ground plane (below it): "
            "the ground frame looks mirrored (X east, Y north, Z up expected) or the homography is wrong"
        )
    return R, t


def refine_pose(
    R: np.ndarray,
    t: np.ndarray,
    ground_xy: np.ndarray,
    raw_px: np.ndarray,
    lens: LensModel,
    *,
    ground_jacobians: np.ndarray | None = None,
    src_noise_ratio: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine ``(R, t)`` on ground points: ``cv2.solvePnP`` (SOLVEPNP_ITERATIVE, extrinsic guess),
    then, when the ground points are noisy too, a whitened Levenberg-Marquardt.

    Args:
        ground_xy: ``(n, 2)`` ground positions (Z = 0), metres; n >= 4.
        raw_px: ``(n, 2)`` their raw roadside pixels.
        lens: intrinsics and distortion (fisheye points are undistorted for solvePnP).
        ground_jacobians: ``(n, 2, 2)`` d(ground m)/d(plate px) where the ground points
            come from clicked plate pixels.
        src_noise_ratio: plate click noise relative to the roadside's. With > 0 each
            point's reprojection error is whitened by ``I + r^2 J J^T`` (J: roadside px
            per plate px through the pose), so a plate click near the camera, where a
            plate pixel spans many roadside pixels, weighs less.

    Returns:
        ``(R (3, 3), t (3,))`` world -> camera.
    """
    import cv2

    g = np.asarray(ground_xy, np.float64)
    obj = np.column_stack([g, np.zeros(len(g))])
    raw = np.asarray(raw_px, dtype=np.float64)
    if lens.fisheye:
        img, dist = lens.undistort_pixels(raw), np.zeros(5)
    else:
        img = raw
        dist = np.zeros(8)
        dist[: lens.dist.size] = lens.dist
    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    ok, rvec, tvec = cv2.solvePnP(
        obj, img, lens.K, dist, rvec=rvec.copy(), tvec=np.asarray(t, np.float64).reshape(3, 1).copy(),
        useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE,
    )  # fmt: skip
    if not ok:
        rvec, tvec = cv2.Rodrigues(np.asarray(R, np.float64))[0], np.asarray(t, np.float64).reshape(3, 1)
    p = np.r_[rvec.ravel(), tvec.ravel()]
    if src_noise_ratio > 0 and ground_jacobians is not None:
        p = _whitened_pose_lm(p, obj, raw, lens, np.asarray(ground_jacobians, np.float64), float(src_noise_ratio))
    Rr, _ = cv2.Rodrigues(p[:3])
    return Rr, p[3:].copy()


def _project_pose(p: np.ndarray, obj: np.ndarray, lens: LensModel) -> np.ndarray:
    import cv2

    Rm, _ = cv2.Rodrigues(p[:3])
    return lens.project(obj @ Rm.T + p[3:])


def _whitened_pose_lm(p: np.ndarray, obj: np.ndarray, raw: np.ndarray, lens: LensModel, Jg: np.ndarray, r: float, iterations: int = 30) -> np.ndarray:
    """LM over (rvec, t) on reprojection errors whitened by ``I + r^2 J_P J_P^T``."""
    eps = 1e-4  # metres, for the ground -> pixel Jacobian
    base = _project_pose(p, obj, lens)
    dx = (_project_pose(p, obj + [eps, 0, 0], lens) - base) / eps
    dy = (_project_pose(p, obj + [0, eps, 0], lens) - base) / eps
    Jpix_ground = np.stack([dx, dy], axis=-1)  # (n, 2, 2): d(px)/d(ground m)
    JP = Jpix_ground @ Jg  # d(px)/d(plate px)
    C = np.eye(2) + r * r * (JP @ np.swapaxes(JP, 1, 2))
    Linv = np.linalg.inv(np.linalg.cholesky(C))

    def resid(q: np.ndarray) -> np.ndarray:
        e = _project_pose(q, obj, lens) - raw
        return np.einsum("nij,nj->ni", Linv, e).ravel()

    z = resid(p)
    cost = float(z @ z)
    lam = 1e-3
    for _ in range(iterations):
        J = np.empty((z.size, 6))
        for k in range(6):
            h = 1e-6 * max(1.0, abs(p[k]))
            q = p.copy()
            q[k] += h
            J[:, k] = (resid(q) - z) / h
        A, b = J.T @ J, J.T @ z
        try:
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -b)
        except np.linalg.LinAlgError:
            break
        z_new = resid(p + step)
        c_new = float(z_new @ z_new)
        if np.isfinite(c_new) and c_new < cost:
            done = cost - c_new <= 1e-12 * cost
            p, z, cost, lam = p + step, z_new, c_new, max(lam / 10, 1e-12)
            if done:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    return p


def focal_from_homography(H_img_from_ground: np.ndarray, principal_point: tuple[float, float]) -> float:
    """Focal length (pixels) from a ``(3, 3)`` pixel <- ground-metre homography, K unknown.

    Assumes square pixels and the given principal point. With ``M = K^-1 H`` the columns
    m1, m2 must be orthogonal and of equal length; each gives a linear equation in
    ``w = 1 / f^2``, solved in least squares.

    Raises:
        PoseError: when the constraints give no positive solution (the ground plane is
            nearly parallel to the image plane, where f is not observable).
    """
    H = np.asarray(H_img_from_ground, dtype=np.float64)
    cx, cy = principal_point
    Hc = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]]) @ H
    Hc = Hc / np.linalg.norm(Hc)
    h = Hc
    a1 = h[0, 0] * h[0, 1] + h[1, 0] * h[1, 1]
    b1 = h[2, 0] * h[2, 1]
    a2 = h[0, 0] ** 2 + h[1, 0] ** 2 - h[0, 1] ** 2 - h[1, 1] ** 2
    b2 = h[2, 0] ** 2 - h[2, 1] ** 2
    denom = a1 * a1 + a2 * a2
    w = -(a1 * b1 + a2 * b2) / denom if denom > 0 else -1.0
    if not w > 0:
        raise PoseError("the focal length is not observable from this homography (ground plane nearly fronto-parallel)")
    return float(1.0 / np.sqrt(w))


def camera_angles(R: np.ndarray, t: np.ndarray) -> CameraAngles:
    """Height, pitch, yaw and roll of a world -> camera pose (see :class:`CameraAngles`)."""
    R = np.asarray(R, dtype=np.float64)
    centre = -R.T @ np.asarray(t, dtype=np.float64)
    x_w, y_w, z_w = R[0], R[1], R[2]  # camera axes in world coordinates
    pitch = float(np.arcsin(np.clip(-z_w[2], -1.0, 1.0)))
    yaw = float(np.arctan2(z_w[1], z_w[0]))
    roll = float(np.arctan2(x_w[2], -y_w[2]))
    return CameraAngles(height_m=float(centre[2]), center_m=centre, pitch_rad=pitch, yaw_rad=yaw, roll_rad=roll)
