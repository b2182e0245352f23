"""Rigid-body kinematics of a tracked vehicle at its centre C and named reference points.

Section 3.2 of the paper, on real time stamps. From the measured pose of C
(``x, y, psi``) a smoother (`truebox.generator.kinematics.smoothing`) gives the
velocity ``v_C``, the acceleration ``a_C``, the yaw rate ``omega`` and the yaw
acceleration ``alpha``. A reference point P at ``d`` metres ahead of C on the
body axis (behind for ``d < 0``) then has, with ``e_lon = (cos psi, sin psi)``
and ``e_lat = (-sin psi, cos psi)``:

- position  ``r_P = r_C + d e_lon``                                  (eq. 2)
- velocity  ``v_P = v_C + omega d e_lat``  (rigid body, ``omega x d``)
- ``v_lon = v . e_lon``, ``v_lat = v . e_lat``                        (eq. 5)
- heading   ``theta_P = atan2(v_P,y, v_P,x)``                         (eq. 6)
- slip      ``beta_P = atan2(v_lat_P, v_lon_P)`` = ``theta_P - psi``  (eq. 7)
- yaw rate  ``omega = d psi / dt`` from the unwrapped yaw             (eq. 8)
- acceleration ``a_P = a_C + alpha d e_lat - omega^2 d e_lon``; ``a_lon``, ``a_lat``
  are its body-axis components (what an accelerometer on the body reads).

So ``v_lon`` is identical at every point of a track by construction and
``v_lat_P - v_lat_C = omega d``. Heading and slip are undefined when a point
stands still: they are NaN where that point's speed is below
``spec.standstill_speed_mps``.

Positions of reference points come from the measured pose (the table's
``x_m, y_m, yaw_rad``), so they stay consistent with the boxes; the motion
columns come from the smoothed pose, and the body axes used for ``v_lon``,
``v_lat``, ``a_lon``, ``a_lat`` and the slip are those of the smoothed yaw.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from truebox.generator.geometry import wrap_angle
from truebox.generator.kinematics.smoothing import SmoothedPose, make_smoother
from truebox.generator.spec import KinematicsSpec
from truebox.schemas import tracks as T

__all__ = ["compute_kinematics", "add_kinematics", "smooth_pose", "reference_positions", "motion_columns"]


def reference_positions(x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2: ground position of the point ``offset_m`` ahead of C. Inputs ``(n,)``; returns two ``(n,)``."""
    yaw = np.asarray(yaw_rad, float)
    return np.asarray(x_m, float) + offset_m * np.cos(yaw), np.asarray(y_m, float) + offset_m * np.sin(yaw)


def motion_columns(reference_points: dict[str, float] | list[str]) -> list[str]:
    """Names of every column `compute_kinematics` returns, in tracks-schema order."""
    cols = [T.YAW_RATE_RADPS, *T.POINT_MOTION_COLUMNS]
    for p in reference_points:
        cols += [T.point_column(p, c) for c in T.POINT_POSITION_COLUMNS + T.POINT_MOTION_COLUMNS]
    return cols


def smooth_pose(time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, spec: KinematicsSpec) -> SmoothedPose:
    """Smooth one track's pose with the smoother ``spec`` names.

    Args:
        time_s: ``(n,)`` seconds, strictly increasing (uneven steps allowed).
        x_m, y_m: ``(n,)`` position of C, ground frame, metres.
        yaw_rad: ``(n,)`` yaw, wrapped or not (it is unwrapped here).

    Rows with a non-finite pose are left out of the fit and come back NaN.
    """
    t = np.asarray(time_s, float)
    x, y, yaw = (np.asarray(a, float) for a in (x_m, y_m, yaw_rad))
    for name, a in (("x_m", x), ("y_m", y), ("yaw_rad", yaw)):
        if a.shape != t.shape:
            raise ValueError(f"{name}: expected shape {t.shape} like time_s, got {a.shape}")
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y) & np.isfinite(yaw)
    out = SmoothedPose.nan(t)
    if ok.sum() < 2:
        return out
    sm = make_smoother(spec).smooth(t[ok], x[ok], y[ok], np.unwrap(yaw[ok]))
    if ok.all():
        return sm
    fields = {}
    for name in SmoothedPose.__dataclass_fields__:
        full = np.full(t.shape, np.nan)
        full[ok] = getattr(sm, name)
        fields[name] = full
    fields["time_s"] = t
    return SmoothedPose(**fields)


