"""The exact truth tables of a synthetic capture and their loaders.

``truth.parquet`` follows ``schemas.tracks.tracks_schema`` (one row per vehicle
per written drone frame while any part of its box is on the plate);
``truth_frames.parquet`` has one row per drone frame index, dropped ones
included, with the true frame -> plate homography.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from truebox.generator.geometry import apply_homography, box_corners, wrap_angle
from truebox.generator.synth.motion import point_motion
from truebox.generator.synth.scenarios import SynthVehicle
from truebox.schemas import tracks as T
from truebox.schemas.drone import truth_frames_schema

__all__ = ["vehicle_rows", "truth_table", "frames_table", "write_parquet", "load_truth", "load_truth_frames", "FRAMES_SCHEMA"]

FRAMES_SCHEMA = truth_frames_schema()


def vehicle_rows(
    v: SynthVehicle,
    frames: np.ndarray,
    time_s: np.ndarray,
    H_plate_from_ground: np.ndarray,
    plate_size: tuple[int, int],
    reference_points: dict[str, float],
    standstill_speed_mps: float,
    occlusion: np.ndarray | None = None,
) -> dict[str, np.ndarray] | None:
    """Columns of one vehicle's truth rows for the given frames (None when it is never on the plate).

    Args:
        frames, time_s: ``(n,)`` written frame indices and their times.
        occlusion: ``(n,)`` bool, the box is partly hidden in that frame.
    """
    here = v.exists(time_s)
    if not here.any():
        return None
    m = v.trajectory.motion(time_s)
    corners_g = box_corners(m.xy_m, m.yaw_rad, v.length_m, v.width_m)
    corners_px = apply_homography(H_plate_from_ground, corners_g)
    centre_px = apply_homography(H_plate_from_ground, m.xy_m)
    w, h = plate_size
    inside = (corners_px[..., 0] >= 0) & (corners_px[..., 0] <= w) & (corners_px[..., 1] >= 0) & (corners_px[..., 1] <= h)
    lo, hi = corners_px.min(axis=1), corners_px.max(axis=1)
    overlaps = (hi[:, 0] > 0) & (lo[:, 0] < w) & (hi[:, 1] > 0) & (lo[:, 1] < h)
    keep = here & overlaps
    if not keep.any():
        return None
    c = point_motion(m, 0.0, standstill_speed_mps)
    occ = np.zeros(time_s.shape, bool) if occlusion is None else np.asarray(occlusion, bool)
    truncated = ~inside.all(axis=1)
    cols: dict[str, np.ndarray] = {
        T.FRAME: frames, T.TIME_S: time_s, T.TRACK_ID: np.full(frames.shape, v.track_id, np.int64),
        T.CLASS: np.full(frames.shape, v.cls, object), T.LENGTH_M: np.full(frames.shape, v.length_m),
        T.WIDTH_M: np.full(frames.shape, v.width_m), T.X_M: m.xy_m[:, 0], T.Y_M: m.xy_m[:, 1],
        T.YAW_RAD: wrap_angle(m.yaw_rad), T.YAW_RATE_RADPS: m.yaw_rate_radps,
    }  # fmt: skip
    motion_cols = {
        T.VX_MPS: lambda p: p.v_mps[:, 0], T.VY_MPS: lambda p: p.v_mps[:, 1], T.SPEED_MPS: lambda p: p.speed_mps,
        T.V_LON_MPS: lambda p: p.v_lon_mps, T.V_LAT_MPS: lambda p: p.v_lat_mps, T.HEADING_RAD: lambda p: p.heading_rad,
        T.SLIP_RAD: lambda p: p.slip_rad, T.A_LON_MPS2: lambda p: p.a_lon_mps2, T.A_LAT_MPS2: lambda p: p.a_lat_mps2,
    }  # fmt: skip
    for name in T.POINT_MOTION_COLUMNS:
        cols[name] = motion_cols[name](c)
    for pname, off in reference_points.items():
        pm = point_motion(m, off, standstill_speed_mps)
        cols[T.point_column(pname, T.X_M)] = pm.xy_m[:, 0]
        cols[T.point_column(pname, T.Y_M)] = pm.xy_m[:, 1]
        for name in T.POINT_MOTION_COLUMNS:
            cols[T.point_column(pname, name)] = motion_cols[name](pm)
    cols[T.CENTER_U_PX] = centre_px[:, 0]
    cols[T.CENTER_V_PX] = centre_px[:, 1]
    cols[T.CORNERS_PX] = corners_px.reshape(-1, 8)
    cols[T.TRUNCATED] = truncated
    cols[T.OCCLUDED] = occ
    cols[T.VISIBLE] = ~truncated & ~occ
    cols[T.CONFIDENCE] = np.full(frames.shape, np.nan)
    return {k: val[keep] for k, val in cols.items()}


def truth_table(parts: list[dict[str, np.ndarray]], reference_points: list[str]) -> pa.Table:
    """Concatenate per-vehicle columns, sort by (frame, track_id) and cast to the tracks schema."""
    schema = T.tracks_schema(reference_points)
    if not parts:
        return schema.empty_table()
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.lexsort((cols[T.TRACK_ID], cols[T.FRAME]))
    arrays = []
    for f in schema:
        val = cols[f.name][order]
        if f.name == T.CORNERS_PX:
            flat = pa.array(np.ascontiguousarray(val, np.float64).ravel(), pa.float64())
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, 8).cast(f.type))
        elif f.name == T.CONFIDENCE:
            arrays.append(pa.nulls(len(val), pa.float64()))
        elif f.name == T.CLASS:
            arrays.append(pa.array(val.tolist(), pa.string()))
        else:
            arrays.append(pa.array(val, f.type, from_pandas=False))
    return pa.Table.from_arrays(arrays, schema=schema)


def frames_table(time_s: np.ndarray, H_plate_from_frame: np.ndarray, dropped: np.ndarray) -> pa.Table:
    """``(n,)`` times, ``(n, 3, 3)`` homographies and ``(n,)`` dropped flags -> the frames table."""
    n = time_s.shape[0]
    flat = pa.array(np.ascontiguousarray(H_plate_from_frame, np.float64).reshape(-1), pa.float64())
    return pa.Table.from_arrays(
        [pa.array(np.arange(n, dtype=np.int64)), pa.array(time_s, pa.float64()),
         pa.FixedSizeListArray.from_arrays(flat, 9), pa.array(np.asarray(dropped, bool))],
        schema=FRAMES_SCHEMA,
    )  # fmt: skip


def write_parquet(table: pa.Table, path: Path, metadata: dict[str, str] | None = None) -> None:
    """Write atomically (temporary name, then rename); deterministic bytes for equal tables."""
    path = Path(path)
    if metadata:
        meta = dict(table.schema.metadata or {})
        meta.update({k.encode(): v.encode() for k, v in metadata.items()})
        table = table.replace_schema_metadata(meta)
    tmp = path.with_name(f".{path.name}.part")
    pq.write_table(table, tmp, compression="zstd", write_statistics=True, store_schema=True)
    os.replace(tmp, path)


def _capture_file(capture_dir: Path | str, key: str, default: str) -> Path:
    p = Path(capture_dir)
    spec_path = p if p.is_file() else p / "capture.json"
    root = spec_path.parent
    if not spec_path.is_file():
        raise FileNotFoundError(f"{spec_path}: no capture.json (expected a folder written by `truebox synth`)")
    doc = json.loads(spec_path.read_text(encoding="utf-8"))
    name = doc.get(key, default) if key == "truth" else default
    f = root / name
    if not f.is_file():
        raise FileNotFoundError(f"{f}: missing (the capture's {key} table)")
    return f


def load_truth(capture_dir: Path | str) -> pa.Table:
    """The exact tracks table of a synthetic capture (folder or its capture.json)."""
    return pq.read_table(_capture_file(capture_dir, "truth", "truth.parquet"))


def load_truth_frames(capture_dir: Path | str) -> pa.Table:
    """Per drone frame: frame, time_s, H_plate_from_frame (9 floats, row-major), dropped."""
    return pq.read_table(_capture_file(capture_dir, "truth_frames", "truth_frames.parquet"))
