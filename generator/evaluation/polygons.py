"""Convex polygon clipping and IoU, vectorised in numpy.

Polygons are ``(n, K, 2)`` float arrays of vertices in any consistent pixel
frame (x right, y down for image pixels; the sign convention does not matter
because every polygon is first brought to positive signed area). Quads follow
the DESIGN corner order (front-left, front-right, rear-right, rear-left), but
any vertex order that walks the boundary works.

The intersection of two convex polygons is found by Sutherland-Hodgman
clipping, run on all pairs at once with padded vertex arrays and per-row
vertex counts.
"""

from __future__ import annotations

import numpy as np

__all__ = ["polygon_area", "convex_intersection_area", "polygon_iou_pairs", "polygon_iou_matrix"]


def _check_polygons(poly: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(poly, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[1] < 3:
        raise ValueError(f"{name}: expected shape (n, K>=3, 2), got {arr.shape}")
    return arr


def _signed_area(poly: np.ndarray, count: np.ndarray | None = None) -> np.ndarray:
    """Shoelace signed area of ``(n, K, 2)`` polygons; vertices past ``count`` are ignored."""
    n, k, _ = poly.shape
    if count is None:
        nxt = np.roll(poly, -1, axis=1)
    else:
        idx = np.arange(k)[None, :]
        nxt_idx = np.where(idx + 1 >= count[:, None], 0, idx + 1)
        nxt = np.take_along_axis(poly, nxt_idx[..., None], axis=1)
        poly = np.where((idx < count[:, None])[..., None], poly, 0.0)
        nxt = np.where((idx < count[:, None])[..., None], nxt, 0.0)
    cross = poly[..., 0] * nxt[..., 1] - poly[..., 1] * nxt[..., 0]
    return 0.5 * cross.sum(axis=1)


def polygon_area(poly: np.ndarray) -> np.ndarray:
    """Unsigned area of simple polygons.

    Args:
        poly: ``(n, K, 2)`` vertices walking the boundary, pixels.

    Returns:
        ``(n,)`` float64 areas, square pixels.
    """
    return np.abs(_signed_area(_check_polygons(poly, "poly")))


def _to_positive(poly: np.ndarray) -> np.ndarray:
    flip = _signed_area(poly) < 0
    out = poly.copy()
    out[flip] = out[flip, ::-1]
    return out


def _clip_half_plane(poly: np.ndarray, count: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the part of each polygon left of the directed line ``a -> b`` (one Sutherland-Hodgman pass)."""
    n, k, _ = poly.shape
    idx = np.arange(k)[None, :]
    valid = idx < count[:, None]
    prev_idx = np.where(idx == 0, np.maximum(count[:, None] - 1, 0), idx - 1)
    cur = poly
    prev = np.take_along_axis(poly, prev_idx[..., None], axis=1)
    ex = (b[:, 0] - a[:, 0])[:, None]
    ey = (b[:, 1] - a[:, 1])[:, None]
    s_cur = ex * (cur[..., 1] - a[:, None, 1]) - ey * (cur[..., 0] - a[:, None, 0])
    s_prev = ex * (prev[..., 1] - a[:, None, 1]) - ey * (prev[..., 0] - a[:, None, 0])
    in_cur = s_cur >= 0
    in_prev = s_prev >= 0
    denom = s_prev - s_cur
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom != 0, s_prev / np.where(denom != 0, denom, 1.0), 0.0)
    crossing = prev + t[..., None] * (cur - prev)
    cand = np.stack([crossing, cur], axis=2).reshape(n, 2 * k, 2)
    emit = np.stack([valid & (in_cur != in_prev), valid & in_cur], axis=2).reshape(n, 2 * k)
    new_count = emit.sum(axis=1)
    order = np.argsort(~emit, axis=1, kind="stable")
    out = np.take_along_axis(cand, order[..., None], axis=1)
    width = max(int(new_count.max(initial=0)), 3)
    return out[:, :width], new_count


def convex_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Area of the intersection of pairs of convex polygons.

    Args:
        a: ``(n, Ka, 2)`` convex polygons (the subjects).
        b: ``(n, Kb, 2)`` convex polygons (the clippers), paired row by row with ``a``.

    Returns:
        ``(n,)`` float64 intersection areas, square pixels.
    """
    a = _check_polygons(a, "a")
    b = _check_polygons(b, "b")
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"a and b must pair row by row, got {a.shape[0]} and {b.shape[0]} polygons")
    if a.shape[0] == 0:
        return np.zeros(0)
    a = _to_positive(a)
    b = _to_positive(b)
    poly = a
    count = np.full(a.shape[0], a.shape[1])
    kb = b.shape[1]
    for i in range(kb):
        poly, count = _clip_half_plane(poly, count, b[:, i], b[:, (i + 1) % kb])
    area = np.abs(_signed_area(poly, count))
    area[count < 3] = 0.0
    return area


def polygon_iou_pairs(a: np.ndarray, b: np.ndarray, crowd: np.ndarray | None = None) -> np.ndarray:
    """IoU of convex polygons paired row by row.

    Args:
        a: ``(n, Ka, 2)`` convex polygons (detections).
        b: ``(n, Kb, 2)`` convex polygons (truth).
        crowd: optional ``(n,)`` bool; where True the union is the area of ``a``
            alone (COCO's crowd rule).

    Returns:
        ``(n,)`` float64 IoU in [0, 1]; 0 where either polygon has no area.
    """
    a = _check_polygons(a, "a")
    b = _check_polygons(b, "b")
    n = a.shape[0]
    out = np.zeros(n)
    if n == 0:
        return out
    # Disjoint bounding boxes need no clipping.
    overlap = (
        (np.minimum(a[..., 0].max(1), b[..., 0].max(1)) > np.maximum(a[..., 0].min(1), b[..., 0].min(1)))
        & (np.minimum(a[..., 1].max(1), b[..., 1].max(1)) > np.maximum(a[..., 1].min(1), b[..., 1].min(1)))
    )
    area_a = np.abs(_signed_area(a))
    area_b = np.abs(_signed_area(b))
    todo = overlap & (area_a > 0) & (area_b > 0)
    if not todo.any():
        return out
    inter = convex_intersection_area(a[todo], b[todo])
    union = area_a[todo] + area_b[todo] - inter
    if crowd is not None:
        crowd = np.asarray(crowd, dtype=bool)
        union = np.where(crowd[todo], area_a[todo], union)
    out[todo] = np.clip(inter / union, 0.0, 1.0)
    return out


def polygon_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every polygon in ``a`` with every polygon in ``b``.

    Args:
        a: ``(n, Ka, 2)`` convex polygons.
        b: ``(m, Kb, 2)`` convex polygons.

    Returns:
        ``(n, m)`` float64 IoU.
    """
    a = _check_polygons(a, "a")
    b = _check_polygons(b, "b")
    n, m = a.shape[0], b.shape[0]
    ia, ib = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    return polygon_iou_pairs(a[ia.ravel()], b[ib.ravel()]).reshape(n, m)
