"""Procedural textures: noise fields, road plates, trees and vehicle sprites.

Everything random draws from the ``numpy.random.Generator`` it is given. Images
are uint8 or float32 BGR, ``(H, W, 3)``; alpha layers are float32 in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from truebox.generator.geometry import apply_homography

__all__ = [
    "smooth_noise",
    "RoadLayout",
    "TreeSpec",
    "PlateLayers",
    "paint_plate",
    "VehicleLook",
    "make_vehicle_look",
    "edge_alpha",
    "rounded_box_distance",
]


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 3) -> np.ndarray:
    """Multi-octave value noise, ``(H, W)`` float32, roughly zero mean and unit spread.

    ``cell_px`` is the feature size of the coarsest octave in output pixels.
    """
    h, w = shape
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for k in range(octaves):
        cell = max(cell_px / (2**k), 1.0)
        gh, gw = int(np.ceil(h / cell)) + 2, int(np.ceil(w / cell)) + 2
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        up = cv2.resize(grid, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
        out += amp * up[:h, :w]
        total += amp
        amp *= 0.5
    return out / total


def edge_alpha(signed_dist_px: np.ndarray) -> np.ndarray:
    """Anti-aliased coverage of a pixel whose centre is ``d`` pixels inside an edge (box filter)."""
    return np.clip(0.5 + signed_dist_px, 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class RoadLayout:
    """A four-arm intersection centred on the ground origin, arms along X and Y.

    Attributes:
        lanes: lanes per direction on each road.
        lane_m: lane width.
        shoulder_m: paved strip beyond the outer lane (parking).
        sidewalk_m: sidewalk width beyond the kerb.
        corner_radius_m: kerb radius at the four corners.
        stop_line_m: distance of the stop lines from the centre.
        asphalt_grey: mean grey level of the asphalt; grass_bgr: mean colour of the verges.
    """

    lanes: int = 1
    lane_m: float = 3.6
    shoulder_m: float = 2.4
    sidewalk_m: float = 3.0
    corner_radius_m: float = 6.0
    stop_line_m: float = 12.0
    asphalt_grey: float = 86.0
    grass_bgr: tuple[float, float, float] = (48.0, 96.0, 78.0)

    @property
    def half_road_m(self) -> float:
        return self.lanes * self.lane_m + self.shoulder_m


@dataclass(frozen=True)
class TreeSpec:
    """A tree canopy: centre (ground m) and radius (m)."""

    x_m: float
    y_m: float
    radius_m: float


@dataclass(frozen=True)
class PlateLayers:
    """The static scene on the world canvas (the plate plus a margin).

    Attributes:
        ground: ``(H, W, 3)`` uint8, road surface without trees.
        tree_bgr: ``(H, W, 3)`` uint8 canopy colour.
        tree_alpha: ``(H, W)`` float32 canopy coverage.
    """

    ground: np.ndarray
    tree_bgr: np.ndarray
    tree_alpha: np.ndarray

    def composite(self) -> np.ndarray:
        """Ground with the canopy on top, uint8."""
        a = self.tree_alpha[..., None]
        return (self.ground * (1.0 - a) + self.tree_bgr * a + 0.5).astype(np.uint8)


def _ground_coords(H_ground_from_canvas: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    h, w = shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xy = apply_homography(H_ground_from_canvas, np.stack([u, v], axis=-1))
    # float32 is ample for metres within a few hundred of the origin and halves the painting cost
    return xy[..., 0].astype(np.float32), xy[..., 1].astype(np.float32)


def _road_distance(layout: RoadLayout, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Signed distance (m, + inside) to the kerb of the two crossing roads with rounded corners."""
    hw = layout.half_road_m
    r = layout.corner_radius_m
    d_ew = hw - np.abs(Y)
    d_ns = hw - np.abs(X)
    inside = np.maximum(d_ew, d_ns)
    # rounded inner corners: points in the corner square near the fillet
    ax, ay = np.abs(X) - (hw + r), np.abs(Y) - (hw + r)
    in_corner = (ax < 0) & (ay < 0) & (np.abs(X) > hw) & (np.abs(Y) > hw)
    fillet = np.hypot(ax, ay) - r
    return np.where(in_corner, np.maximum(inside, fillet), inside)


