"""Small planar polygon routines (pixels): convex hull, clipping by a convex polygon, area.

Polygons are ``(m, 2)`` float64 vertex arrays, closed implicitly (last vertex joins the first).
"""

from __future__ import annotations

import numpy as np

__all__ = ["convex_hull", "clip_by_convex", "polygon_area", "densify"]


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of ``(n, 2)`` points (Andrew's monotone chain), ``(m, 2)``, positive signed area."""
    p = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if p.shape[0] < 3:
        return p

    def half(pts):
        out: list[np.ndarray] = []
        for q in pts:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) <= 0:
                    out.pop()
                else:
                    break
            out.append(q)
        return out

    lower = half(p)
    upper = half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_area(poly: np.ndarray) -> float:
    """Signed shoelace area of ``(m, 2)`` vertices (positive for the hull's orientation)."""
    p = np.asarray(poly, dtype=np.float64)
    if p.shape[0] < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def clip_by_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of ``subject`` ``(m, 2)`` inside the convex ``clip`` ``(k, 2)``.

    ``subject`` may be non-convex; the result then can contain zero-width bridges along
    the clip edges, which leave the area right. Returns ``(p, 2)`` (p may be 0).
    """
    out = np.asarray(subject, dtype=np.float64).reshape(-1, 2)
    c = np.asarray(clip, dtype=np.float64)
    orient = 1.0 if polygon_area(c) >= 0 else -1.0
    for i in range(c.shape[0]):
        if out.shape[0] == 0:
            break
        a, b = c[i], c[(i + 1) % c.shape[0]]
        e = b - a
        side = orient * (e[0] * (out[:, 1] - a[1]) - e[1] * (out[:, 0] - a[0]))
        nxt = np.roll(out, -1, axis=0)
        side_n = np.roll(side, -1)
        inside, inside_n = side >= 0, side_n >= 0
        cross = inside != inside_n
        denom = np.where(cross, side - side_n, 1.0)
        f = np.where(cross, side / denom, 0.0)
        inter = out + f[:, None] * (nxt - out)
        pts = np.stack([inter, nxt], axis=1)  # per edge: [crossing, end]
        keep = np.stack([cross, inside_n], axis=1)
        out = pts[keep]
    return out


def densify(poly: np.ndarray, step: float, max_per_edge: int = 4000) -> np.ndarray:
    """Points along the closed polygon's edges at most ``step`` apart, ``(q, 2)``."""
    p = np.asarray(poly, dtype=np.float64)
    if p.shape[0] == 0:
        return p
    nxt = np.roll(p, -1, axis=0)
    length = np.linalg.norm(nxt - p, axis=1)
    counts = np.clip(np.ceil(length / step).astype(int), 1, max_per_edge)
    seg = np.repeat(np.arange(p.shape[0]), counts)
    starts = np.cumsum(counts) - counts
    frac = (np.arange(counts.sum()) - np.repeat(starts, counts)) / np.repeat(counts, counts)
    return p[seg] + frac[:, None] * (nxt[seg] - p[seg])
