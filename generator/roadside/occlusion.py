"""Occlusion between cuboids by ray casting: a per-pixel depth buffer of all boxes in a frame.

Every raster cell's viewing ray (through the lens model, so raw distorted frames are
exact) is intersected with each box (slab test in the box frame); the nearest hit owns the
cell. A box's visible fraction is the share of its cells that it owns. Only the tracked
vehicles occlude; buildings, trees and untracked road users are not known here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from truebox.generator.roadside.lens import LensModel

__all__ = ["CameraBoxes", "OcclusionRaster"]


@dataclass(frozen=True)
class CameraBoxes:
    """Oriented 3D boxes in the camera frame (metres).

    Attributes:
        center_m: ``(n, 3)`` box centres.
        axes: ``(n, 3, 3)`` rows = the box's forward, left and up unit vectors in camera coordinates.
        half_size_m: ``(n, 3)`` half length, half width, half height.
        window_px: ``(n, 4)`` ``[u0, v0, u1, v1]`` image region that contains each box's silhouette.
    """

    center_m: np.ndarray
    axes: np.ndarray
    half_size_m: np.ndarray
    window_px: np.ndarray

    def __len__(self) -> int:
        return int(self.center_m.shape[0])


def _ray_hits(rays: np.ndarray, center: np.ndarray, axes: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: ``(..., 3)`` rays from the origin vs one box -> (hit bool, entry depth)."""
    o = -(axes @ center)  # camera origin in box coordinates, (3,)
    d = rays @ axes.T  # (..., 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    lo = np.nanmax(np.minimum(t1, t2), axis=-1)
    hi = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (hi >= lo) & (lo > 0)
    return hit, lo


class OcclusionRaster:
    """Depth-buffered box raster of one camera; ``visible_fractions(boxes)`` per frame.

    Args:
        lens: camera intrinsics and distortion.
        image_size: ``(width, height)`` pixels.
        rectified: cells are in rectified (ideal) pixels instead of raw ones.
        stride_px: raster cell size in pixels (cell centres at ``stride/2 + k*stride``).
        min_cells: below this many cells the level is "unknown" and the fraction comes
            from the single ray through the box centre.
    """

    def __init__(self, lens: LensModel, image_size: tuple[int, int], *, rectified: bool = False, stride_px: float = 2.0, min_cells: int = 4):
        if stride_px <= 0:
            raise ValueError(f"stride_px must be positive, got {stride_px}")
        w, h = image_size
        self.stride = float(stride_px)
        self.min_cells = int(min_cells)
        self.u = np.arange(self.stride / 2.0, w, self.stride)
        self.v = np.arange(self.stride / 2.0, h, self.stride)
        self._lens = lens
        self._rectified = rectified
        # Cell rays are computed on first use of each cell (undistortion is the costly part).
        self._rays = np.zeros((self.v.size, self.u.size, 3))
        self._known = np.zeros((self.v.size, self.u.size), dtype=bool)

    def _window_rays(self, sl: tuple[slice, slice]) -> np.ndarray:
        known = self._known[sl]
        if not known.all():
            vv, uu = np.nonzero(~known)
            iv, iu = vv + sl[0].start, uu + sl[1].start
            px = np.stack([self.u[iu], self.v[iv]], axis=-1)
            self._rays[iv, iu] = self._lens.rays(px, rectified=self._rectified)
            self._known[iv, iu] = True
        return self._rays[sl]

    def visible_fractions(self, boxes: CameraBoxes) -> tuple[np.ndarray, np.ndarray]:
        """Visible share of each box's in-image cells.

        Returns:
            ``(n,)`` float64 visible fraction in [0, 1] and ``(n,)`` int64 cell counts
            (cells the box covers in the image, occluded or not).
        """
        n = len(boxes)
        frac = np.ones(n)
        cells = np.zeros(n, dtype=np.int64)
        zbuf = np.full(self._known.shape, np.inf)
        parts = []
        for i in range(n):
            u0, v0, u1, v1 = boxes.window_px[i]
            iu = np.searchsorted(self.u, [u0, u1])
            iv = np.searchsorted(self.v, [v0, v1])
            sl = (slice(int(iv[0]), int(iv[1])), slice(int(iu[0]), int(iu[1])))
            hit, depth = _ray_hits(self._window_rays(sl), boxes.center_m[i], boxes.axes[i], boxes.half_size_m[i])
            depth = np.where(hit, depth, np.inf)
            zbuf[sl] = np.minimum(zbuf[sl], depth)
            parts.append((sl, hit, depth))
        for i, (sl, hit, depth) in enumerate(parts):
            total = int(hit.sum())
            cells[i] = total
            if total >= self.min_cells:
                frac[i] = float((hit & (depth <= zbuf[sl] * (1 + 1e-9))).sum()) / total
            else:
                frac[i] = self._centre_ray(boxes, i)
        return frac, cells

    def _centre_ray(self, boxes: CameraBoxes, i: int) -> float:
        ray = boxes.center_m[i] / boxes.center_m[i, 2]
        own_hit, own = _ray_hits(ray, boxes.center_m[i], boxes.axes[i], boxes.half_size_m[i])
        own_depth = float(own) if own_hit else float(boxes.center_m[i, 2])
        for j in range(len(boxes)):
            if j == i:
                continue
            hit, depth = _ray_hits(ray, boxes.center_m[j], boxes.axes[j], boxes.half_size_m[j])
            if hit and depth < own_depth:
                return 0.0
        return 1.0