def _stripe(dist_m: np.ndarray, half_width_m: float, m_per_px: np.ndarray) -> np.ndarray:
    return edge_alpha((half_width_m - np.abs(dist_m)) / m_per_px)


def paint_plate(
    rng: np.random.Generator,
    H_ground_from_canvas: np.ndarray,
    shape: tuple[int, int],
    layout: RoadLayout,
    trees: tuple[TreeSpec, ...],
    m_per_px: float,
) -> PlateLayers:
    """Paint an intersection: asphalt, kerbs, sidewalks, grass, lane paint, stop lines, crosswalks, trees.

    Args:
        H_ground_from_canvas: ``(3, 3)`` canvas pixel -> ground metres.
        shape: ``(H, W)`` of the canvas.
        m_per_px: nominal ground sampling distance (for edge anti-aliasing and noise scale).
    """
    h, w = shape
    X, Y = _ground_coords(H_ground_from_canvas, shape)
    mpp = np.float32(m_per_px)
    cell = max(2.0, 1.5 / m_per_px)  # ~1.5 m patches
    d_road = _road_distance(layout, X, Y)
    a_road = edge_alpha(d_road / mpp)
    a_kerb = edge_alpha((d_road + 0.25) / mpp) - a_road
    a_walk = edge_alpha((d_road + layout.sidewalk_m) / mpp)

    grass = np.empty((h, w, 3), np.float32)
    gn = smooth_noise(rng, shape, cell * 3)
    fine = rng.standard_normal(shape).astype(np.float32)
    gb, gg, gr = layout.grass_bgr
    grass[..., 0] = gb + 10 * gn + 6 * fine
    grass[..., 1] = gg + 18 * gn + 8 * fine
    grass[..., 2] = gr + 12 * gn + 6 * fine
    walk = np.empty_like(grass)
    wn = smooth_noise(rng, shape, cell)
    joints = np.minimum(np.abs(np.mod(X, 1.5) - 0.75), np.abs(np.mod(Y, 1.5) - 0.75))
    a_joint = 1.0 - edge_alpha((0.73 - joints) / mpp)
    base_walk = 168 + 8 * wn + 5 * fine - 40 * a_joint
    walk[...] = base_walk[..., None] + np.array([0.0, 2.0, 4.0], np.float32)
    asphalt = np.empty_like(grass)
    an = smooth_noise(rng, shape, cell * 2)
    speck = rng.standard_normal(shape).astype(np.float32)
    base_asp = layout.asphalt_grey + 9 * an + 7 * speck
    asphalt[...] = base_asp[..., None] + np.array([2.0, 0.0, -2.0], np.float32)

    img = grass
    img = img * (1 - a_walk[..., None]) + walk * a_walk[..., None]
    img = img * (1 - (a_kerb[..., None])) + np.float32(200) * a_kerb[..., None]
    img = img * (1 - a_road[..., None]) + asphalt * a_road[..., None]

    # paint (only on the road, outside the central box where marked lines stop)
    hw_lanes = layout.lanes * layout.lane_m
    box = layout.stop_line_m
    on_ew = (np.abs(X) > box) & (np.abs(Y) < hw_lanes + 0.3)
    on_ns = (np.abs(Y) > box) & (np.abs(X) < hw_lanes + 0.3)
    yellow = np.array([40, 190, 215], np.float32)
    white = np.array([225, 228, 228], np.float32)
    paint_y = np.zeros(shape, np.float32)
    paint_w = np.zeros(shape, np.float32)
    for off in (-0.17, 0.17):  # double yellow centre line
        paint_y = np.maximum(paint_y, np.where(on_ew, _stripe(Y - off, 0.06, mpp), 0))
        paint_y = np.maximum(paint_y, np.where(on_ns, _stripe(X - off, 0.06, mpp), 0))
    for k in range(1, layout.lanes):  # dashed lane dividers
        for sgn in (-1, 1):
            dash_ew = np.mod(X, 9.0) < 3.0
            dash_ns = np.mod(Y, 9.0) < 3.0
            paint_w = np.maximum(paint_w, np.where(on_ew & dash_ew, _stripe(Y - sgn * k * layout.lane_m, 0.07, mpp), 0))
            paint_w = np.maximum(paint_w, np.where(on_ns & dash_ns, _stripe(X - sgn * k * layout.lane_m, 0.07, mpp), 0))
    for sgn in (-1, 1):  # edge lines
        paint_w = np.maximum(paint_w, np.where(on_ew, _stripe(Y - sgn * (hw_lanes + 0.15), 0.07, mpp), 0))
        paint_w = np.maximum(paint_w, np.where(on_ns, _stripe(X - sgn * (hw_lanes + 0.15), 0.07, mpp), 0))
    # stop lines across the inbound lanes (right-hand traffic)
    sl = _stripe(X - box, 0.2, mpp) * ((Y > 0.2) & (Y < hw_lanes))  # east arm, westbound (north half)
    sl = np.maximum(sl, _stripe(X + box, 0.2, mpp) * ((Y < -0.2) & (Y > -hw_lanes)))
    sl = np.maximum(sl, _stripe(Y - box, 0.2, mpp) * ((X < -0.2) & (X > -hw_lanes)))
    sl = np.maximum(sl, _stripe(Y + box, 0.2, mpp) * ((X > 0.2) & (X < hw_lanes)))
    paint_w = np.maximum(paint_w, sl)
    # zebra crosswalks just outside the stop lines
    cw_lo, cw_hi = box + 0.8, box + 3.8
    zeb_ew = (np.abs(X) > cw_lo) & (np.abs(X) < cw_hi) & (np.abs(Y) < layout.half_road_m - 0.3)
    zeb_ns = (np.abs(Y) > cw_lo) & (np.abs(Y) < cw_hi) & (np.abs(X) < layout.half_road_m - 0.3)
    bars_ew = _stripe(np.mod(Y, 1.2) - 0.6, 0.3, mpp)
    bars_ns = _stripe(np.mod(X, 1.2) - 0.6, 0.3, mpp)
    paint_w = np.maximum(paint_w, np.where(zeb_ew, bars_ew, 0) * edge_alpha((np.minimum(np.abs(X) - cw_lo, cw_hi - np.abs(X))) / mpp))
    paint_w = np.maximum(paint_w, np.where(zeb_ns, bars_ns, 0) * edge_alpha((np.minimum(np.abs(Y) - cw_lo, cw_hi - np.abs(Y))) / mpp))
    wear = np.clip(0.85 + 0.25 * smooth_noise(rng, shape, cell), 0.4, 1.0)
    paint_w *= wear * a_road
    paint_y *= wear * a_road
    img = img * (1 - paint_w[..., None]) + white * paint_w[..., None]
    img = img * (1 - paint_y[..., None]) + yellow * paint_y[..., None]

    # trees: soft canopy with leafy texture; their shadow is painted on the ground
    tree_bgr = np.zeros((h, w, 3), np.float32)
    tree_alpha = np.zeros(shape, np.float32)
    leaf = smooth_noise(rng, shape, max(1.5, 0.5 / m_per_px), octaves=2)
    edge_n = smooth_noise(rng, shape, max(2.0, 1.2 / m_per_px), octaves=2)
    shadow = np.zeros(shape, np.float32)
    for t in trees:
        # work only in the window that the canopy and its shadow can reach
        reach = 1.3 * t.radius_m + 0.01
        near = (np.abs(X - t.x_m - 0.3 * t.radius_m) < reach + 0.6 * t.radius_m) & (np.abs(Y - t.y_m) < reach + 0.4 * t.radius_m)
        rows, cols = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
        if rows.size == 0 or cols.size == 0:
            continue
        win = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        Xw, Yw, en, lf = X[win], Y[win], edge_n[win], leaf[win]
        r = np.hypot(Xw - t.x_m, Yw - t.y_m)
        rr = t.radius_m * (1.0 + 0.12 * en)
        a = edge_alpha((rr - r) / mpp)
        shade = np.clip(1.0 - 0.35 * (r / t.radius_m), 0.5, 1.0)
        col = np.stack([30 + 12 * lf, 78 + 25 * lf, 52 + 15 * lf], axis=-1) * shade[..., None]
        tree_bgr[win] = tree_bgr[win] * (1 - a[..., None]) + col * a[..., None]
        tree_alpha[win] = np.maximum(tree_alpha[win], a)
        rs = np.hypot(Xw - t.x_m - 0.55 * t.radius_m, Yw - t.y_m + 0.35 * t.radius_m)
        shadow[win] = np.maximum(shadow[win], edge_alpha((rr - rs) / (3 * mpp)))
    img *= (1.0 - 0.45 * shadow)[..., None]
    ground = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    return PlateLayers(ground=ground, tree_bgr=np.clip(tree_bgr, 0, 255).astype(np.uint8), tree_alpha=tree_alpha)


