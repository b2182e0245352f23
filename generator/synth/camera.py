"""The synthetic roadside camera: pinhole with OpenCV lens distortion, looking at the ground plane.

World frame = the ground frame (X east, Y north, Z up, metres). Camera frame is
OpenCV's (x right, y down, z forward). ``x_cam = R @ X_world + t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from truebox.generator.geometry import check_points

__all__ = ["RoadsideCamera", "look_at"]


def look_at(position_m: np.ndarray, target_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World->camera ``(R, t)`` for a level camera at ``position_m`` (3,) aimed at ``target_m`` (3,)."""
    c = np.asarray(position_m, dtype=np.float64)
    z = np.asarray(target_m, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the camera looks straight up or down; give a tilted target")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


@dataclass(frozen=True)
class RoadsideCamera:
    """Intrinsics ``K`` (3, 3), distortion (k1, k2, p1, p2, k3), pose ``R`` (3, 3), ``t`` (3,), size (w, h)."""

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]

    @property
    def centre_m(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def H_undist_from_ground(self) -> np.ndarray:
        """``(3, 3)``: ground (X, Y) on Z = 0 -> undistorted pixels."""
        return self.K @ np.column_stack([self.R[:, 0], self.R[:, 1], self.t])

    def to_camera(self, xyz_m: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> ``(n, 3)`` camera-frame points."""
        p = check_points(xyz_m, "xyz_m", dim=3)
        return p @ self.R.T + self.t

    def project_undistorted(self, xyz_m: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> ``(n, 2)`` ideal pinhole pixels (NaN behind the camera)."""
        pc = self.to_camera(xyz_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc[:, :2] / pc[:, 2:3]) @ self.K[:2, :2].T + self.K[:2, 2]
        uv[pc[:, 2] <= 0] = np.nan
        return uv

    def distort_pixels(self, uv_undist: np.ndarray) -> np.ndarray:
        """``(n, 2)`` undistorted pixels -> raw (distorted) pixels, with the Brown-Conrady model."""
        p = check_points(uv_undist, "uv_undist")
        k1, k2, p1, p2, k3 = (list(self.dist) + [0.0] * 5)[:5]
        x = (p[:, 0] - self.K[0, 2]) / self.K[0, 0]
        y = (p[:, 1] - self.K[1, 2]) / self.K[1, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd * self.K[0, 0] + self.K[0, 2], yd * self.K[1, 1] + self.K[1, 2]], axis=-1)

    def project(self, xyz_m: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> ``(n, 2)`` raw (distorted) pixels."""
        return self.distort_pixels(self.project_undistorted(xyz_m))

    def undistort_map(self, pad_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Remap tables raw pixel -> undistorted pixel of a padded canvas.

        Returns ``(map_x, map_y, K_pad)``: float32 ``(h, w)`` coordinates into an
        undistorted canvas whose intrinsics are ``K_pad`` (the principal point
        shifted by ``pad_px``), so ``cv2.remap(canvas, map_x, map_y)`` gives the raw image.
        """
        w, h = self.size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        raw = np.stack([u.ravel(), v.ravel()], axis=-1)[:, None, :]
        und = cv2.undistortPoints(
            raw, self.K, np.asarray(self.dist, np.float64), R=None, P=self.K,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
        ).reshape(h, w, 2)  # fmt: skip
        K_pad = self.K.copy()
        K_pad[0, 2] += pad_px
        K_pad[1, 2] += pad_px
        return (und[..., 0] + pad_px).astype(np.float32), (und[..., 1] + pad_px).astype(np.float32), K_pad
