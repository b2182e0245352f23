"""Roadside lens model: OpenCV pinhole distortion (k1, k2, p1, p2, k3[, k4, k5, k6]) or fisheye (k1..k4).

Three coordinate kinds appear here:

- *camera points*: ``(..., 3)`` metres in the OpenCV camera frame (x right, y down, z forward);
- *ideal pixels*: ``(..., 2)`` pixels of the rectified image, ``K @ [x/z, y/z, 1]`` (same K);
- *raw pixels*: ``(..., 2)`` pixels of the frames as recorded (distorted).

The forward model is OpenCV's (``cv2.projectPoints`` / ``cv2.fisheye.projectPoints``). A
polynomial lens model folds back on itself beyond some radius, which would put points far
outside the field of view inside the image; past the radius where the radial mapping stops
being clearly monotonic the mapping is continued linearly along the ray instead, so every
point outside the valid field stays outside the image. Inside it the model is OpenCV's exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LensModel", "LensError"]

_MIN_SLOPE = 0.1  # d r_distorted / d r below which the radial model is treated as folding


class LensError(ValueError):
    """A lens model that cannot be used (wrong coefficient count, not invertible in the image)."""


def _radial_standard(r: np.ndarray, d: np.ndarray) -> np.ndarray:
    r2 = r * r
    num = 1.0 + d[0] * r2 + d[1] * r2**2 + d[4] * r2**3
    den = 1.0 + d[5] * r2 + d[6] * r2**2 + d[7] * r2**3
    return r * num / den


def _radial_fisheye(r: np.ndarray, d: np.ndarray) -> np.ndarray:
    th = np.arctan(r)
    t2 = th * th
    return th * (1.0 + d[0] * t2 + d[1] * t2**2 + d[2] * t2**3 + d[3] * t2**4)


@dataclass(frozen=True)
class LensModel:
    """Intrinsics and distortion of one camera.

    Attributes:
        K: ``(3, 3)`` camera matrix (fx, fy, cx, cy; no skew).
        dist: OpenCV coefficients: 4, 5 or 8 values (k1, k2, p1, p2[, k3[, k4, k5, k6]]), or
            4 values k1..k4 when ``fisheye``.
        fisheye: use the ``cv2.fisheye`` (equidistant) model.
        r_limit: normalised undistorted radius (tan of the off-axis angle) up to which the
            model is OpenCV's; beyond it the radial mapping continues linearly (set on init).
    """

    K: np.ndarray
    dist: np.ndarray
    fisheye: bool = False
    r_limit: float = field(init=False)
    _coef: np.ndarray = field(init=False, repr=False)
    _slope: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise LensError(f"K: expected a (3, 3) camera matrix with positive fx, fy, got {K.tolist()}")
        d = np.asarray(self.dist, dtype=np.float64).ravel()
        if self.fisheye:
            if d.size != 4:
                raise LensError(f"distortion: the fisheye model takes 4 coefficients k1..k4, got {d.size}")
            coef = d.copy()
            radial = _radial_fisheye
        else:
            if d.size not in (4, 5, 8):
                raise LensError(f"distortion: expected 4, 5 or 8 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]), got {d.size}")
            coef = np.zeros(8)
            coef[: d.size] = d
            radial = _radial_standard
        if not np.all(np.isfinite(coef)):
            raise LensError(f"distortion: coefficients must be finite, got {d.tolist()}")
        # First radius where the radial mapping's slope drops below _MIN_SLOPE (searched up to
        # about 84 degrees off axis); the model is trusted up to there.
        r = np.linspace(0.0, 10.0, 20001)
        g = radial(r, coef)
        slope = np.gradient(g, r)
        bad = np.flatnonzero((slope < _MIN_SLOPE) | ~np.isfinite(slope))
        idx = int(bad[0]) - 1 if bad.size else r.size - 1
        if idx < 10:
            raise LensError(f"distortion: the lens model {d.tolist()} folds over at the image centre")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "r_limit", float(r[idx]))
        object.__setattr__(self, "_coef", coef)
        object.__setattr__(self, "_slope", float(slope[idx]))

    # -- normalised coordinates ----------------------------------------------------

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """``(..., 2)`` undistorted normalised coordinates (x/z, y/z) -> distorted normalised ones."""
        p = np.asarray(xy, dtype=np.float64)
        if p.shape[-1] != 2:
            raise ValueError(f"xy: expected last axis of size 2, got shape {p.shape}")
        x, y = p[..., 0], p[..., 1]
        r = np.hypot(x, y)
        over = r > self.r_limit
        scale = np.where(over, self.r_limit / np.where(r > 0, r, 1.0), 1.0)
        xc, yc = x * scale, y * scale
        out = self._distort_core(xc, yc)
        if np.any(over):
            # Continue along the ray with the slope at the limit so nothing folds back in.
            rd = np.hypot(out[..., 0], out[..., 1])
            extra = self._slope * (r - self.r_limit)
            grow = np.where(over, 1.0 + extra / np.where(rd > 0, rd, 1.0), 1.0)
            out = out * grow[..., None]
        return out

    def _distort_core(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = self._coef
        if self.fisheye:
            r = np.hypot(x, y)
            rd = _radial_fisheye(r, c)
            s = np.where(r > 1e-12, rd / np.where(r > 1e-12, r, 1.0), 1.0)
            return np.stack([x * s, y * s], axis=-1)
        r2 = x * x + y * y
        radial = (1.0 + c[0] * r2 + c[1] * r2**2 + c[4] * r2**3) / (1.0 + c[5] * r2 + c[6] * r2**2 + c[7] * r2**3)
        p1, p2 = c[2], c[3]
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort_normalized(self, xyd: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Inverse of :meth:`distort_normalized`, ``(..., 2)`` -> ``(..., 2)``.

        OpenCV's iterative undistortion gives the start; Newton steps on this module's
        forward model then make the round trip exact (to ~1e-12) everywhere.
        """
        import cv2

        pd = np.asarray(xyd, dtype=np.float64)
        shape = pd.shape
        target = pd.reshape(-1, 2)
        if target.shape[0] == 0:
            return pd.copy()
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 20, 1e-12)
        if self.fisheye:
            est = cv2.fisheye.undistortPoints(target.reshape(-1, 1, 2), np.eye(3), self.dist, criteria=crit).reshape(-1, 2)
        else:
            est = cv2.undistortPoints(target.reshape(-1, 1, 2), np.eye(3), self._coef, criteria=crit).reshape(-1, 2)
        est = np.where(np.isfinite(est), est, target)
        active = np.arange(target.shape[0])
        eps = 1e-7
        for _ in range(iterations):
            e, g = est[active], target[active]
            f0 = self.distort_normalized(e)
            f = f0 - g
            pending = np.abs(f).max(axis=1) > 1e-14
            if not pending.any():
                break
            active, e, f, f0 = active[pending], e[pending], f[pending], f0[pending]
            fx = (self.distort_normalized(e + [eps, 0.0]) - f0) / eps
            fy = (self.distort_normalized(e + [0.0, eps]) - f0) / eps
            a, b, c, d = fx[:, 0], fy[:, 0], fx[:, 1], fy[:, 1]
            det = a * d - b * c
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            est[active] = e - np.stack([(d * f[:, 0] - b * f[:, 1]) / det, (-c * f[:, 0] + a * f[:, 1]) / det], axis=-1)
        return est.reshape(shape)

    # -- pixels ------------------------------------------------------------------

    def pixels_to_normalized(self, px: np.ndarray) -> np.ndarray:
        """``(..., 2)`` pixels -> normalised coordinates through K^-1 (no distortion)."""
        p = np.asarray(px, dtype=np.float64)
        K = self.K
        return np.stack([(p[..., 0] - K[0, 2]) / K[0, 0], (p[..., 1] - K[1, 2]) / K[1, 1]], axis=-1)

    def normalized_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """``(..., 2)`` normalised coordinates -> pixels through K."""
        p = np.asarray(xy, dtype=np.float64)
        K = self.K
        return np.stack([p[..., 0] * K[0, 0] + K[0, 2], p[..., 1] * K[1, 1] + K[1, 2]], axis=-1)

    def undistort_pixels(self, raw_px: np.ndarray) -> np.ndarray:
        """``(..., 2)`` raw pixels -> ``(..., 2)`` ideal (rectified) pixels, same K."""
        return self.normalized_to_pixels(self.undistort_normalized(self.pixels_to_normalized(raw_px)))

    def distort_pixels(self, ideal_px: np.ndarray) -> np.ndarray:
        """``(..., 2)`` ideal (rectified) pixels -> ``(..., 2)`` raw pixels."""
        return self.normalized_to_pixels(self.distort_normalized(self.pixels_to_normalized(ideal_px)))

    def project(self, points_cam: np.ndarray, rectified: bool = False) -> np.ndarray:
        """Project ``(..., 3)`` camera-frame points (metres, z > 0) to ``(..., 2)`` pixels.

        Raw pixels by default, ideal pixels with ``rectified``. Points with z <= 0 give NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ValueError(f"points_cam: expected last axis of size 3, got shape {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / np.where(z > 0, z, np.nan)[..., None]
        if not rectified:
            xy = self.distort_normalized(xy)
        return self.normalized_to_pixels(xy)

    def rays(self, px: np.ndarray, rectified: bool = False) -> np.ndarray:
        """``(..., 2)`` pixels -> ``(..., 3)`` ray directions ``[x, y, 1]`` in the camera frame."""
        xy = self.pixels_to_normalized(px)
        if not rectified:
            xy = self.undistort_normalized(xy)
        return np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)

    def check_image(self, image_size: tuple[int, int]) -> None:
        """Raise LensError if the model is not invertible out to the image corners."""
        w, h = image_size
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        r = np.hypot(*self.undistort_normalized(self.pixels_to_normalized(corners)).T)
        if np.any(r >= self.r_limit * 0.999):
            raise LensError(
                f"distortion {self.dist.tolist()}: the lens model folds over inside the {w}x{h} image "
                f"(corner radius {r.max():.3f} vs valid {self.r_limit:.3f}); check the coefficients"
            )

    def rectify_maps(self, image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """``cv2.remap`` maps that turn a raw frame into the rectified frame (same K and size)."""
        w, h = image_size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        raw = self.distort_pixels(np.stack([u, v], axis=-1))
        return raw[..., 0].astype(np.float32), raw[..., 1].astype(np.float32)
