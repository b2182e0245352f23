"""Camera geometry the dataset writer and checker need: cuboids, projection, visibility, polygons.

Frames: ground X east, Y north, Z up, metres, ground plane Z = 0; camera OpenCV
(x right, y down, z forward) with ``x_cam = R @ X_ground + t``. Corner order is
DESIGN's: footprint FL FR RR RL, then the same four on top.
"""

from __future__ import annotations

import numpy as np

from truebox.generator.geometry import box_corners

# Cuboid faces as corner indices (bottom, top, front, rear, left, right), and the faces at each corner.
FACES = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [3, 0, 4, 7], [1, 2, 6, 5]])
CORNER_FACES = [np.flatnonzero((FACES == k).any(axis=1)) for k in range(8)]


def cuboid_corners_ground(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, size_lwh_m: np.ndarray
) -> np.ndarray:
    """Corners of vehicle cuboids standing on the ground plane.

    Args:
        x_m, y_m: ``(n,)`` box centres C on the ground, metres.
        yaw_rad: ``(n,)`` yaw, CCW from +X.
        size_lwh_m: ``(n, 3)`` length, width, height, metres.

    Returns:
        ``(n, 8, 3)`` ground-frame corners: bottom FL FR RR RL (Z = 0), then top (Z = height).
    """
    size = np.asarray(size_lwh_m, dtype=np.float64).reshape(-1, 3)
    xy = np.stack([np.asarray(x_m, np.float64).ravel(), np.asarray(y_m, np.float64).ravel()], axis=-1)
    yaw = np.asarray(yaw_rad, np.float64).ravel()
    if not (xy.shape[0] == yaw.shape[0] == size.shape[0]):
        raise ValueError(f"cuboid_corners_ground: {xy.shape[0]} centres, {yaw.shape[0]} yaws, {size.shape[0]} sizes")
    n = xy.shape[0]
    if n == 0:
        return np.zeros((0, 8, 3))
    foot = box_corners(xy, yaw, size[:, 0], size[:, 1])
    out = np.zeros((n, 8, 3))
    out[:, :4, :2] = foot
    out[:, 4:, :2] = foot
    out[:, 4:, 2] = size[:, 2:3]
    return out


def to_camera(points_ground: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(..., 3)`` ground points -> ``(..., 3)`` camera-frame points, metres."""
    p = np.asarray(points_ground, dtype=np.float64)
    return p @ np.asarray(R, np.float64).T + np.asarray(t, np.float64)


def project_camera_points(points_cam: np.ndarray, K: np.ndarray, distortion: np.ndarray, fisheye: bool = False) -> np.ndarray:
    """Project ``(..., 3)`` camera-frame points to ``(..., 2)`` raw (distorted) pixels.

    The roadside lens model (OpenCV's pinhole or fisheye distortion, continued
    linearly past the radius where the polynomial folds), i.e. the same
    projection the labels were made with. Points at or behind the camera
    (z <= 0) come back as NaN.
    """
    from truebox.generator.roadside.lens import LensModel

    return LensModel(np.asarray(K, np.float64), np.asarray(distortion, np.float64), bool(fisheye)).project(points_cam)


def corner_visibility(corners_cam: np.ndarray) -> np.ndarray:
    """Which cuboid corners the camera can see, ignoring other objects.

    A corner is seen when at least one of its three faces faces the camera
    (the camera centre, the origin here, lies on the outer side of the face).

    Args:
        corners_cam: ``(n, 8, 3)`` cuboid corners in the camera frame, DESIGN order.

    Returns:
        ``(n, 8)`` bool.
    """
    c = np.asarray(corners_cam, dtype=np.float64)
    if c.ndim != 3 or c.shape[1:] != (8, 3):
        raise ValueError(f"corners_cam: expected shape (n, 8, 3), got {c.shape}")
    centre = c.mean(axis=1, keepdims=True)  # (n, 1, 3)
    face_centres = c[:, FACES].mean(axis=2)  # (n, 6, 3)
    normals = face_centres - centre  # outward, parallel to the face normal for a box
    facing = np.einsum("nfk,nfk->nf", normals, -face_centres) > 0  # camera on the outer side
    return np.stack([facing[:, CORNER_FACES[k]].any(axis=1) for k in range(8)], axis=1)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """``(m, 2)`` counter-clockwise convex hull (in y-down pixels: clockwise on screen) of ``(n, 2)`` points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    if p.shape[0] < 3:
        return p
    pts = sorted(set(map(tuple, p.tolist())))
    if len(pts) < 3:
        return np.asarray(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for q in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list = []
    for q in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.asarray(lower[:-1] + upper[:-1])


def clip_polygon_to_rect(poly: np.ndarray, width: float, height: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex ``(m, 2)`` polygon to ``[0, width] x [0, height]``."""
    out = [tuple(p) for p in np.asarray(poly, dtype=np.float64).reshape(-1, 2).tolist()]
    for axis, bound, keep_below in ((0, 0.0, False), (0, float(width), True), (1, 0.0, False), (1, float(height), True)):
        if not out:
            break
        src, out = out, []
        for i, cur in enumerate(src):
            prev = src[i - 1]
            cin = cur[axis] <= bound if keep_below else cur[axis] >= bound
            pin = prev[axis] <= bound if keep_below else prev[axis] >= bound
            if cin != pin:
                s = (bound - prev[axis]) / (cur[axis] - prev[axis])
                inter = [prev[0] + s * (cur[0] - prev[0]), prev[1] + s * (cur[1] - prev[1])]
                inter[axis] = bound
                out.append(tuple(inter))
            if cin:
                out.append(cur)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def polygon_area(poly: np.ndarray) -> float:
    """Unsigned shoelace area of an ``(m, 2)`` polygon, square pixels."""
    p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    if p.shape[0] < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)