def compute_kinematics(
    time_s: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    reference_points: dict[str, float],
    spec: KinematicsSpec,
) -> dict[str, np.ndarray]:
    """Motion of one track at C and at every reference point.

    Args:
        time_s: ``(n,)`` sample times, seconds, strictly increasing; steps may be uneven.
        x_m, y_m: ``(n,)`` measured position of C, ground frame (X east, Y north), metres.
        yaw_rad: ``(n,)`` measured yaw, CCW from +X, radians (wrapped or not).
        reference_points: point name -> offset along the body axis from C, metres (+ ahead).
        spec: smoother and standstill settings.

    Returns:
        ``{column: (n,) float64}`` keyed by tracks-schema names: ``yaw_rate_radps``,
        the C motion columns (``vx_mps`` ... ``a_lat_mps2``) and for each point P
        ``{P}_x_m, {P}_y_m`` and ``{P}_vx_mps`` ... ``{P}_a_lat_mps2``.
        ``heading_rad`` / ``slip_rad`` are wrapped to (-pi, pi] and NaN where the
        point's speed is below ``spec.standstill_speed_mps``.
    """
    sm = smooth_pose(time_s, x_m, y_m, yaw_rad, spec)
    psi, om, al = sm.yaw_rad, sm.yaw_rate_radps, sm.yaw_accel_radps2
    c, s = np.cos(psi), np.sin(psi)
    v_lon = sm.vx_mps * c + sm.vy_mps * s
    v_lat = -sm.vx_mps * s + sm.vy_mps * c
    a_lon = sm.ax_mps2 * c + sm.ay_mps2 * s
    a_lat = -sm.ax_mps2 * s + sm.ay_mps2 * c
    out: dict[str, np.ndarray] = {T.YAW_RATE_RADPS: om}

    def point(prefix: str, d: float) -> None:
        lat = v_lat + om * d
        vx = v_lon * c - lat * s
        vy = v_lon * s + lat * c
        speed = np.hypot(v_lon, lat)
        moving = speed >= spec.standstill_speed_mps
        with np.errstate(invalid="ignore"):
            heading = np.where(moving, wrap_angle(np.arctan2(vy, vx)), np.nan)
            slip = np.where(moving, np.arctan2(lat, v_lon), np.nan)
        vals = {
            T.VX_MPS: vx, T.VY_MPS: vy, T.SPEED_MPS: speed, T.V_LON_MPS: v_lon.copy(), T.V_LAT_MPS: lat,
            T.HEADING_RAD: heading, T.SLIP_RAD: slip,
            T.A_LON_MPS2: a_lon - om**2 * d, T.A_LAT_MPS2: a_lat + al * d,
        }  # fmt: skip
        for k, v in vals.items():
            out[prefix + k] = v

    point("", 0.0)
    for name, d in reference_points.items():
        px, py = reference_positions(x_m, y_m, yaw_rad, float(d))
        out[T.point_column(name, T.X_M)] = px
        out[T.point_column(name, T.Y_M)] = py
        point(f"{name}_", float(d))
    return out


_POSE_COLUMNS = (T.TIME_S, T.TRACK_ID, T.X_M, T.Y_M, T.YAW_RAD)
_DRONE_VIEW = (T.CENTER_U_PX, T.CENTER_V_PX, T.CORNERS_PX, T.VISIBLE, T.TRUNCATED, T.OCCLUDED, T.CONFIDENCE)


def add_kinematics(table: pa.Table, spec: KinematicsSpec, reference_points: dict[str, float]) -> pa.Table:
    """Fill the motion columns of a tracks table, track by track.

    Args:
        table: at least ``time_s, track_id, x_m, y_m, yaw_rad``; any row order.
        spec: smoother and standstill settings.
        reference_points: point name -> offset from C along the body axis, metres.

    Returns:
        A new table, rows in the input order, with the columns it had plus every
        motion column (existing motion columns are replaced), cast to
        ``schemas.tracks.tracks_schema(reference_points)`` field types and ordered
        as that schema; columns the schema does not know are kept at the end.

    Raises:
        ValueError: naming missing pose columns, or a track whose time stamps repeat.
    """
    missing = [c for c in _POSE_COLUMNS if c not in table.column_names]
    if missing:
        raise ValueError(f"tracks table: missing column(s) {', '.join(missing)} (need {', '.join(_POSE_COLUMNS)})")
    n = table.num_rows
    t = table[T.TIME_S].to_numpy(zero_copy_only=False).astype(float)
    ids = table[T.TRACK_ID].to_numpy(zero_copy_only=False)
    pose = {c: table[c].to_numpy(zero_copy_only=False).astype(float) for c in (T.X_M, T.Y_M, T.YAW_RAD)}
    names = motion_columns(reference_points)
    cols = {c: np.full(n, np.nan) for c in names}
    order = np.lexsort((t, ids))
    sorted_ids = ids[order]
    starts = np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])
    ends = np.r_[starts[1:], n]
    for a, b in zip(starts, ends):
        rows = order[a:b]
        tt = t[rows]
        dup = np.flatnonzero(np.diff(tt) <= 0)
        if dup.size:
            raise ValueError(f"tracks table: track {sorted_ids[a]} has repeated time_s {tt[dup[0]]!r} s")
        res = compute_kinematics(tt, pose[T.X_M][rows], pose[T.Y_M][rows], pose[T.YAW_RAD][rows],
                                 reference_points=reference_points, spec=spec)  # fmt: skip
        for c in names:
            cols[c][rows] = res[c]
    with_view = any(c in table.column_names for c in _DRONE_VIEW)
    schema = T.tracks_schema(list(reference_points), with_drone_view=with_view)
    arrays, fields = [], []
    for f in schema:
        if f.name in cols:
            arrays.append(pa.array(cols[f.name], type=f.type))
        elif f.name in table.column_names:
            arrays.append(table[f.name].cast(f.type))
        else:
            continue
        fields.append(f)
    for name in table.column_names:
        if name not in schema.names:
            arrays.append(table[name])
            fields.append(table.schema.field(name))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=schema.metadata))