# -- vehicles -------------------------------------------------------------------

SPRITE_M_PER_PX = 0.02
_PALETTE = np.array(
    [[235, 235, 235], [30, 30, 32], [150, 150, 155], [40, 40, 160], [150, 70, 20], [60, 110, 40],
     [200, 200, 205], [20, 60, 120], [90, 90, 95], [170, 120, 60]], np.float32,
)  # fmt: skip


@dataclass(frozen=True)
class VehicleLook:
    """A vehicle's top-view texture in body coordinates.

    Attributes:
        sprite: ``(h, w, 3)`` uint8; column ``i`` is at body ``a = (i - cx) * m_per_px``
            (+ ahead), row ``j`` at ``b = (cy - j) * m_per_px`` (+ left).
        m_per_px: sprite resolution.
        body_bgr: ``(3,)`` the paint colour (for the side faces in the roadside view).
        window_bgr: ``(3,)``.
        corner_radius_m: rounding of the silhouette's corners (the true box is the
            tight rectangle around it, as an annotator would draw it).
        length_m, width_m: the body size the sprite was made for.
    """

    sprite: np.ndarray
    m_per_px: float
    body_bgr: np.ndarray
    window_bgr: np.ndarray
    corner_radius_m: float = 0.0
    length_m: float = 0.0
    width_m: float = 0.0

    @property
    def centre_px(self) -> tuple[float, float]:
        h, w = self.sprite.shape[:2]
        return (w - 1) / 2.0, (h - 1) / 2.0


