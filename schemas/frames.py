"""The frames table: one row per emitted roadside frame (``data/{split}-*.parquet``).

Each row holds the JPEG of the frame, the camera it was taken with, and one
entry in ``objects`` per labelled vehicle. Pixel quantities are in the pixels of
the emitted (raw, distorted) frame; corners follow DESIGN order (front-left,
front-right, rear-right, rear-left; a cuboid is those four on the ground, then
the same four on top).

Camera convention: ``x_cam = R @ X_ground + t`` with the OpenCV camera frame
(x right, y down, z forward) and the ground frame of the capture (X east,
Y north, Z up, metres); ``K`` and ``R`` are row-major 3x3, ``distortion`` the
OpenCV coefficients (k1, k2, p1, p2[, k3...]) or the fisheye k1..k4 when
``fisheye`` is true.

The shards are plain Hugging Face ``datasets`` Parquet: the schema metadata
key ``huggingface`` declares the features (``image`` is an ``Image``), so
``datasets.load_dataset("parquet", ...)`` decodes images with no custom code.
The features are written in the ``Sequence`` / ``[{...}]`` notation, which every
``datasets`` release from 2.x on reads.

Also here: the ``tracks`` config of the dataset (the drone-view tracks table of
:mod:`truebox.schemas.tracks` with a leading ``capture_id``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import pyarrow as pa

from truebox.schemas import tracks as _tracks

SCHEMA_VERSION = "1.0.0"

# -- frame row -------------------------------------------------------------------
FRAME = "frame"  # roadside frame index in its video (int64), as decoded
TIME_S = "time_s"  # roadside frame time from the container PTS, seconds
DRONE_TIME_S = "drone_time_s"  # the same instant on the drone clock (time_s - time_offset_s)
CAPTURE_ID = "capture_id"  # the capture spec's name; unique within a dataset
IMAGE = "image"  # struct {bytes: JPEG, path: file name}
IMAGE_BYTES = "bytes"
IMAGE_PATH = "path"
WIDTH = "width"  # pixels of the emitted frame
HEIGHT = "height"
CAMERA = "camera"  # struct, see CAMERA_* below
OBJECTS = "objects"  # list<struct>, see OBJ_* below

# -- camera struct -----------------------------------------------------------------
CAMERA_K = "K"  # (9,) row-major 3x3 intrinsics, pixels
CAMERA_DISTORTION = "distortion"  # (4 | 5 | 8,) OpenCV coefficients
CAMERA_R = "R"  # (9,) row-major rotation ground -> camera
CAMERA_T = "t"  # (3,) translation ground -> camera, metres
CAMERA_FISHEYE = "fisheye"  # bool: distortion is the fisheye (k1..k4) model

# -- object struct -----------------------------------------------------------------
OBJ_TRACK_ID = "track_id"  # the drone track id (tracks config), int64
OBJ_CLASS = "class"  # category name, see schemas.coco.CATEGORIES
OBJ_BBOX_XYXY = "bbox_xyxy"  # (4,) [x0, y0, x1, y1] of the part inside the image, pixels
OBJ_QUAD_PX = "quad_px"  # (4, 2) footprint corners FL FR RR RL, pixels (may lie outside the image)
OBJ_CUBOID_PX = "cuboid_px"  # (8, 2) bottom FL FR RR RL then top FL FR RR RL, pixels
OBJ_TRUNCATION = "truncation"  # [0, 1]: fraction of the projected box outside the image
OBJ_VISIBLE_FRACTION = "visible_fraction"  # [0, 1]: fraction of the silhouette not hidden by others
OBJ_OCCLUSION_LEVEL = "occlusion_level"  # 0 fully visible, 1 partly, 2 largely, 3 unknown (KITTI)
OBJ_CENTER_CAM_M = "center_cam_m"  # (3,) box centre (mid-height) in the camera frame, metres
OBJ_SIZE_LWH_M = "size_lwh_m"  # (3,) length, width, height, metres
OBJ_YAW_CAM_RAD = "yaw_cam_rad"  # yaw about the camera's y axis (KITTI rotation_y), radians
OBJ_DISTANCE_M = "distance_m"  # |center_cam_m|, metres
OBJ_X_M = "x_m"  # ground frame, box centre C
OBJ_Y_M = "y_m"
OBJ_YAW_RAD = "yaw_rad"  # ground frame, CCW from +X, wrapped to (-pi, pi]
OBJ_SPEED_MPS = "speed_mps"
OBJ_V_LON_MPS = "v_lon_mps"
OBJ_V_LAT_MPS = "v_lat_mps"
OBJ_YAW_RATE_RADPS = "yaw_rate_radps"
OBJ_SLIP_RAD = "slip_rad"  # NaN at standstill
OBJ_A_LON_MPS2 = "a_lon_mps2"
OBJ_A_LAT_MPS2 = "a_lat_mps2"

KINEMATIC_COLUMNS = (
    OBJ_X_M, OBJ_Y_M, OBJ_YAW_RAD, OBJ_SPEED_MPS, OBJ_V_LON_MPS, OBJ_V_LAT_MPS,
    OBJ_YAW_RATE_RADPS, OBJ_SLIP_RAD, OBJ_A_LON_MPS2, OBJ_A_LAT_MPS2,
)  # fmt: skip

# name -> (shape, unit, frame); shape () is a scalar
OBJECT_COLUMNS: dict[str, tuple[tuple[int, ...], str, str]] = {
    OBJ_TRACK_ID: ((), "", "drone track id"),
    OBJ_CLASS: ((), "", "category name"),
    OBJ_BBOX_XYXY: ((4,), "px", "emitted frame, clipped to the image"),
    OBJ_QUAD_PX: ((4, 2), "px", "emitted frame, FL FR RR RL on the ground"),
    OBJ_CUBOID_PX: ((8, 2), "px", "emitted frame, bottom FL FR RR RL, top FL FR RR RL"),
    OBJ_TRUNCATION: ((), "", "[0, 1] outside the image"),
    OBJ_VISIBLE_FRACTION: ((), "", "[0, 1] not hidden by other objects"),
    OBJ_OCCLUSION_LEVEL: ((), "", "0 none, 1 partly, 2 largely, 3 unknown"),
    OBJ_CENTER_CAM_M: ((3,), "m", "camera (x right, y down, z forward), box mid-height"),
    OBJ_SIZE_LWH_M: ((3,), "m", "body length, width, height"),
    OBJ_YAW_CAM_RAD: ((), "rad", "camera, about +y (KITTI rotation_y)"),
    OBJ_DISTANCE_M: ((), "m", "camera centre to box centre"),
    OBJ_X_M: ((), "m", "ground, X east"),
    OBJ_Y_M: ((), "m", "ground, Y north"),
    OBJ_YAW_RAD: ((), "rad", "ground, CCW from +X"),
    OBJ_SPEED_MPS: ((), "m/s", "ground, at C"),
    OBJ_V_LON_MPS: ((), "m/s", "body, + ahead, at C"),
    OBJ_V_LAT_MPS: ((), "m/s", "body, + left, at C"),
    OBJ_YAW_RATE_RADPS: ((), "rad/s", "ground"),
    OBJ_SLIP_RAD: ((), "rad", "heading - yaw at C"),
    OBJ_A_LON_MPS2: ((), "m/s^2", "body, at C"),
    OBJ_A_LAT_MPS2: ((), "m/s^2", "body, at C"),
}

FRAME_COLUMNS: dict[str, tuple[str, str]] = {
    FRAME: ("", "roadside frame index"),
    TIME_S: ("s", "roadside clock (container PTS)"),
    DRONE_TIME_S: ("s", "drone clock"),
    CAPTURE_ID: ("", "capture spec name"),
    IMAGE: ("", "JPEG bytes and file name"),
    WIDTH: ("px", "emitted frame"),
    HEIGHT: ("px", "emitted frame"),
    CAMERA: ("", "x_cam = R @ X_ground + t; K, R row-major"),
    OBJECTS: ("", "one entry per labelled vehicle"),
}

_SCALAR_TYPES = {
    OBJ_TRACK_ID: pa.int64(),
    OBJ_CLASS: pa.string(),
    OBJ_OCCLUSION_LEVEL: pa.int8(),
}
PIXEL_DTYPE = pa.float32()  # every float in ``objects`` (pixels, metres, radians)


def _meta(unit: str, frame: str) -> dict[str, str]:
    return {"unit": unit, "frame": frame}


def _fixed(typ: pa.DataType, shape: tuple[int, ...]) -> pa.DataType:
    for n in reversed(shape):
        typ = pa.list_(typ, n)
    return typ


def object_type() -> pa.StructType:
    """Arrow struct of one entry of ``objects`` (all nullable, float32 arrays of fixed size)."""
    fields = []
    for name, (shape, unit, frame) in OBJECT_COLUMNS.items():
        base = _SCALAR_TYPES.get(name, PIXEL_DTYPE)
        fields.append(pa.field(name, _fixed(base, shape), metadata=_meta(unit, frame)))
    return pa.struct(fields)


def camera_type() -> pa.StructType:
    f64 = pa.float64()
    return pa.struct(
        [
            pa.field(CAMERA_K, pa.list_(f64, 9), metadata=_meta("px", "row-major 3x3")),
            pa.field(CAMERA_DISTORTION, pa.list_(f64), metadata=_meta("", "OpenCV coefficients")),
            pa.field(CAMERA_R, pa.list_(f64, 9), metadata=_meta("", "row-major 3x3, ground -> camera")),
            pa.field(CAMERA_T, pa.list_(f64, 3), metadata=_meta("m", "ground -> camera")),
            pa.field(CAMERA_FISHEYE, pa.bool_(), metadata=_meta("", "")),
        ]
    )


def image_type() -> pa.StructType:
    """The ``datasets.Image`` storage type: ``struct<bytes: binary, path: string>``."""
    return pa.struct([pa.field(IMAGE_BYTES, pa.binary()), pa.field(IMAGE_PATH, pa.string())])


def frames_schema() -> pa.Schema:
    """Arrow schema of a frames shard, with the ``huggingface`` features metadata.

    Every field is nullable (``datasets`` treats fields as nullable and only
    matches declared features against nullable fields); ``truebox validate``
    checks that the columns that must be present are.
    """
    types = {
        FRAME: pa.int64(),
        TIME_S: pa.float64(),
        DRONE_TIME_S: pa.float64(),
        CAPTURE_ID: pa.string(),
        IMAGE: image_type(),
        WIDTH: pa.int32(),
        HEIGHT: pa.int32(),
        CAMERA: camera_type(),
        OBJECTS: pa.list_(object_type()),
    }
    fields = [pa.field(n, types[n], metadata=_meta(*FRAME_COLUMNS[n])) for n in FRAME_COLUMNS]
    return with_hf_features(pa.schema(fields), image_columns=(IMAGE,), table="frames")


def tracks_shard_schema(reference_points: Sequence[str] = (), with_drone_view: bool = True) -> pa.Schema:
    """Arrow schema of the ``tracks`` config: ``capture_id`` then :func:`tracks_schema` columns."""
    base = _tracks.tracks_schema(reference_points, with_drone_view)
    schema = base.insert(0, pa.field(CAPTURE_ID, pa.string(), nullable=False, metadata=_meta("", "capture spec name")))
    return with_hf_features(schema, image_columns=(), table="tracks")


# -- datasets features metadata ------------------------------------------------------

_VALUE_DTYPES = {
    pa.bool_(): "bool",
    pa.int8(): "int8",
    pa.int16(): "int16",
    pa.int32(): "int32",
    pa.int64(): "int64",
    pa.uint8(): "uint8",
    pa.float16(): "float16",
    pa.float32(): "float32",
    pa.float64(): "float64",
    pa.string(): "string",
    pa.large_string(): "large_string",
    pa.binary(): "binary",
}


def hf_feature(typ: pa.DataType) -> object:
    """The ``datasets`` feature dict of an Arrow type (``Value``, ``Sequence`` or a nested dict/list).

    Lists of structs are written as ``[{...}]`` and other lists as ``Sequence``
    (with ``length`` for fixed-size lists): the form ``datasets`` 2.x and 3.x
    write and every later release still reads.
    """
    if typ in _VALUE_DTYPES:
        return {"dtype": _VALUE_DTYPES[typ], "_type": "Value"}
    if pa.types.is_struct(typ):
        return {typ.field(i).name: hf_feature(typ.field(i).type) for i in range(typ.num_fields)}
    if pa.types.is_fixed_size_list(typ) or pa.types.is_list(typ):
        inner = typ.value_type
        if pa.types.is_struct(inner) and pa.types.is_list(typ):
            return [hf_feature(inner)]
        out = {"feature": hf_feature(inner), "_type": "Sequence"}
        if pa.types.is_fixed_size_list(typ):
            out["length"] = typ.list_size
        return out
    raise TypeError(f"no datasets feature for Arrow type {typ}")


def with_hf_features(schema: pa.Schema, image_columns: Sequence[str] = (), table: str = "") -> pa.Schema:
    """``schema`` with the ``huggingface`` features and the truebox table name in its metadata."""
    features = {}
    for field in schema:
        if field.name in image_columns:
            if field.type != image_type():
                raise TypeError(f"column {field.name!r}: an Image must be {image_type()}, got {field.type}")
            features[field.name] = {"_type": "Image"}
        else:
            features[field.name] = hf_feature(field.type)
    meta = dict(schema.metadata or {})
    meta[b"huggingface"] = json.dumps({"info": {"features": features}}, separators=(", ", ": ")).encode()
    if table:
        meta[b"truebox.table"] = table.encode()
        meta[b"truebox.schema_version"] = SCHEMA_VERSION.encode()
    return schema.with_metadata(meta)


def object_columns() -> list[str]:
    """Names of the fields of an ``objects`` entry, in schema order."""
    return list(OBJECT_COLUMNS)
