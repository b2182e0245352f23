"""Drone-view side tables: per-frame registration, moving-object detections, true registrations.

- ``registration.parquet`` (``truebox extract --stage detect``): one row per decoded
  drone frame, the frame -> plate homography and its quality.
- ``detections.parquet`` (same command): one row per blob per frame, plate pixels and
  ground metres.
- ``truth_frames.parquet`` (``truebox synth``): the exact frame -> plate homography of
  every rendered frame, and whether the frame was dropped from the video.

Homographies are row-major 3x3 flattened to 9 values, ``[u, v, 1]_plate ~ H [x, y, 1]_frame``.
"""

from __future__ import annotations

import pyarrow as pa

from truebox.schemas.tracks import FRAME, TIME_S

SCHEMA_VERSION = "1.0.0"

# -- registration ---------------------------------------------------------------
REG_OK = "ok"  # bool: the frame was registered (frames with ok = False are skipped)
REG_INLIERS = "inliers"  # feature matches supporting H
REG_RESIDUAL_PX = "residual_px"  # RMS inlier error, plate pixels
H_PLATE_FROM_FRAME = "H_plate_from_frame"  # (9,) row-major 3x3
REG_REASON = "reason"  # why a frame was not registered ("" when ok)

# -- detections -----------------------------------------------------------------
DET_BLOB = "blob"  # blob index within its frame
DET_BOX_XYXY_PX = "box_xyxy_px"  # (4,) [u0, v0, u1, v1], plate pixels (u1, v1 exclusive)
DET_CENTROID_PX = "centroid_px"  # (2,) plate pixels
DET_AREA_M2 = "area_m2"  # blob area on the ground
DET_LENGTH_M = "length_m"  # extent along the blob's major axis
DET_WIDTH_M = "width_m"  # extent across it
DET_TOUCHES_EDGE = "touches_edge"  # bool: touches the plate / ROI edge

# -- true registrations (synthetic captures) --------------------------------------
DROPPED = "dropped"  # bool: the frame was rendered but left out of the video (its PTS is a gap)


def _meta(table: str) -> dict[str, str]:
    return {"truebox.table": table, "truebox.schema_version": SCHEMA_VERSION}


def registration_schema() -> pa.Schema:
    return pa.schema(
        [
            pa.field(FRAME, pa.int64(), nullable=False),
            pa.field(TIME_S, pa.float64(), nullable=False),
            pa.field(REG_OK, pa.bool_()),
            pa.field(REG_INLIERS, pa.int32()),
            pa.field(REG_RESIDUAL_PX, pa.float64(), metadata={"unit": "px", "frame": "plate"}),
            pa.field(H_PLATE_FROM_FRAME, pa.list_(pa.float64(), 9)),
            pa.field(REG_REASON, pa.string()),
        ],
        metadata=_meta("registration"),
    )


def detections_schema() -> pa.Schema:
    return pa.schema(
        [
            pa.field(FRAME, pa.int64(), nullable=False),
            pa.field(TIME_S, pa.float64(), nullable=False),
            pa.field(DET_BLOB, pa.int32()),
            pa.field(DET_BOX_XYXY_PX, pa.list_(pa.float64(), 4), metadata={"unit": "px", "frame": "plate"}),
            pa.field(DET_CENTROID_PX, pa.list_(pa.float64(), 2), metadata={"unit": "px", "frame": "plate"}),
            pa.field(DET_AREA_M2, pa.float64(), metadata={"unit": "m^2", "frame": "ground"}),
            pa.field(DET_LENGTH_M, pa.float64(), metadata={"unit": "m", "frame": "ground"}),
            pa.field(DET_WIDTH_M, pa.float64(), metadata={"unit": "m", "frame": "ground"}),
            pa.field(DET_TOUCHES_EDGE, pa.bool_()),
        ],
        metadata=_meta("detections"),
    )


def truth_frames_schema() -> pa.Schema:
    return pa.schema(
        [
            pa.field(FRAME, pa.int64(), nullable=False),
            pa.field(TIME_S, pa.float64(), nullable=False),
            pa.field(H_PLATE_FROM_FRAME, pa.list_(pa.float64(), 9), nullable=False),
            pa.field(DROPPED, pa.bool_(), nullable=False),
        ],
        metadata={"truebox.table": "truth_frames"},
    )