def rounded_box_distance(a: np.ndarray, b: np.ndarray, half_l: float, half_w: float, radius: float) -> np.ndarray:
    """Signed distance (m, + inside) to a rectangle of half sizes ``half_l`` x ``half_w`` with rounded corners."""
    r = min(radius, half_l, half_w)
    qa = np.abs(a) - (half_l - r)
    qb = np.abs(b) - (half_w - r)
    outside = np.hypot(np.maximum(qa, 0.0), np.maximum(qb, 0.0))
    inside = np.minimum(np.maximum(qa, qb), 0.0)
    return r - (outside + inside)


def make_vehicle_look(rng: np.random.Generator, cls: str, length_m: float, width_m: float) -> VehicleLook:
    """Top view of a car / van / truck / bus: paint with convex shading, glass cabin, roof, panel lines."""
    mpp = SPRITE_M_PER_PX
    w_px = int(np.ceil(length_m / mpp)) + 3
    h_px = int(np.ceil(width_m / mpp)) + 3
    cx, cy = (w_px - 1) / 2.0, (h_px - 1) / 2.0
    a = (np.arange(w_px) - cx)[None, :] * mpp * np.ones((h_px, 1))
    b = (cy - np.arange(h_px))[:, None] * mpp * np.ones((1, w_px))
    L, W = length_m, width_m
    ua, ub = a / (L / 2.0), b / (W / 2.0)  # -1 rear .. +1 front, -1 right .. +1 left
    body = _PALETTE[rng.integers(len(_PALETTE))] * rng.uniform(0.85, 1.1)
    glass = np.array([48, 40, 36], np.float32) * rng.uniform(0.8, 1.2)
    radius = {"car": 0.45, "van": 0.3}.get(cls, 0.12) * rng.uniform(0.8, 1.2)
    edge = rounded_box_distance(a, b, L / 2, W / 2, radius)

    def box(a0, a1, b0, b1, r=0.06, soft=0.03):
        d = rounded_box_distance(a - (a0 + a1) / 2, b - (b0 + b1) / 2, (a1 - a0) / 2, (b1 - b0) / 2, r)
        return np.clip(0.5 + d / soft, 0.0, 1.0)[..., None]

    def paint(img, mask, col):
        return img * (1 - mask) + col * mask

    # convex panels: darker towards the sides and the ends, a soft highlight along the spine
    shade = 0.74 + 0.26 * np.cos(np.clip(ub, -1, 1) * 1.3) ** 0.7 - 0.1 * np.abs(ua) ** 6
    img = body[None, None, :] * shade[..., None]
    if cls == "truck":
        cab = min(2.4, 0.28 * L)
        gap = 0.25
        box_col = np.array([228, 230, 232], np.float32) * rng.uniform(0.88, 1.05)
        ribs = 0.94 + 0.06 * (np.mod(a, 0.6) > 0.06)
        img = paint(img, box(-L / 2, L / 2 - cab - gap, -W / 2, W / 2, r=0.08), box_col * (ribs * (0.92 + 0.08 * np.cos(ub * 1.2)))[..., None])
        img = paint(img, box(L / 2 - cab - gap, L / 2 - cab, -W / 2 + 0.1, W / 2 - 0.1, r=0.02), np.float32(30))
        img = paint(img, box(L / 2 - 0.6, L / 2 - 0.12, -W / 2 + 0.14, W / 2 - 0.14, r=0.1), glass)
        img = paint(img, box(L / 2 - cab + 0.15, L / 2 - 0.75, -W / 2 + 0.2, W / 2 - 0.2, r=0.15), body * 1.08)
    elif cls == "bus":
        img = paint(img, box(-L / 2 + 0.4, L / 2 - 0.4, -W / 2 + 0.22, W / 2 - 0.22, r=0.2), body * 1.1)
        for c0 in (-L / 4, 0.0, L / 4):
            img = paint(img, box(c0 - 0.8, c0 + 0.8, -0.65, 0.65, r=0.1), np.float32(190) * (0.95 + 0.05 * (np.mod(a, 0.2) > 0.1))[..., None])
        img = paint(img, box(L / 2 - 0.35, L / 2 - 0.05, -W / 2 + 0.12, W / 2 - 0.12, r=0.08), glass)
    else:
        van = cls == "van"
        hood = (0.17 if van else 0.27) * L  # front of the cabin from the nose
        trunk = (0.05 if van else 0.17) * L
        ws = 0.3 if van else 0.62  # windscreen length on the top view
        rw = 0.15 if van else 0.42
        cab_front, cab_rear = L / 2 - hood, -L / 2 + trunk
        side = W / 2 - 0.12
        taper = 0.12  # the cabin is narrower than the body
        cab = box(cab_rear, cab_front, -side + taper, side - taper, r=0.25)
        sky = 1.0 + 0.35 * np.clip(1.0 - np.abs(ub) * 1.4, 0, 1)  # sky reflection in the glass
        img = paint(img, cab, glass * sky[..., None])
        roof = box(cab_rear + rw, cab_front - ws, -side + taper + 0.1, side - taper - 0.1, r=0.18, soft=0.04)
        img = paint(img, roof, body[None, None, :] * (1.05 - 0.12 * ub**2)[..., None])
        if not van and rng.random() < 0.3:
            img = paint(img, box(cab_front - ws - 0.75, cab_front - ws - 0.15, -0.35, 0.35, r=0.08), glass)
        # panel lines: bonnet and boot edges
        for a0 in (cab_front + 0.02, cab_rear - 0.02):
            line = np.clip(1.0 - np.abs(a - a0) / 0.025, 0, 1) * (np.abs(b) < side - 0.05)
            img *= (1.0 - 0.25 * line)[..., None]
    # ambient occlusion along the silhouette and small texture noise
    img *= (1.0 - 0.35 * np.exp(-np.clip(edge, 0, None) / 0.07))[..., None]
    img += rng.standard_normal((h_px, w_px, 1)).astype(np.float32) * 2.0
    sprite = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    return VehicleLook(sprite=sprite, m_per_px=mpp, body_bgr=body.astype(np.float32), window_bgr=glass.astype(np.float32), corner_radius_m=float(radius),
                       length_m=float(L), width_m=float(W))  # fmt: skip
