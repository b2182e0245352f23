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

from truebox.generator.geometry import levenberg_marquardt
from truebox.generator.roadside.lens import LensModel

__all__ = [
    "PoseError", "CameraAngles", "FocalPose", "PoseSpread", "pose_from_homography", "refine_pose", "focal_from_homography",
    "refine_focal_pose", "pose_spread", "camera_angles",
]  # fmt: skip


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


def _levenberg_marquardt(resid, p: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise ``|resid(p)|^2`` from ``p`` (:func:`levenberg_marquardt` with a forward-difference Jacobian).

    Returns ``(p, z, J)``: the solution, its residual vector and the Jacobian there.
    """

    def jacobian(p: np.ndarray, z: np.ndarray) -> np.ndarray:
        J = np.empty((z.size, p.size))
        for k in range(p.size):
            h = 1e-6 * max(1.0, abs(p[k]))
            q = p.copy()
            q[k] += h
            J[:, k] = (resid(q) - z) / h
        return J

    return levenberg_marquardt(resid, p, jacobian=jacobian, iterations=iterations, rtol=1e-12)


def _whitening(project, obj: np.ndarray, Jg: np.ndarray, r: float) -> np.ndarray:
    """``(n, 2, 2)`` inverse Cholesky factors of ``I + r^2 J_P J_P^T`` (J_P: px per plate px)."""
    eps = 1e-4  # metres, for the ground -> pixel Jacobian
    base = project(obj)
    dx = (project(obj + [eps, 0, 0]) - base) / eps
    dy = (project(obj + [0, eps, 0]) - base) / eps
    JP = np.stack([dx, dy], axis=-1) @ Jg  # (n, 2, 2): d(px)/d(plate px)
    C = np.eye(2) + r * r * (JP @ np.swapaxes(JP, 1, 2))
    return np.linalg.inv(np.linalg.cholesky(C))


def _whitened_pose_lm(p: np.ndarray, obj: np.ndarray, raw: np.ndarray, lens: LensModel, Jg: np.ndarray, r: float, iterations: int = 30) -> np.ndarray:
    """LM over (rvec, t) on reprojection errors whitened by ``I + r^2 J_P J_P^T``."""
    Linv = _whitening(lambda o: _project_pose(p, o, lens), obj, Jg, r)

    def resid(q: np.ndarray) -> np.ndarray:
        e = _project_pose(q, obj, lens) - raw
        return np.einsum("nij,nj->ni", Linv, e).ravel()

    return _levenberg_marquardt(resid, p, iterations)[0]


def focal_from_homography(H_img_from_ground: np.ndarray, principal_point: tuple[float, float], *, min_tilt_deg: float = 3.0) -> float:
    """Focal length (pixels) from a ``(3, 3)`` ideal-pixel <- ground-metre homography, K unknown.

    Assumes square pixels, no skew and the given principal point ``(cx, cy)`` pixels.
    With ``M = K^-1 H`` the columns m1, m2 (images of the ground X and Y axes) must be
    orthogonal and of equal length; each gives an equation linear in ``w = 1 / f^2``,
    solved together in least squares (Zhang 2000; the pair is the real and imaginary part
    of the circular-point constraint, so the answer does not depend on how the ground
    axes are turned). One ground axis parallel to the image plane (its vanishing point at
    infinity, e.g. a level camera looking along a ground axis) is not degenerate here:
    the orthogonality equation becomes void and the equal-length one still fixes f.

    Raises:
        PoseError: when f is not observable: the ground's vanishing line is at infinity
            (the camera looks straight down, both vanishing points at infinity), the two
            constraints admit no positive ``w``, or the implied view is within
            ``min_tilt_deg`` of straight down (f then rests on noise).
    """
    H = np.asarray(H_img_from_ground, dtype=np.float64)
    if H.shape != (3, 3) or not np.isfinite(H).all():
        raise ValueError(f"H must be a finite (3, 3) matrix, got shape {H.shape}")
    cx, cy = principal_point
    Hc = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]]) @ H
    h = Hc / np.linalg.norm(Hc[:2, :2])  # unit scale of the ground axes' image columns
    if np.hypot(h[2, 0], h[2, 1]) < 1e-12:
        raise PoseError(
            "the focal length is not observable: the ground's vanishing line is at infinity "
            "(image plane parallel to the ground, camera looking straight down); give roadside.intrinsics"
        )
    a1 = h[0, 0] * h[0, 1] + h[1, 0] * h[1, 1]
    b1 = h[2, 0] * h[2, 1]
    a2 = h[0, 0] ** 2 + h[1, 0] ** 2 - h[0, 1] ** 2 - h[1, 1] ** 2
    b2 = h[2, 0] ** 2 - h[2, 1] ** 2
    denom = a1 * a1 + a2 * a2
    w = -(a1 * b1 + a2 * b2) / denom if denom > 0 else -1.0
    if not (np.isfinite(w) and w > 0):
        raise PoseError(
            "the focal length is not observable from these points: the orthogonality and equal-length constraints "
            "of the ground axes admit no real focal length (ground plane nearly parallel to the image plane, "
            "or the points disagree with a square-pixel camera centred on the image)"
        )
    f = float(1.0 / np.sqrt(w))
    m = np.linalg.solve(np.diag([f, f, 1.0]), Hc)
    normal = np.cross(m[:, 0], m[:, 1])
    tilt = np.degrees(np.arccos(min(1.0, abs(normal[2]) / np.linalg.norm(normal))))
    if tilt < min_tilt_deg:
        raise PoseError(
            f"the focal length is not observable: the camera looks {tilt:.1f} deg from straight down "
            f"(at least {min_tilt_deg:g} deg needed, the ground's vanishing line is then near infinity); give roadside.intrinsics"
        )
    return f


_PRIOR_DOF = 4  # weight of the 1 px click-noise prior in the focal length's spread


@dataclass(frozen=True)
class FocalPose:
    """Focal length and pose estimated together (K unknown, square pixels).

    Attributes:
        focal_px: focal length, pixels.
        focal_sigma_px: its standard deviation from the Jacobian at the solution, with the
            residual scale estimated from the points (pooled with a 1 px prior, which
            dominates only for a handful of points); the principal point is taken as exact.
        R: ``(3, 3)``, t: ``(3,)``: world -> camera (see the module docstring).
        rms_px: RMS of the (whitened) reprojection residuals, pixels.
    """

    focal_px: float
    focal_sigma_px: float
    R: np.ndarray
    t: np.ndarray
    rms_px: float


def _project_pinhole(p: np.ndarray, obj: np.ndarray, principal_point: np.ndarray) -> np.ndarray:
    import cv2

    Rm, _ = cv2.Rodrigues(p[1:4])
    cam = obj @ Rm.T + p[4:]
    return np.exp(p[0]) * cam[:, :2] / cam[:, 2:3] + principal_point


def refine_focal_pose(
    focal_px: float,
    R: np.ndarray,
    t: np.ndarray,
    ground_xy: np.ndarray,
    img_px: np.ndarray,
    principal_point: tuple[float, float],
    *,
    ground_jacobians: np.ndarray | None = None,
    src_noise_ratio: float = 0.0,
    iterations: int = 50,
) -> FocalPose:
    """Levenberg-Marquardt over ``(log f, rvec, t)`` on the reprojection residuals of ground points.

    The camera is a pinhole with ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`` and no
    distortion. Pass only the inliers (RANSAC's outliers would pull f). Residuals are
    whitened as in :func:`refine_pose` when the ground points come from noisy plate clicks.

    Args:
        focal_px, R, t: starting point (e.g. :func:`focal_from_homography` and
            :func:`pose_from_homography`).
        ground_xy: ``(n, 2)`` ground positions (Z = 0), metres; n >= 4.
        img_px: ``(n, 2)`` their roadside pixels (undistorted).
        principal_point: ``(cx, cy)`` pixels, held fixed.
        ground_jacobians: ``(n, 2, 2)`` d(ground m)/d(plate px).
        src_noise_ratio: plate click noise relative to the roadside's.

    Raises:
        PoseError: fewer than 4 points, or a solution with points behind the camera.
    """
    import cv2

    g = np.asarray(ground_xy, np.float64).reshape(-1, 2)
    img = np.asarray(img_px, np.float64).reshape(-1, 2)
    if g.shape[0] < 4 or img.shape != g.shape:
        raise PoseError(f"focal and pose refinement needs >= 4 ground/pixel pairs of equal count, got {g.shape[0]} and {img.shape[0]}")
    if not focal_px > 0:
        raise ValueError(f"focal_px must be positive, got {focal_px}")
    obj = np.column_stack([g, np.zeros(len(g))])
    pp = np.asarray(principal_point, np.float64)
    p0 = np.r_[np.log(focal_px), cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel(), np.asarray(t, np.float64).ravel()]
    if src_noise_ratio > 0 and ground_jacobians is not None:
        Jg = np.asarray(ground_jacobians, np.float64).reshape(-1, 2, 2)
        Linv = _whitening(lambda o: _project_pinhole(p0, o, pp), obj, Jg, float(src_noise_ratio))
    else:
        Linv = np.broadcast_to(np.eye(2), (len(g), 2, 2))

    def resid(q: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", Linv, _project_pinhole(q, obj, pp) - img).ravel()

    p, z, J = _levenberg_marquardt(resid, p0, iterations)
    Rr, _ = cv2.Rodrigues(p[1:4])
    tr = p[4:].copy()
    if np.any(obj @ Rr.T @ np.array([0.0, 0.0, 1.0]) + tr[2] <= 0):
        raise PoseError("the focal length and pose refinement put ground points behind the camera")
    # Residual scale: the points' own estimate pooled with a prior of 1 px click noise worth
    # _PRIOR_DOF degrees of freedom, so a handful of points cannot claim an implausibly tight f.
    dof = z.size - p.size
    f = float(np.exp(p[0]))
    s2 = (float(z @ z) + _PRIOR_DOF * 1.0**2) / (max(dof, 0) + _PRIOR_DOF)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        sigma = f * float(np.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        sigma = float("inf")
    return FocalPose(focal_px=f, focal_sigma_px=sigma, R=Rr, t=tr, rms_px=float(np.sqrt(np.mean(z**2) * 2)))


@dataclass(frozen=True)
class PoseSpread:
    """One-sigma uncertainty of the camera's human-checkable attitude.

    Attributes:
        height_sigma_m: of the camera height above the ground, metres.
        pitch_sigma_rad: of the pitch below the horizon, radians.
    """

    height_sigma_m: float
    pitch_sigma_rad: float


def pose_spread(
    R: np.ndarray,
    t: np.ndarray,
    ground_xy: np.ndarray,
    raw_px: np.ndarray,
    lens: LensModel,
    *,
    focal_free: bool = False,
    ground_jacobians: np.ndarray | None = None,
    src_noise_ratio: float = 0.0,
) -> PoseSpread:
    """Height and pitch uncertainty of a fitted pose, from the reprojection Jacobian at it.

    Args:
        R, t: world -> camera pose (the solution, e.g. of :func:`refine_pose`).
        ground_xy: ``(n, 2)`` ground positions (Z = 0) of the inliers, metres.
        raw_px: ``(n, 2)`` their raw roadside pixels.
        lens: the camera (its K and distortion are held fixed unless ``focal_free``).
        focal_free: the focal length was estimated too: it joins the parameters, so its
            uncertainty spreads into height and pitch.
        ground_jacobians, src_noise_ratio: whitening, as in :func:`refine_pose`.

    The residual scale is pooled with a 1 px click-noise prior, as in :func:`refine_focal_pose`.
    """
    import cv2

    g = np.asarray(ground_xy, np.float64).reshape(-1, 2)
    raw = np.asarray(raw_px, np.float64).reshape(-1, 2)
    obj = np.column_stack([g, np.zeros(len(g))])
    K0 = np.asarray(lens.K, np.float64)

    def project(q: np.ndarray, o: np.ndarray) -> np.ndarray:
        Rm, _ = cv2.Rodrigues(q[:3])
        cam = o @ Rm.T + q[3:6]
        if not focal_free or q[6] == 0.0:
            return lens.project(cam)
        K = K0.copy()
        K[0, 0] *= np.exp(q[6])
        K[1, 1] *= np.exp(q[6])
        return LensModel(K, lens.dist, lens.fisheye).project(cam)

    p = np.r_[cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel(), np.asarray(t, np.float64).ravel(), [0.0] if focal_free else []]
    if src_noise_ratio > 0 and ground_jacobians is not None:
        Linv = _whitening(lambda o: project(p, o), obj, np.asarray(ground_jacobians, np.float64).reshape(-1, 2, 2), float(src_noise_ratio))
    else:
        Linv = np.broadcast_to(np.eye(2), (len(g), 2, 2))

    def resid(q: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", Linv, project(q, obj) - raw).ravel()

    def attitude(q: np.ndarray) -> np.ndarray:
        a = camera_angles(cv2.Rodrigues(q[:3])[0], q[3:6])
        return np.array([a.height_m, a.pitch_rad])

    z = resid(p)
    J = np.empty((z.size, p.size))
    G = np.empty((2, p.size))
    for k in range(p.size):
        h = 1e-6 * max(1.0, abs(p[k]))
        q = p.copy()
        q[k] += h
        J[:, k] = (resid(q) - z) / h
        G[:, k] = (attitude(q) - attitude(p)) / h
    s2 = (float(z @ z) + _PRIOR_DOF * 1.0**2) / (max(z.size - p.size, 0) + _PRIOR_DOF)
    try:
        cov = G @ np.linalg.inv(J.T @ J) @ G.T * s2
    except np.linalg.LinAlgError:
        return PoseSpread(float("inf"), float("inf"))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return PoseSpread(height_sigma_m=float(sd[0]), pitch_sigma_rad=float(sd[1]))


def camera_angles(R: np.ndarray, t: np.ndarray) -> CameraAngles:
    """Height, pitch, yaw and roll of a world -> camera pose (see :class:`CameraAngles`)."""
    R = np.asarray(R, dtype=np.float64)
    centre = -R.T @ np.asarray(t, dtype=np.float64)
    x_w, y_w, z_w = R[0], R[1], R[2]  # camera axes in world coordinates
    pitch = float(np.arcsin(np.clip(-z_w[2], -1.0, 1.0)))
    yaw = float(np.arctan2(z_w[1], z_w[0]))
    roll = float(np.arctan2(x_w[2], -y_w[2]))
    return CameraAngles(height_m=float(centre[2]), center_m=centre, pitch_rad=pitch, yaw_rad=yaw, roll_rad=roll)
