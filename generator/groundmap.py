"""GroundMap: plate pixels <-> ground metres.

Either a homography fitted on control points ``[u, v, X, Y]`` (exact for a
tilted, perspective plate), or a plain scale (pixels per metre, as the
VCI-DUT data gives) with an origin. Ground frame: X east, Y north (the plate's
v axis points down, so a plain scale flips it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from truebox.generator.geometry import apply_homography, check_points, collinear_triples, fit_homography_dlt

__all__ = ["GroundMap", "GroundMapError"]


class GroundMapError(ValueError):
    """A ground map cannot be built from the given points."""


@dataclass(frozen=True)
class GroundMap:
    """Plate px <-> ground m mapping.

    Attributes:
        H_ground_from_plate: ``(3, 3)``: ``[X, Y, 1] ~ H @ [u, v, 1]``.
        residuals_m: ``(n,)`` per control point distance between the given
            ground position and the mapped pixel, metres (empty for a scale map).
    """

    H_ground_from_plate: np.ndarray
    residuals_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def H_plate_from_ground(self) -> np.ndarray:
        return np.linalg.inv(self.H_ground_from_plate)

    @classmethod
    def from_control_points(
        cls, control_points: np.ndarray, max_residual_m: float = 0.25, source: str = "ground.control_points"
    ) -> "GroundMap":
        """Fit the map on rows ``[u_px, v_px, X_m, Y_m]``.

        Raises GroundMapError naming the points when there are fewer than 4,
        when they are collinear or repeated, or when a residual exceeds
        ``max_residual_m``.
        """
        cp = np.asarray(control_points, dtype=np.float64)
        if cp.ndim != 2 or cp.shape[1] != 4:
            raise GroundMapError(f"{source}: expected rows [u, v, X, Y], got shape {cp.shape}")
        n = cp.shape[0]
        if n < 4:
            raise GroundMapError(f"{source}: need at least 4 control points, got {n}")
        uv, xy = cp[:, :2], cp[:, 2:]
        for name, pts in (("pixel", uv), ("ground", xy)):
            _, idx, counts = np.unique(pts, axis=0, return_index=True, return_counts=True)
            if (counts > 1).any():
                dup = sorted(int(i) for i in idx[counts > 1])
                raise GroundMapError(f"{source}: repeated {name} positions at rows {dup}")
            if collinear_triples(pts):
                raise GroundMapError(f"{source}: the {name} positions of rows 0..{n - 1} are collinear")
        try:
            H = fit_homography_dlt(uv, xy)
        except ValueError as exc:
            raise GroundMapError(f"{source}: {exc}") from exc
        res = np.linalg.norm(apply_homography(H, uv) - xy, axis=1)
        bad = np.flatnonzero(res > max_residual_m)
        if bad.size:
            detail = ", ".join(f"[{i}] {res[i]:.3f} m" for i in bad)
            raise GroundMapError(
                f"{source}: residual above {max_residual_m} m at {detail}; check those points"
            )
        return cls(H_ground_from_plate=H, residuals_m=res)

    @classmethod
    def from_scale(cls, px_per_m: float, origin_px: tuple[float, float] = (0.0, 0.0)) -> "GroundMap":
        """A nadir plate with square pixels: X = (u - u0)/s, Y = -(v - v0)/s."""
        if not px_per_m > 0:
            raise GroundMapError(f"px_per_m must be positive, got {px_per_m}")
        s = 1.0 / float(px_per_m)
        u0, v0 = origin_px
        H = np.array([[s, 0.0, -s * u0], [0.0, -s, s * v0], [0.0, 0.0, 1.0]])
        return cls(H_ground_from_plate=H)

    def to_ground(self, uv_px: np.ndarray) -> np.ndarray:
        """``(..., 2)`` plate pixels -> ``(..., 2)`` ground metres."""
        return apply_homography(self.H_ground_from_plate, uv_px)

    def to_plate(self, xy_m: np.ndarray) -> np.ndarray:
        """``(..., 2)`` ground metres -> ``(..., 2)`` plate pixels."""
        return apply_homography(self.H_plate_from_ground, xy_m)

    def metres_per_pixel(self, uv_px: np.ndarray) -> np.ndarray:
        """Local linear scale, metres per pixel, at ``(n, 2)`` plate points.

        The square root of the Jacobian determinant: the side of a ground
        square that one pixel covers there.
        """
        p = check_points(uv_px, "uv_px")
        eps = 0.5
        c = self.to_ground(p)
        du = self.to_ground(p + [eps, 0.0]) - c
        dv = self.to_ground(p + [0.0, eps]) - c
        det = np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0]) / (eps * eps)
        return np.sqrt(det)
