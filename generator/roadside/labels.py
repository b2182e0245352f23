"""Per-roadside-frame labels: footprint quads, 3D cuboids, 2D boxes, truncation, occlusion, kinematics.

Drone tracks (ground frame, drone clock) are interpolated to each roadside frame's time
(drone time = roadside time - ``time_offset_s``): linear in position and in the yaw unwrapped
per track, linear in the kinematic columns; never nearest-frame, never outside a track's
time span or across a gap longer than ``max_gap_s``.

Each vehicle is a cuboid on the ground plane: footprint = the oriented box (length x width)
at Z = 0, top at Z = the class height. Corners come in DESIGN order (FL, FR, RR, RL; bottom
then top) and are exact projections through the lens model into the pixels of the emitted
frames (raw distorted frames by default, rectified with the same K on request).

Camera-frame 3D box (KITTI / Rope3D style): ``center_cam_m`` is the box's 3D centre (half
the height above the ground) in the OpenCV camera frame; ``size_lwh_m`` = length, width,
height; ``yaw_cam_rad`` is KITTI's ``rotation_y``: the rotation about the camera's y axis
that takes the camera x axis to the vehicle's heading, i.e. ``atan2(-f_z, f_x)`` for the
heading unit vector ``f`` in camera coordinates (0: heading along +x, image right;
-pi/2: heading away from the camera). For a pitched camera ``f`` is projected onto the
camera's x-z plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from truebox.generator.geometry import box_corners, wrap_angle
from truebox.generator.roadside.calibration import RoadsideCalibration
from truebox.generator.roadside.occlusion import CameraBoxes, OcclusionRaster
from truebox.generator.roadside.polygon import clip_by_convex, convex_hull, densify, polygon_area
from truebox.schemas import tracks as T

__all__ = [
    "KINEMATIC_COLUMNS",
    "TrackSeries",
    "TrackStates",
    "FrameLabels",
    "FrameGeometry",
    "LabelError",
    "label_frame",
    "label_frames",
    "label_states",
    "occlusion_levels",
]

# Kinematic columns carried to the labels (interpolated linearly; slip as an angle).
KINEMATIC_COLUMNS = (T.SPEED_MPS, T.V_LON_MPS, T.V_LAT_MPS, T.YAW_RATE_RADPS, T.SLIP_RAD, T.A_LON_MPS2, T.A_LAT_MPS2)
_NEEDED = (T.TIME_S, T.TRACK_ID, T.CLASS, T.LENGTH_M, T.WIDTH_M, T.X_M, T.Y_M, T.YAW_RAD)

# occlusion_level from the visible fraction (KITTI-like: 0 fully visible, 1 partly, 2 largely, 3 unknown)
FULLY_VISIBLE = 0.95
PARTLY_VISIBLE = 0.5


class LabelError(ValueError):
    """Tracks or classes that cannot be labelled; the message names the column, track or class."""


# -- tracks over time -----------------------------------------------------------------


@dataclass(frozen=True)
class TrackStates:
    """Vehicles alive at one drone time (n of them), ground frame.

    Attributes:
        track_id: ``(n,)`` int64; class_name: ``(n,)`` object (str).
        length_m, width_m, x_m, y_m: ``(n,)`` metres; yaw_rad: ``(n,)`` wrapped to (-pi, pi].
        kinematics: column name -> ``(n,)`` values (KINEMATIC_COLUMNS; NaN where unknown).
    """

    track_id: np.ndarray
    class_name: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    kinematics: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


@dataclass(frozen=True)
class TrackSeries:
    """All tracks of a tracks table as per-track time series (rows sorted by track, then time).

    Attributes:
        track_id: ``(k,)`` int64; class_name: ``(k,)`` object; length_m, width_m: ``(k,)``
            (per-track median; the body is rigid).
        offsets: ``(k + 1,)`` int64: track j owns rows ``offsets[j]:offsets[j + 1]``.
        time_s: ``(N,)`` drone time, strictly increasing within a track.
        x_m, y_m: ``(N,)``; yaw_rad: ``(N,)`` unwrapped within each track.
        kinematics: column -> ``(N,)``.
        max_gap_s: no interpolation across a gap longer than this.
    """

    track_id: np.ndarray
    class_name: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    offsets: np.ndarray
    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    kinematics: dict[str, np.ndarray]
    max_gap_s: float = 0.5

    def __len__(self) -> int:
        return int(self.track_id.shape[0])

    @classmethod
    def from_table(cls, table, *, max_gap_s: float = 0.5, source: str = "tracks") -> "TrackSeries":
        """Build from a ``pyarrow.Table`` with the tracks-table columns (``schemas/tracks.py``).

        Raises LabelError naming missing columns, or a track with repeated times.
        """
        names = set(table.column_names)
        missing = [c for c in _NEEDED if c not in names]
        if missing:
            raise LabelError(f"{source}: missing columns {missing} (expected the tracks table of schemas/tracks.py)")
        col = {c: table.column(c).to_numpy(zero_copy_only=False) for c in _NEEDED}
        n = len(col[T.TIME_S])
        kin = {
            c: (np.asarray(table.column(c).to_numpy(zero_copy_only=False), dtype=np.float64) if c in names else np.full(n, np.nan))
            for c in KINEMATIC_COLUMNS
        }
        tid = np.asarray(col[T.TRACK_ID], dtype=np.int64)
        t = np.asarray(col[T.TIME_S], dtype=np.float64)
        for c in (T.TIME_S, T.X_M, T.Y_M, T.YAW_RAD, T.LENGTH_M, T.WIDTH_M):
            bad = ~np.isfinite(np.asarray(col[c], dtype=np.float64))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise LabelError(f"{source}: column {c!r} is not finite in {int(bad.sum())} rows (first: track {tid[i]}, time {t[i]})")
        order = np.lexsort((t, tid))
        tid, t = tid[order], t[order]
        kin = {c: v[order] for c, v in kin.items()}
        starts = np.flatnonzero(np.r_[True, tid[1:] != tid[:-1]])
        offsets = np.r_[starts, n].astype(np.int64)
        same = (tid[1:] == tid[:-1]) & (np.diff(t) <= 0)
        if same.any():
            i = int(np.flatnonzero(same)[0])
            raise LabelError(f"{source}: track {tid[i]} has two rows at time {t[i]} s")
        yaw = np.asarray(col[T.YAW_RAD], dtype=np.float64)[order]
        for a, b in zip(offsets[:-1], offsets[1:]):
            yaw[a:b] = np.unwrap(yaw[a:b])
        cls_col = np.asarray(col[T.CLASS], dtype=object)[order]
        length = np.asarray(col[T.LENGTH_M], dtype=np.float64)[order]
        width = np.asarray(col[T.WIDTH_M], dtype=np.float64)[order]
        return cls(
            track_id=tid[starts],
            class_name=cls_col[starts],
            length_m=np.array([np.median(length[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]),
            width_m=np.array([np.median(width[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]),
            offsets=offsets,
            time_s=t,
            x_m=np.asarray(col[T.X_M], dtype=np.float64)[order],
            y_m=np.asarray(col[T.Y_M], dtype=np.float64)[order],
            yaw_rad=yaw,
            kinematics=kin,
            max_gap_s=float(max_gap_s),
        )

    def states_at(self, times_s: np.ndarray) -> list[TrackStates]:
        """Interpolated states at each drone time in ``(m,)`` ``times_s``, one TrackStates per time."""
        ts = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        m = ts.shape[0]
        parts: list[tuple] = []  # per track: (time indices, track index, x, y, yaw, kinematics)
        for j in range(len(self)):
            a, b = int(self.offsets[j]), int(self.offsets[j + 1])
            tt = self.time_s[a:b]
            alive = (ts >= tt[0] - 1e-9) & (ts <= tt[-1] + 1e-9)
            if not alive.any():
                continue
            idx = np.flatnonzero(alive)
            q = ts[idx]
            if b - a == 1:
                i0 = np.zeros(q.shape, dtype=int)
                i1 = i0
                f = np.zeros(q.shape)
            else:
                i0 = np.clip(np.searchsorted(tt, q, side="right") - 1, 0, b - a - 2)
                i1 = i0 + 1
                f = np.clip((q - tt[i0]) / (tt[i1] - tt[i0]), 0.0, 1.0)
                ok = (tt[i1] - tt[i0]) <= self.max_gap_s + 1e-9
                idx, i0, i1, f = idx[ok], i0[ok], i1[ok], f[ok]
            i0, i1 = i0 + a, i1 + a

            def lerp(v: np.ndarray) -> np.ndarray:
                v0, v1 = v[i0], v[i1]
                return np.where(f == 0, v0, np.where(f == 1, v1, v0 + f * (v1 - v0)))

            kin = {}
            for c, v in self.kinematics.items():
                if c == T.SLIP_RAD:
                    d = wrap_angle(v[i1] - v[i0])
                    kin[c] = wrap_angle(np.where(f == 0, v[i0], v[i0] + f * d))
                else:
                    kin[c] = lerp(v)
            parts.append((idx, np.full(idx.shape, j), lerp(self.x_m), lerp(self.y_m), wrap_angle(lerp(self.yaw_rad)), kin))
        if parts:
            when = np.concatenate([p[0] for p in parts])
            order = np.argsort(when, kind="stable")
            when = when[order]
            track = np.concatenate([p[1] for p in parts])[order]
            x, y, yaw = (np.concatenate([p[k] for p in parts])[order] for k in (2, 3, 4))
            kin_all = {c: np.concatenate([p[5][c] for p in parts])[order] for c in self.kinematics}
            bounds = np.searchsorted(when, np.arange(m + 1))
        else:
            track = np.zeros(0, dtype=np.int64)
            x = y = yaw = np.zeros(0)
            kin_all = {c: np.zeros(0) for c in self.kinematics}
            bounds = np.zeros(m + 1, dtype=int)
        out = []
        for k in range(m):
            sl = slice(int(bounds[k]), int(bounds[k + 1]))
            js = track[sl]
            out.append(
                TrackStates(
                    track_id=self.track_id[js], class_name=self.class_name[js], length_m=self.length_m[js],
                    width_m=self.width_m[js], x_m=x[sl], y_m=y[sl], yaw_rad=yaw[sl],
                    kinematics={c: v[sl] for c, v in kin_all.items()},
                )  # fmt: skip
            )
        return out


# -- labels --------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameLabels:
    """Labels of one roadside frame; n objects, arrays aligned.

    Attributes:
        time_s: roadside frame time (roadside clock); drone_time_s: the drone time it maps to.
        track_id: ``(n,)`` int64; class_name: ``(n,)`` object (str).
        bbox_xyxy: ``(n, 4)`` float32 tight box of the cuboid's silhouette within the image,
            ``[u0, v0, u1, v1]`` pixels of the emitted frame, clipped to ``[0, W] x [0, H]``.
        quad_px: ``(n, 4, 2)`` float32 footprint corners FL, FR, RR, RL (may lie outside the image).
        cuboid_px: ``(n, 8, 2)`` float32: bottom FL FR RR RL, then top FL FR RR RL.
        truncation: ``(n,)`` share of the silhouette's area (rectified plane) outside the field of view.
        visible_fraction: ``(n,)`` share of the in-image silhouette not hidden by a nearer box.
        occlusion_level: ``(n,)`` int8: 0 fully visible (>= 0.95), 1 partly (>= 0.5), 2 largely, 3 unknown (too small to raster).
        center_cam_m: ``(n, 3)`` 3D box centre, camera frame; size_lwh_m: ``(n, 3)``;
        yaw_cam_rad: ``(n,)`` KITTI rotation_y (module docstring); distance_m: ``(n,)`` camera centre to box centre.
        x_m, y_m, yaw_rad, speed_mps, v_lon_mps, v_lat_mps, yaw_rate_radps, slip_rad,
        a_lon_mps2, a_lat_mps2: ``(n,)`` kinematics at C, ground frame, at drone_time_s.
    """

    time_s: float
    drone_time_s: float
    track_id: np.ndarray
    class_name: np.ndarray
    bbox_xyxy: np.ndarray
    quad_px: np.ndarray
    cuboid_px: np.ndarray
    truncation: np.ndarray
    visible_fraction: np.ndarray
    occlusion_level: np.ndarray
    center_cam_m: np.ndarray
    size_lwh_m: np.ndarray
    yaw_cam_rad: np.ndarray
    distance_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    v_lon_mps: np.ndarray
    v_lat_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    slip_rad: np.ndarray
    a_lon_mps2: np.ndarray
    a_lat_mps2: np.ndarray

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


class FrameGeometry:
    """Per-camera constants reused across frames: the field-of-view polygon and the occlusion raster.

    Args:
        calib: the roadside calibration.
        rectified: labels in rectified pixels instead of raw ones.
        stride_px: occlusion raster cell size.
        border_step_px: spacing of the image-border samples that bound the field of view.
    """

    def __init__(self, calib: RoadsideCalibration, *, rectified: bool = False, stride_px: float = 2.0, border_step_px: float = 2.0):
        self.calib = calib
        self.lens = calib.lens
        self.rectified = rectified
        w, h = calib.image_size
        rect = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        if rectified:
            self.fov_ideal = rect
        else:
            border = densify(rect, border_step_px)
            self.fov_ideal = self.lens.undistort_pixels(border)
        self.raster = OcclusionRaster(self.lens, calib.image_size, rectified=rectified, stride_px=stride_px)


def occlusion_levels(visible_fraction: np.ndarray, cells: np.ndarray, min_cells: int = 4) -> np.ndarray:
    """``(n,)`` visible fractions and raster cell counts -> ``(n,)`` int8 KITTI-like levels."""
    vf = np.asarray(visible_fraction, dtype=np.float64)
    lvl = np.where(vf >= FULLY_VISIBLE, 0, np.where(vf >= PARTLY_VISIBLE, 1, 2))
    return np.where(np.asarray(cells) < min_cells, 3, lvl).astype(np.int8)


def _empty_labels(time_s: float, drone_time_s: float) -> FrameLabels:
    z = np.zeros(0)
    return FrameLabels(
        time_s, drone_time_s, np.zeros(0, np.int64), np.zeros(0, object), np.zeros((0, 4), np.float32),
        np.zeros((0, 4, 2), np.float32), np.zeros((0, 8, 2), np.float32), z, z, np.zeros(0, np.int8),
        np.zeros((0, 3)), np.zeros((0, 3)), z, z, z, z, z, z, z, z, z, z, z, z,
    )  # fmt: skip


def _heights(class_name: np.ndarray, track_id: np.ndarray, classes: dict) -> np.ndarray:
    out = np.empty(len(class_name))
    for i, c in enumerate(class_name):
        vc = classes.get(c)
        if vc is None:
            raise LabelError(f"class {c!r} of track {int(track_id[i])} is not in vehicles.classes ({', '.join(sorted(classes))})")
        out[i] = vc.height_m
    return out


def label_states(
    states: TrackStates,
    geom: FrameGeometry,
    time_s_roadside: float,
    drone_time_s: float,
    classes: dict,
    *,
    near_m: float = 0.1,
) -> FrameLabels:
    """Labels of one frame from already-interpolated ground-frame states (see :func:`label_frame`)."""
    calib, lens = geom.calib, geom.lens
    n = len(states)
    if n == 0:
        return _empty_labels(time_s_roadside, drone_time_s)
    height = _heights(states.class_name, states.track_id, classes)
    xy = np.stack([states.x_m, states.y_m], axis=-1)
    foot = box_corners(xy, states.yaw_rad, states.length_m, states.width_m)  # (n, 4, 2)
    world = np.concatenate(
        [np.concatenate([foot, np.zeros((n, 4, 1))], -1), np.concatenate([foot, np.broadcast_to(height[:, None, None], (n, 4, 1))], -1)],
        axis=1,
    )  # (n, 8, 3)
    cam = calib.ground_to_camera(world)
    in_front = (cam[..., 2] > near_m).all(axis=1)
    ideal = lens.project(cam, rectified=True)  # (n, 8, 2)
    emitted = ideal if geom.rectified else lens.project(cam, rectified=False)
    w, h = calib.image_size
    keep, trunc, bbox = [], [], []
    for i in np.flatnonzero(in_front):
        hull = convex_hull(ideal[i])
        area = polygon_area(hull)
        if area <= 0:
            continue
        if geom.rectified:
            boundary = hull
        else:
            # Straight edges bend under distortion: bound the distorted silhouette from dense samples.
            boundary = lens.distort_pixels(densify(hull, 1.0))
        if np.all((boundary >= 0) & (boundary <= [w, h])):
            a_in, pts = area, boundary  # wholly inside: nothing to clip
        else:
            inside = clip_by_convex(geom.fov_ideal, hull)
            a_in = abs(polygon_area(inside))
            if inside.shape[0] < 3 or a_in <= 1e-9:
                continue
            if geom.rectified:
                pts = inside
            else:
                pts = lens.distort_pixels(densify(inside, 1.0))
                tol = 0.5  # drop the zero-width bridges a non-convex field of view leaves outside it
                pts = pts[(pts[:, 0] >= -tol) & (pts[:, 0] <= w + tol) & (pts[:, 1] >= -tol) & (pts[:, 1] <= h + tol)]
                if pts.shape[0] == 0:
                    continue
        lo = np.clip(pts.min(axis=0), 0, [w, h])
        hi = np.clip(pts.max(axis=0), 0, [w, h])
        if hi[0] - lo[0] <= 0 or hi[1] - lo[1] <= 0:
            continue
        keep.append(i)
        outside = 1.0 - a_in / area
        trunc.append(float(np.clip(outside, 0.0, 1.0)) if outside > 1e-9 else 0.0)
        bbox.append([lo[0], lo[1], hi[0], hi[1]])
    if not keep:
        return _empty_labels(time_s_roadside, drone_time_s)
    k = np.asarray(keep)
    yaw = states.yaw_rad[k]
    fwd_w = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], -1)
    left_w = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1)
    up_w = np.broadcast_to([0.0, 0.0, 1.0], fwd_w.shape)
    R = calib.R
    axes = np.stack([fwd_w @ R.T, left_w @ R.T, up_w @ R.T], axis=1)  # (m, 3, 3) rows in camera coords
    center = cam[k].mean(axis=1)
    size = np.stack([states.length_m[k], states.width_m[k], height[k]], -1)
    boxes = CameraBoxes(center_m=center, axes=axes, half_size_m=size / 2.0, window_px=np.asarray(bbox))
    vf, cells = geom.raster.visible_fractions(boxes)
    f = axes[:, 0]
    kin = states.kinematics
    return FrameLabels(
        time_s=float(time_s_roadside),
        drone_time_s=float(drone_time_s),
        track_id=states.track_id[k].astype(np.int64),
        class_name=np.asarray(states.class_name[k], dtype=object),
        bbox_xyxy=np.asarray(bbox, dtype=np.float32),
        quad_px=emitted[k, :4].astype(np.float32),
        cuboid_px=emitted[k].astype(np.float32),
        truncation=np.asarray(trunc),
        visible_fraction=vf,
        occlusion_level=occlusion_levels(vf, cells, geom.raster.min_cells),
        center_cam_m=center,
        size_lwh_m=size,
        yaw_cam_rad=wrap_angle(np.arctan2(-f[:, 2], f[:, 0])),
        distance_m=np.linalg.norm(center, axis=1),
        x_m=states.x_m[k],
        y_m=states.y_m[k],
        yaw_rad=yaw,
        speed_mps=kin[T.SPEED_MPS][k],
        v_lon_mps=kin[T.V_LON_MPS][k],
        v_lat_mps=kin[T.V_LAT_MPS][k],
        yaw_rate_radps=kin[T.YAW_RATE_RADPS][k],
        slip_rad=kin[T.SLIP_RAD][k],
        a_lon_mps2=kin[T.A_LON_MPS2][k],
        a_lat_mps2=kin[T.A_LAT_MPS2][k],
    )


def label_frame(
    tracks: TrackSeries,
    calib: RoadsideCalibration,
    time_s_roadside: float,
    classes: dict,
    *,
    rectified: bool = False,
    geometry: FrameGeometry | None = None,
) -> FrameLabels:
    """Labels of the roadside frame at ``time_s_roadside`` (roadside clock, seconds).

    Args:
        tracks: all tracks (``TrackSeries.from_table(tracks_table)``).
        calib: roadside calibration; drone time = roadside time - ``calib.time_offset_s``.
        classes: class name -> ``VehicleClass`` (``spec.vehicles.classes``) for the heights.
        rectified: labels in rectified-frame pixels instead of raw ones.
        geometry: reuse a FrameGeometry across frames (built from ``calib`` if None).

    Objects with a corner behind the camera (z <= 0.1 m) or no part in the image are dropped.
    """
    geom = geometry or FrameGeometry(calib, rectified=rectified)
    if geom.rectified != rectified:
        raise ValueError("geometry was built for the other pixel kind (rectified vs raw)")
    drone_t = float(time_s_roadside) - calib.time_offset_s
    return label_states(tracks.states_at(np.array([drone_t]))[0], geom, time_s_roadside, drone_t, classes)


def label_frames(
    tracks_table,
    calib: RoadsideCalibration,
    roadside_times_s: np.ndarray,
    classes: dict,
    *,
    rectified: bool = False,
    max_gap_s: float = 0.5,
    stride_px: float = 2.0,
) -> list[FrameLabels]:
    """Labels of many roadside frames: ``(m,)`` roadside times -> m FrameLabels (see :func:`label_frame`).

    ``tracks_table`` is a ``pyarrow.Table`` with the columns of ``schemas/tracks.py``.
    """
    series = tracks_table if isinstance(tracks_table, TrackSeries) else TrackSeries.from_table(tracks_table, max_gap_s=max_gap_s)
    times = np.atleast_1d(np.asarray(roadside_times_s, dtype=np.float64))
    geom = FrameGeometry(calib, rectified=rectified, stride_px=stride_px)
    drone_t = times - calib.time_offset_s
    states = series.states_at(drone_t)
    return [label_states(s, geom, float(tr), float(td), classes) for s, tr, td in zip(states, times, drone_t)]
