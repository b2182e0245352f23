"""The tracks table: one row per track per drone frame (``tracks.parquet``).

Written by ``truebox extract`` (measured) and by ``truebox synth`` as
``truth.parquet`` (exact). Both share these names, dtypes and units.

Motion at the box centre C has the bare names (``x_m``, ``speed_mps``...);
motion at a named reference point P (``vehicles.reference_points``) uses
``{P}_{name}``, e.g. ``T_speed_mps``. The yaw, yaw rate and the longitudinal
velocity are the same at every point of a rigid body and are stored once.
"""

from __future__ import annotations

from collections.abc import Sequence

import pyarrow as pa

SCHEMA_VERSION = "1.0.0"

# -- identity and size ------------------------------------------------------
FRAME = "frame"  # drone frame index (int64), as decoded; gaps where frames were dropped
TIME_S = "time_s"  # drone frame time from the container PTS, seconds
TRACK_ID = "track_id"  # int64, stable for the life of a track
CLASS = "class"  # vehicle class name (string), see schemas.coco.CATEGORIES
LENGTH_M = "length_m"  # fixed per track (rigid body)
WIDTH_M = "width_m"

# -- pose at C ---------------------------------------------------------------
X_M = "x_m"  # ground frame, X east
Y_M = "y_m"  # ground frame, Y north
YAW_RAD = "yaw_rad"  # CCW from +X, wrapped to (-pi, pi]
YAW_RATE_RADPS = "yaw_rate_radps"

# -- motion, at C and (prefixed) at every reference point -------------------
VX_MPS = "vx_mps"
VY_MPS = "vy_mps"
SPEED_MPS = "speed_mps"
V_LON_MPS = "v_lon_mps"  # along the body axis (+ ahead)
V_LAT_MPS = "v_lat_mps"  # across it (+ left)
HEADING_RAD = "heading_rad"  # direction of the point's velocity; NaN at standstill
SLIP_RAD = "slip_rad"  # heading - yaw, wrapped; NaN at standstill
A_LON_MPS2 = "a_lon_mps2"
A_LAT_MPS2 = "a_lat_mps2"

POINT_POSITION_COLUMNS = (X_M, Y_M)
POINT_MOTION_COLUMNS = (VX_MPS, VY_MPS, SPEED_MPS, V_LON_MPS, V_LAT_MPS, HEADING_RAD, SLIP_RAD, A_LON_MPS2, A_LAT_MPS2)

# -- drone-view extras -------------------------------------------------------
CENTER_U_PX = "center_u_px"  # C in plate pixels
CENTER_V_PX = "center_v_px"
CORNERS_PX = "corners_px"  # (4, 2) plate pixels, FL, FR, RR, RL, flattened to 8 values (u0, v0, u1, ...)
VISIBLE = "visible"  # bool: the whole box is inside the plate and not occluded
TRUNCATED = "truncated"  # bool: cut by the edge of the plate / ROI
OCCLUDED = "occluded"  # bool: partly hidden (tree, other vehicle)
CONFIDENCE = "confidence"  # extraction only: template match score in [0, 1]

REQUIRED_COLUMNS = (
    FRAME, TIME_S, TRACK_ID, CLASS, LENGTH_M, WIDTH_M, X_M, Y_M, YAW_RAD,
    VX_MPS, VY_MPS, SPEED_MPS, V_LON_MPS, V_LAT_MPS, HEADING_RAD, SLIP_RAD, YAW_RATE_RADPS,
)  # fmt: skip

_UNITS = {
    FRAME: ("", "drone frame index"),
    TIME_S: ("s", "drone clock"),
    TRACK_ID: ("", ""),
    CLASS: ("", ""),
    LENGTH_M: ("m", "body"),
    WIDTH_M: ("m", "body"),
    X_M: ("m", "ground"),
    Y_M: ("m", "ground"),
    YAW_RAD: ("rad", "ground, CCW from +X"),
    YAW_RATE_RADPS: ("rad/s", "ground"),
    VX_MPS: ("m/s", "ground"),
    VY_MPS: ("m/s", "ground"),
    SPEED_MPS: ("m/s", ""),
    V_LON_MPS: ("m/s", "body, + ahead"),
    V_LAT_MPS: ("m/s", "body, + left"),
    HEADING_RAD: ("rad", "ground, CCW from +X"),
    SLIP_RAD: ("rad", "heading - yaw"),
    A_LON_MPS2: ("m/s^2", "body"),
    A_LAT_MPS2: ("m/s^2", "body"),
    CENTER_U_PX: ("px", "plate"),
    CENTER_V_PX: ("px", "plate"),
    CORNERS_PX: ("px", "plate, (4, 2) FL FR RR RL"),
    VISIBLE: ("", ""),
    TRUNCATED: ("", ""),
    OCCLUDED: ("", ""),
    CONFIDENCE: ("", "[0, 1]"),
}


def point_column(point: str, column: str) -> str:
    """Name of ``column`` at reference point ``point`` (``"T", "speed_mps" -> "T_speed_mps"``)."""
    if not point.isidentifier():
        raise ValueError(f"reference point name {point!r} must be an identifier")
    return f"{point}_{column}"


def _field(name: str, typ: pa.DataType, nullable: bool = True) -> pa.Field:
    unit, frame = _UNITS.get(name.split("_", 1)[1] if name not in _UNITS and "_" in name else name, ("", ""))
    return pa.field(name, typ, nullable=nullable, metadata={"unit": unit, "frame": frame})


def tracks_schema(reference_points: Sequence[str] = (), with_drone_view: bool = True) -> pa.Schema:
    """Arrow schema of the tracks table.

    Args:
        reference_points: names of the reference points whose motion columns
            are included (``{P}_x_m`` ... ``{P}_a_lat_mps2``), in this order.
        with_drone_view: include the plate-pixel extras (centre, corners,
            visibility flags, confidence).
    """
    f64 = pa.float64()
    fields = [
        _field(FRAME, pa.int64(), False),
        _field(TIME_S, f64, False),
        _field(TRACK_ID, pa.int64(), False),
        _field(CLASS, pa.string(), False),
        _field(LENGTH_M, f64),
        _field(WIDTH_M, f64),
        _field(X_M, f64),
        _field(Y_M, f64),
        _field(YAW_RAD, f64),
        _field(YAW_RATE_RADPS, f64),
    ]
    fields += [_field(c, f64) for c in POINT_MOTION_COLUMNS]
    for p in reference_points:
        fields += [_field(point_column(p, c), f64) for c in POINT_POSITION_COLUMNS + POINT_MOTION_COLUMNS]
    if with_drone_view:
        fields += [
            _field(CENTER_U_PX, f64),
            _field(CENTER_V_PX, f64),
            _field(CORNERS_PX, pa.list_(f64, 8)),
            _field(VISIBLE, pa.bool_()),
            _field(TRUNCATED, pa.bool_()),
            _field(OCCLUDED, pa.bool_()),
            _field(CONFIDENCE, f64),
        ]
    return pa.schema(fields, metadata={"truebox.table": "tracks", "truebox.schema_version": SCHEMA_VERSION})


def reference_points_of(schema: pa.Schema) -> list[str]:
    """Reference point names present in a tracks schema (by their ``{P}_x_m`` columns)."""
    return [name[: -len("_x_m")] for name in schema.names if name.endswith("_x_m") and name != X_M]
