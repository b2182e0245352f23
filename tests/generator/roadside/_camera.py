"""A synthetic roadside camera and table builders shared by the roadside tests (seeded, small)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from truebox.generator.roadside.calibration import RoadsideCalibration
from truebox.schemas import tracks as T

K = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 360.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.28, 0.09, 0.0008, -0.0005, -0.012])
SIZE = (1280, 720)


def look_at(center: np.ndarray, yaw_rad: float, pitch_rad: float, roll_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (R, t) of a camera at ``center`` heading ``yaw`` (CCW from east), pitched down."""
    cy, sy, cp, sp = np.cos(yaw_rad), np.sin(yaw_rad), np.cos(pitch_rad), np.sin(pitch_rad)
    z = np.array([cp * cy, cp * sy, -sp])
    x = np.array([sy, -cy, 0.0])
    y = np.cross(z, x)
    if roll_rad:
        c, s = np.cos(roll_rad), np.sin(roll_rad)
        x, y = c * x - s * y, s * x + c * y
    R = np.stack([x, y, z])
    return R, -R @ np.asarray(center, dtype=np.float64)


# Camera 8 m up, 25 m south of the origin, looking north and 18 degrees down.
R_TRUE, T_TRUE = look_at(np.array([0.0, -25.0, 8.0]), np.pi / 2, np.radians(18.0))
# Plate: nadir view, 20 px per metre, origin at pixel (1000, 1000), north up.
PX_PER_M = 20.0
H_GROUND_FROM_PLATE = np.array([[1 / PX_PER_M, 0.0, -1000 / PX_PER_M], [0.0, -1 / PX_PER_M, 1000 / PX_PER_M], [0.0, 0.0, 1.0]])


def true_calibration(dist: np.ndarray = DIST, fisheye: bool = False, time_offset_s: float = 0.0) -> RoadsideCalibration:
    H = K @ np.column_stack([R_TRUE[:, 0], R_TRUE[:, 1], T_TRUE]) @ H_GROUND_FROM_PLATE
    z = np.zeros(0)
    return RoadsideCalibration(
        K=K, dist=np.asarray(dist, float), R=R_TRUE, t=T_TRUE, H_road_from_plate=H / H[2, 2],
        H_ground_from_plate=H_GROUND_FROM_PLATE, image_size=SIZE, fisheye=fisheye, time_offset_s=time_offset_s,
        residuals=z, loo_px=z, inliers=np.zeros(0, bool), pose_residuals_px=z, condition_number=1.0,
        focal_from_h_px=1000.0, correspondences=np.zeros((0, 4)),
    )  # fmt: skip


def ground_points(rng: np.random.Generator, n: int = 13) -> np.ndarray:
    """``(n, 2)`` ground points spread over the part of the road the camera sees."""
    return np.column_stack([rng.uniform(-12, 12, n), rng.uniform(-8, 25, n)])


def tracks_table(rows: list[dict]) -> pa.Table:
    """A tracks table from dict rows (missing kinematic columns filled with zeros)."""
    cols = {c: [] for c in (T.FRAME, T.TIME_S, T.TRACK_ID, T.CLASS, T.LENGTH_M, T.WIDTH_M, T.X_M, T.Y_M, T.YAW_RAD,
                            T.SPEED_MPS, T.V_LON_MPS, T.V_LAT_MPS, T.YAW_RATE_RADPS, T.SLIP_RAD)}  # fmt: skip
    for r in rows:
        for c in cols:
            cols[c].append(r.get(c, 0))
    return pa.table(cols)


def pinhole_scene(
    rng: np.random.Generator, focal_px: float, pitch_deg: float, height_m: float = 8.0, n: int = 13, noise_px: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A distortion-free square-pixel camera centred on the 1280x720 image, 25 m south of the
    origin, heading roughly north; ``n`` ground points seen at pixels spread over the image.

    Returns ``(K, R, t, corr)`` with ``corr`` ``(n, 4)`` rows [u_plate, v_plate, u_road, v_road]
    (plate clicks 0.5 px noise, roadside ``noise_px``).
    """
    from truebox.generator.geometry import apply_homography

    K_ = np.array([[focal_px, 0.0, (SIZE[0] - 1) / 2], [0.0, focal_px, (SIZE[1] - 1) / 2], [0.0, 0.0, 1.0]])
    R, t = look_at(np.array([0.0, -25.0, height_m]), np.pi / 2 + rng.uniform(-0.3, 0.3), np.radians(pitch_deg), np.radians(rng.uniform(-2, 2)))
    centre = -R.T @ t
    px = np.column_stack([rng.uniform(30, SIZE[0] - 30, 4000), rng.uniform(30, SIZE[1] - 30, 4000)])
    rays = np.column_stack([(px - K_[:2, 2]) / focal_px, np.ones(len(px))]) @ R  # world directions
    s = -centre[2] / rays[:, 2]
    g = centre[:2] + s[:, None] * rays[:, :2]
    keep = np.flatnonzero((s > 0) & (np.hypot(*(g - centre[:2]).T) < 70))[:n]
    plate = apply_homography(np.linalg.inv(H_GROUND_FROM_PLATE), g[keep]) + rng.normal(0, 0.5, (keep.size, 2))
    road = np.clip(px[keep] + rng.normal(0, noise_px, (keep.size, 2)), 0, np.array(SIZE) - 1.0)
    return K_, R, t, np.column_stack([plate, road])
