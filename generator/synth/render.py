"""Rendering: vehicles onto the world canvas (plate + margin), the drone view, the roadside view.

The world canvas is the plate's pixel grid extended by a margin (so the
hovering view never sees an empty border); ``H_canvas_from_plate`` is a pure
translation. Vehicles are drawn with analytic, anti-aliased edges: each canvas
pixel centre is mapped to body coordinates and its coverage is the clipped
signed distance to the box edge, so the sub-pixel pose is in the pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from truebox.generator.geometry import apply_homography, box_corners
from truebox.generator.synth.camera import RoadsideCamera
from truebox.generator.synth.textures import PlateLayers, VehicleLook, edge_alpha, rounded_box_distance, smooth_noise

__all__ = ["Pose", "WorldCanvas", "CloudShadow", "DroneRenderer", "RoadsideRenderer", "merge_rects", "finish_frame"]


@dataclass(frozen=True)
class Pose:
    """A vehicle drawn at one instant: centre ``xy_m`` (2,), yaw, size and look."""

    xy_m: np.ndarray
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    look: VehicleLook


@dataclass(frozen=True)
class WorldCanvas:
    """The canvas geometry: size ``(w, h)``, offset of the plate in it, and the ground map.

    Attributes:
        size: canvas ``(width, height)`` px.
        offset_px: ``(ox, oy)``: plate pixel (0, 0) is canvas pixel (ox, oy).
        H_plate_from_ground: ``(3, 3)``.
    """

    size: tuple[int, int]
    offset_px: tuple[int, int]
    H_plate_from_ground: np.ndarray

    @cached_property
    def H_canvas_from_plate(self) -> np.ndarray:
        return np.array([[1.0, 0.0, self.offset_px[0]], [0.0, 1.0, self.offset_px[1]], [0.0, 0.0, 1.0]])

    @cached_property
    def H_canvas_from_ground(self) -> np.ndarray:
        return self.H_canvas_from_plate @ self.H_plate_from_ground

    @cached_property
    def H_ground_from_canvas(self) -> np.ndarray:
        return np.linalg.inv(self.H_canvas_from_ground)


def merge_rects(rects: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    """Merge overlapping ``(x0, y0, x1, y1)`` rectangles until none overlap."""
    out = [r for r in rects if r[2] > r[0] and r[3] > r[1]]
    changed = True
    while changed:
        changed = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    out[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    del out[j]
                    changed = True
                    break
            if changed:
                break
    return out


class CloudShadow:
    """A slowly drifting soft cloud shadow over the ground (multiplicative, low resolution).

    ``factor(t, H_target_from_canvas, size)`` returns the ``(h, w)`` float32
    brightness factor in a target image (drone frame or roadside canvas).
    """

    def __init__(self, rng: np.random.Generator, canvas_size: tuple[int, int], m_per_px: float, depth: float = 0.28, speed_mps: float = 1.2):
        self.scale = 8.0  # canvas px per cloud-map px
        w, h = canvas_size
        self.speed_px = speed_mps / m_per_px
        ang = rng.uniform(0, 2 * np.pi)
        self.dir = np.array([np.cos(ang), np.sin(ang)])
        cw, ch = int(np.ceil(w / self.scale)) + 1, int(np.ceil(h / self.scale)) + 1
        field = smooth_noise(rng, (ch * 2, cw * 2), cell_px=max(4.0, 25.0 / (m_per_px * self.scale)), octaves=3)
        cover = np.clip((field - 0.1) * 2.5, 0.0, 1.0)
        self.map = (1.0 - depth * cv2.GaussianBlur(cover, (0, 0), 3.0)).astype(np.float32)
        self.origin = np.array([cw * 0.5, ch * 0.5])

    def factor(self, t: float, H_target_from_canvas: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        shift = self.origin - self.dir * self.speed_px * t / self.scale
        # canvas px -> cloud-map px: scale down and shift with the wind
        M = np.array([[1 / self.scale, 0, shift[0]], [0, 1 / self.scale, shift[1]], [0, 0, 1.0]])
        small = (max(size[0] // 8, 2), max(size[1] // 8, 2))
        S = np.diag([size[0] / small[0], size[1] / small[1], 1.0])
        H_map_from_small = M @ np.linalg.inv(H_target_from_canvas) @ S
        low = cv2.warpPerspective(self.map, H_map_from_small, small, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT)
        return cv2.resize(low, size, interpolation=cv2.INTER_LINEAR)


def _ground_of(canvas: WorldCanvas, rect: tuple[int, int, int, int]) -> np.ndarray:
    """``(h, w, 2)`` ground coordinates (m) of the pixel centres in ``rect``."""
    x0, y0, x1, y1 = rect
    u, v = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
    return apply_homography(canvas.H_ground_from_canvas, np.stack([u, v], axis=-1))


def _body_coords(canvas: WorldCanvas, rect: tuple[int, int, int, int], xy_m: np.ndarray, yaw: float):
    """Body coordinates (a ahead, b left, metres) of the pixel centres in ``rect``."""
    g = _ground_of(canvas, rect)
    dx, dy = g[..., 0] - xy_m[0], g[..., 1] - xy_m[1]
    c, s = np.cos(yaw), np.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy


def _rect_of(points_canvas: np.ndarray, size: tuple[int, int], pad: int = 3) -> tuple[int, int, int, int] | None:
    lo = np.floor(np.nanmin(points_canvas, axis=0)).astype(int) - pad
    hi = np.ceil(np.nanmax(points_canvas, axis=0)).astype(int) + pad + 1
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], size[0]), min(hi[1], size[1])
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1), int(y1)


class DroneRenderer:
    """Composites vehicles on the plate and renders the hovering drone's frame.

    Settings (canvas, layers, shadow direction, noise) go to ``__init__``;
    ``render(t, poses, H_frame_from_plate, rng)`` makes one BGR uint8 frame.
    """

    def __init__(
        self,
        canvas: WorldCanvas,
        layers: PlateLayers,
        frame_size: tuple[int, int],
        m_per_px: float,
        sun_offset_per_m: tuple[float, float],
        cloud: CloudShadow | None,
        noise_sigma: float = 2.2,
        exposure_phase: float = 0.0,
        vignetting: float = 0.1,
        relief: tuple[float, float, float] | None = None,
    ):
        self.canvas = canvas
        self.layers = layers
        self.background = layers.composite()
        self.frame_size = frame_size
        self.m_per_px = m_per_px
        self.sun = np.asarray(sun_offset_per_m, dtype=np.float64)
        self.cloud = cloud
        self.noise_sigma = noise_sigma
        self.exposure_phase = exposure_phase
        # (nadir X, nadir Y, altitude), metres: tall bodies lean away from the nadir
        self.relief = relief
        self._sprites: dict[int, np.ndarray] = {}
        w, h = frame_size
        xx, yy = np.meshgrid(np.linspace(-1, 1, w, dtype=np.float32), np.linspace(-h / w, h / w, h, dtype=np.float32))
        self.vignette = (1.0 - vignetting * (xx * xx + yy * yy)).astype(np.float32)

    def _sprite_for(self, look: VehicleLook) -> np.ndarray:
        """The look's sprite, pre-blurred once to the plate resolution (no aliasing when minified)."""
        key = id(look)
        if key not in self._sprites:
            k = look.m_per_px / self.m_per_px
            self._sprites[key] = cv2.GaussianBlur(look.sprite, (0, 0), 0.5 / k) if k < 0.7 else look.sprite
        return self._sprites[key]

    def shadow_rect(self, p: Pose) -> tuple[int, int, int, int] | None:
        corners = box_corners(p.xy_m[None], p.yaw_rad, p.length_m + 0.6, p.width_m + 0.6)[0]
        pts = np.concatenate([corners, corners + self.sun * p.height_m])
        return _rect_of(apply_homography(self.canvas.H_canvas_from_ground, pts), self.canvas.size)

    def draw_shadow(self, img: np.ndarray, rect, p: Pose, strength: float = 0.5) -> None:
        """Darken ``img`` (float32, the ``rect``-sized region) under the vehicle's cast shadow.

        The shadow of a box-shaped body on the ground: the convex hull of its
        footprint and the footprint moved along the sun direction by the height,
        slightly inset, with a penumbra that widens with height.
        """
        foot = box_corners(p.xy_m[None], p.yaw_rad, p.length_m - 0.15, p.width_m - 0.15)[0]
        pts = np.concatenate([foot, foot + self.sun * p.height_m * 0.9])
        soft_px = (0.1 + 0.04 * p.height_m) / self.m_per_px
        cover = self._hull_cover(rect, pts, soft_px)
        img *= (1.0 - strength * cover)[..., None]

    def _hull_cover(self, rect, pts_ground: np.ndarray, soft_px: float) -> np.ndarray:
        """Soft coverage ``(h, w)`` of the convex hull of ground points ``(n, 2)`` over the pixels of ``rect``."""
        x0, y0, x1, y1 = rect
        hull_px = apply_homography(self.canvas.H_canvas_from_ground, pts_ground) - [x0, y0]
        hull = cv2.convexHull(hull_px.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        u, v = np.meshgrid(np.arange(x1 - x0, dtype=np.float64), np.arange(y1 - y0, dtype=np.float64))
        d = np.full(u.shape, -np.inf)
        e1, e2 = hull[1] - hull[0], hull[2 % len(hull)] - hull[0]
        orient = 1.0 if e1[0] * e2[1] - e1[1] * e2[0] > 0 else -1.0
        for i in range(len(hull)):
            p0, p1 = hull[i], hull[(i + 1) % len(hull)]
            e = p1 - p0
            n_len = np.hypot(e[0], e[1])
            if n_len < 1e-9:
                continue
            # outward distance of each pixel centre from this edge
            d = np.maximum(d, orient * ((u - p0[0]) * e[1] - (v - p0[1]) * e[0]) / n_len)
        return np.clip(0.5 - d / soft_px, 0.0, 1.0).astype(np.float32)

    def roof_pose(self, p: Pose) -> Pose:
        """Where the roof appears: the footprint scaled about the nadir by ``A / (A - h)`` (relief displacement)."""
        nx, ny, alt = self.relief
        k = alt / max(alt - p.height_m, 1e-3)
        nadir = np.array([nx, ny])
        return Pose(nadir + k * (p.xy_m - nadir), p.yaw_rad, p.length_m * k, p.width_m * k, p.height_m, p.look)

    def body_rect(self, p: Pose) -> tuple[int, int, int, int] | None:
        corners = box_corners(p.xy_m[None], p.yaw_rad, p.length_m, p.width_m)[0]
        if self.relief is not None:
            r = self.roof_pose(p)
            corners = np.concatenate([corners, box_corners(r.xy_m[None], r.yaw_rad, r.length_m, r.width_m)[0]])
        return _rect_of(apply_homography(self.canvas.H_canvas_from_ground, corners), self.canvas.size)

    def draw_leaning_body(self, img: np.ndarray, rect, p: Pose) -> None:
        """A body of height h seen from a finite altitude: shaded side panels up to the displaced roof."""
        roof = self.roof_pose(p)
        foot = box_corners(p.xy_m[None], p.yaw_rad, p.length_m, p.width_m)[0]
        top = box_corners(roof.xy_m[None], roof.yaw_rad, roof.length_m, roof.width_m)[0]
        cover = self._hull_cover(rect, np.concatenate([foot, top]), 1.0)[..., None]
        side = p.look.body_bgr.astype(np.float32) * 0.62
        img *= 1.0 - cover
        img += side * cover
        self.draw_body(img, rect, roof)

    def draw_body(self, img: np.ndarray, rect, p: Pose) -> None:
        """Paint the vehicle's top view into ``img`` (float32, the ``rect``-sized region) with anti-aliased box edges."""
        a, b = _body_coords(self.canvas, rect, p.xy_m, p.yaw_rad)
        # the sprite was made for the look's own size; a displaced roof is the same texture, scaled
        sa = p.look.length_m / p.length_m if p.look.length_m > 0 else 1.0
        sb = p.look.width_m / p.width_m if p.look.width_m > 0 else 1.0
        d = rounded_box_distance(a, b, p.length_m / 2, p.width_m / 2, p.look.corner_radius_m / sa)
        alpha = edge_alpha(d / self.m_per_px)
        cx, cy = p.look.centre_px
        mx = (a * sa / p.look.m_per_px + cx).astype(np.float32)
        my = (cy - b * sb / p.look.m_per_px).astype(np.float32)
        col = cv2.remap(self._sprite_for(p.look), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
        img *= (1.0 - alpha)[..., None]
        img += col * alpha[..., None]

    def compose(self, t: float, poses: list[Pose], extra: list[tuple[np.ndarray, float]] = ()) -> np.ndarray:
        """World canvas with the vehicles (and round distractors ``(xy_m, radius_m)``) at time ``t``, uint8."""
        canvas = self.background.copy()
        rects = []
        items = []
        for p in poses:
            sr, br = self.shadow_rect(p), self.body_rect(p)
            if sr is None and br is None:
                continue
            items.append((p, sr, br))
            rects += [r for r in (sr, br) if r is not None]
        walkers = []
        for xy, r_m in extra:
            pr = self.walker_rect(xy, r_m)
            if pr is not None:
                walkers.append((xy, r_m, pr))
                rects.append(pr)
        if not rects:
            return canvas
        for (x0, y0, x1, y1) in merge_rects(rects):
            region = self.layers.ground[y0:y1, x0:x1].astype(np.float32)
            self._draw_in(region, (x0, y0, x1, y1), items, walkers)
            a = self.layers.tree_alpha[y0:y1, x0:x1, None]
            region = region * (1.0 - a) + self.layers.tree_bgr[y0:y1, x0:x1].astype(np.float32) * a
            canvas[y0:y1, x0:x1] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
        return canvas

    def walker_rect(self, xy: np.ndarray, r_m: float) -> tuple[int, int, int, int] | None:
        pts = np.array([xy - 1.2 * r_m, xy + 1.2 * r_m, xy + self.sun * 1.7 + r_m, xy + self.sun * 1.7 - r_m])
        return _rect_of(apply_homography(self.canvas.H_canvas_from_ground, pts), self.canvas.size)

    def _draw_in(self, region: np.ndarray, rect, items, walkers) -> None:
        """Draw shadows then bodies of everything touching ``rect`` into ``region`` (float32, rect-sized)."""
        X0, Y0, X1, Y1 = rect

        def clip(r):
            if r is None:
                return None
            x0, y0, x1, y1 = max(r[0], X0), max(r[1], Y0), min(r[2], X1), min(r[3], Y1)
            return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

        view = _Offset(region, X0, Y0)
        for p, sr, _ in items:
            r = clip(sr)
            if r is not None:
                self.draw_shadow(view.at(r), r, p)
        for xy, r_m, wr in walkers:
            r = clip(wr)
            if r is not None:
                self._draw_walker(view.at(r), r, xy, r_m)
        for p, _, br in items:
            r = clip(br)
            if r is not None:
                if self.relief is not None and p.height_m > 0:
                    self.draw_leaning_body(view.at(r), r, p)
                else:
                    self.draw_body(view.at(r), r, p)

    def _draw_walker(self, sub: np.ndarray, r, xy: np.ndarray, r_m: float) -> None:
        """A pedestrian seen from above: a soft shadow, shoulders, a dark head (float32 ``sub`` of ``r``)."""
        g = _ground_of(self.canvas, r)
        inv = 1.0 / self.m_per_px
        shadow = tuple((xy + self.sun * f, r_m * 0.55, "shadow") for f in (0.4, 0.8, 1.2, 1.6))
        for centre, rad, mode in shadow + ((xy, r_m, "body"), (xy, r_m * 0.45, "head")):
            al = edge_alpha((rad - np.hypot(g[..., 0] - centre[0], g[..., 1] - centre[1])) * inv)[..., None]
            if mode == "shadow":
                sub *= 1.0 - 0.2 * al
            elif mode == "body":
                sub[...] = sub * (1 - al) + np.float32(150) * al
            else:
                sub[...] = sub * (1 - al) + np.float32(35) * al

    def render(self, t: float, poses: list[Pose], H_frame_from_plate: np.ndarray, rng: np.random.Generator, extra=()) -> np.ndarray:
        """The drone frame at time ``t``: composite, warp by the hover homography, light, noise. ``(h, w, 3)`` uint8."""
        canvas = self.compose(t, poses, extra)
        H = H_frame_from_plate @ np.linalg.inv(self.canvas.H_canvas_from_plate)
        frame = cv2.warpPerspective(canvas, H, self.frame_size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        # lens vignetting and a slow auto-exposure drift on top of the cloud shadow
        factor = self.vignette * np.float32(1.0 + 0.02 * np.sin(2 * np.pi * t / 7.0 + self.exposure_phase))
        if self.cloud is not None:
            factor = factor * self.cloud.factor(t, H, self.frame_size)
        return finish_frame(frame, factor, rng, self.noise_sigma)


def finish_frame(image: np.ndarray, factor: np.ndarray | None, rng: np.random.Generator, noise_sigma: float) -> np.ndarray:
    """Brightness factor ``(h, w)`` (light) and sensor noise on a uint8 ``(h, w, 3)`` image.

    Saturating 8-bit OpenCV passes only: the noise is split into its positive
    and negative parts (one of them is zero per sample), so ``clip(x + n)`` is
    ``(x + n+) - n-`` with saturation, several times faster than numpy at 4K.
    """
    from scipy.special import ndtri

    out = image
    if factor is not None:
        f8 = np.clip(factor * 255.0 + 0.5, 0, 255).astype(np.uint8)
        out = cv2.multiply(out, cv2.merge([f8, f8, f8]), scale=1.0 / 255.0)
    lut = np.clip(np.rint(noise_sigma * ndtri((np.arange(256) + 0.5) / 256.0)), -127, 127)
    raw = np.frombuffer(rng.bytes(out.size), np.uint8).reshape(out.shape)
    pos = cv2.LUT(raw, np.maximum(lut, 0).astype(np.uint8))
    neg = cv2.LUT(raw, np.maximum(-lut, 0).astype(np.uint8))
    return cv2.subtract(cv2.add(out, pos), neg)


class _Offset:
    """A rect-sized float32 array addressed in canvas coordinates."""

    def __init__(self, arr: np.ndarray, x0: int, y0: int):
        self.arr, self.x0, self.y0 = arr, x0, y0

    def at(self, r):
        x0, y0, x1, y1 = r
        return self.arr[y0 - self.y0 : y1 - self.y0, x0 - self.x0 : x1 - self.x0]


class RoadsideRenderer:
    """Renders the roadside camera: ground plane by homography, vehicles as shaded cuboids, lens distortion.

    ``render(t, poses, rng)`` returns the raw (distorted) ``(h, w, 3)`` uint8 frame.
    """

    def __init__(self, camera: RoadsideCamera, canvas: WorldCanvas, drone: DroneRenderer, cloud: CloudShadow | None, noise_sigma: float = 2.0):
        self.cam = camera
        self.canvas = canvas
        self.drone = drone
        self.cloud = cloud
        self.noise_sigma = noise_sigma
        w, h = camera.size
        self.map_x, self.map_y, self.K_pad = camera.undistort_map(pad_px=0)
        lo = np.floor(min(self.map_x.min(), 0.0)), np.floor(min(self.map_y.min(), 0.0))
        hi = np.ceil(max(self.map_x.max(), w)), np.ceil(max(self.map_y.max(), h))
        self.pad = (int(-lo[0]) + 2, int(-lo[1]) + 2)
        self.map_x += self.pad[0]
        self.map_y += self.pad[1]
        self.K_pad = camera.K.copy()
        self.K_pad[0, 2] += self.pad[0]
        self.K_pad[1, 2] += self.pad[1]
        self.ext_size = (int(hi[0] - lo[0]) + 4, int(hi[1] - lo[1]) + 4)
        Hg = self.K_pad @ np.column_stack([camera.R[:, 0], camera.R[:, 1], camera.t])
        self.H_ext_from_canvas = Hg @ canvas.H_ground_from_canvas
        # sky / far field: pixels whose ray misses the ground in front of the camera, or lands far away
        ew, eh = self.ext_size
        u, v = np.meshgrid(np.arange(ew, dtype=np.float64), np.arange(eh, dtype=np.float64))
        g = apply_homography(np.linalg.inv(Hg), np.stack([u, v], axis=-1))
        rays = np.stack([(u - self.K_pad[0, 2]) / self.K_pad[0, 0], (v - self.K_pad[1, 2]) / self.K_pad[1, 1], np.ones_like(u)], -1)
        down = (rays @ camera.R)[..., 2] < -1e-3
        dist = np.hypot(g[..., 0] - camera.centre_m[0], g[..., 1] - camera.centre_m[1])
        # beyond the canvas the ground continues as its mirror image, fading into haze with distance
        fog = np.where(down, 1.0 - np.exp(-np.clip(dist, 0, 1e4) / 90.0), 1.0).astype(np.float32)
        self.ground_mask = cv2.GaussianBlur(1.0 - fog, (0, 0), 0.7)
        sky = np.empty((eh, ew, 3), np.float32)
        elev = np.clip((rays @ camera.R)[..., 2] / np.linalg.norm(rays, axis=-1), 0, 1)
        sky[...] = np.array([235, 215, 200], np.float32) * (1 - elev[..., None]) + np.array([200, 150, 110], np.float32) * elev[..., None]
        haze = np.array([200, 195, 190], np.float32)
        far = np.where(down[..., None], haze, sky)
        self.sky_term = (far * (1.0 - self.ground_mask[..., None])).astype(np.float32)

    def _faces(self, p: Pose):
        base = box_corners(p.xy_m[None], p.yaw_rad, p.length_m, p.width_m)[0]
        pts = np.concatenate([np.column_stack([base, np.zeros(4)]), np.column_stack([base, np.full(4, p.height_m)])])
        return pts

    def render(self, t: float, poses: list[Pose], rng: np.random.Generator) -> np.ndarray:
        """The raw roadside frame at drone-clock time ``t``."""
        ground = self.drone.layers.ground.copy()
        for p in poses:  # vehicle shadows on the ground plane, drawn only where they fall
            r = self.drone.shadow_rect(p)
            if r is not None:
                x0, y0, x1, y1 = r
                patch = ground[y0:y1, x0:x1].astype(np.float32)
                self.drone.draw_shadow(patch, r, p)
                ground[y0:y1, x0:x1] = np.clip(patch + 0.5, 0, 255).astype(np.uint8)
        img = cv2.warpPerspective(ground, self.H_ext_from_canvas, self.ext_size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)
        img = img.astype(np.float32)
        if self.cloud is not None:
            img *= (self.cloud.factor(t, self.H_ext_from_canvas, self.ext_size) * self.ground_mask)[..., None]
        else:
            img *= self.ground_mask[..., None]
        img += self.sky_term
        centre = self.cam.centre_m
        order = sorted(poses, key=lambda p: -float(np.hypot(*(p.xy_m - centre[:2]))))
        for p in order:
            self._draw_cuboid(img, p)
        raw = cv2.remap(img, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return finish_frame(np.clip(raw + 0.5, 0, 255).astype(np.uint8), None, rng, self.noise_sigma)

    def _draw_cuboid(self, img: np.ndarray, p: Pose) -> None:
        pts = self._faces(p)
        pc = pts @ self.cam.R.T + self.cam.t
        if (pc[:, 2] < 0.5).any():
            return
        uv = (pc[:, :2] / pc[:, 2:3]) @ self.K_pad[:2, :2].T + self.K_pad[:2, 2]
        ew, eh = self.ext_size
        if uv[:, 0].max() < 0 or uv[:, 1].max() < 0 or uv[:, 0].min() >= ew or uv[:, 1].min() >= eh:
            return
        c = self.cam.centre_m
        body = p.look.body_bgr.astype(np.float32)
        glass = p.look.window_bgr.astype(np.float32)
        # faces: indices into the 8 corners (FL FR RR RL bottom, then top), outward normal, shade
        fwd = np.array([np.cos(p.yaw_rad), np.sin(p.yaw_rad), 0.0])
        left = np.array([-fwd[1], fwd[0], 0.0])
        faces = [
            ((0, 1, 5, 4), fwd, 0.85, "front"),
            ((2, 3, 7, 6), -fwd, 0.75, "rear"),
            ((3, 0, 4, 7), left, 0.7, "side"),
            ((1, 2, 6, 5), -left, 0.65, "side"),
            ((4, 5, 6, 7), np.array([0.0, 0.0, 1.0]), 1.0, "top"),
        ]
        shift = 4
        for idx, normal, shade, kind in faces:
            centre_f = pts[list(idx)].mean(axis=0)
            if np.dot(normal, c - centre_f) <= 0:
                continue
            quad = uv[list(idx)]
            cv2.fillConvexPoly(img, np.round(quad * (1 << shift)).astype(np.int32), (body * shade).tolist(), cv2.LINE_AA, shift)
            if kind in ("front", "rear", "side"):
                # glass band in the upper part, dark wheel band at the bottom
                b0, b1, t0, t1 = quad[0], quad[1], quad[3], quad[2]
                lo_f, hi_f = (0.55, 0.9) if kind != "side" or p.height_m < 2.5 else (0.6, 0.85)
                inset = 0.08 if kind != "side" else 0.12
                def lerp(f_len, f_h):
                    bottom = b0 + (b1 - b0) * f_len
                    top = t0 + (t1 - t0) * f_len
                    return bottom + (top - bottom) * f_h
                win = np.array([lerp(inset, lo_f), lerp(1 - inset, lo_f), lerp(1 - inset, hi_f), lerp(inset, hi_f)])
                cv2.fillConvexPoly(img, np.round(win * (1 << shift)).astype(np.int32), (glass * (shade + 0.2)).tolist(), cv2.LINE_AA, shift)
                wheel = np.array([lerp(0.0, 0.0), lerp(1.0, 0.0), lerp(1.0, 0.18), lerp(0.0, 0.18)])
                cv2.fillConvexPoly(img, np.round(wheel * (1 << shift)).astype(np.int32), (20.0, 20.0, 22.0), cv2.LINE_AA, shift)
