"""Frames and tracks tables, and the Parquet shard writer.

:func:`frames_table` turns the labels of a run of roadside frames (objects
shaped like ``roadside.FrameLabels``) plus their JPEG bytes into an Arrow table
cast to :func:`truebox.schemas.frames.frames_schema`. :class:`ShardWriter` is
the context-managed sink that writes such tables to one Parquet file, atomically
and with pinned writer options so the same rows give the same bytes.
"""

from __future__ import annotations

import functools
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from truebox.generator.emit.atomic import atomic_path
from truebox.schemas import frames as F

ROW_GROUP_ROWS = 100  # random access: a reader decodes at most this many frames to get one
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3
DATA_PAGE_SIZE = 1 << 20

# objects column -> attribute of a FrameLabels-like object
LABEL_ATTRIBUTES: dict[str, str] = {name: name for name in F.OBJECT_COLUMNS}
LABEL_ATTRIBUTES[F.OBJ_CLASS] = "class_name"


@dataclass(frozen=True)
class Camera:
    """The roadside camera of a capture, as stored with every frame.

    Attributes:
        K: ``(3, 3)`` intrinsics, pixels.
        distortion: ``(k,)`` OpenCV coefficients (k = 4, 5 or 8; fisheye: 4).
        R: ``(3, 3)`` rotation ground -> camera; t: ``(3,)`` metres,
            ``x_cam = R @ X_ground + t``.
        image_size: ``(width, height)`` of the emitted frames, pixels.
        fisheye: the distortion is the fisheye model.
    """

    K: np.ndarray
    distortion: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_size: tuple[int, int]
    fisheye: bool = False

    def __post_init__(self) -> None:
        for name, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape or not np.isfinite(arr).all():
                raise ValueError(f"camera {name}: expected a finite array of shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        d = np.asarray(self.distortion, dtype=np.float64).ravel()
        if d.size not in ((4,) if self.fisheye else (4, 5, 8)):
            raise ValueError(f"camera distortion: expected 4, 5 or 8 coefficients (fisheye: 4), got {d.size}")
        object.__setattr__(self, "distortion", d)
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise ValueError(f"camera image_size: expected positive (width, height), got {self.image_size}")
        object.__setattr__(self, "image_size", (w, h))

    @classmethod
    def from_calibration(cls, calib: Any) -> "Camera":
        """From a roadside calibration object (attributes ``K``, ``dist`` or ``distortion``, ``R``, ``t``, ``image_size``)."""
        dist = getattr(calib, "dist", None)
        if dist is None:
            dist = getattr(calib, "distortion")
        return cls(
            K=calib.K, distortion=dist, R=calib.R, t=calib.t,
            image_size=tuple(calib.image_size), fisheye=bool(getattr(calib, "fisheye", False)),
        )  # fmt: skip

    def to_row(self) -> dict:
        return {
            F.CAMERA_K: self.K.ravel().tolist(),
            F.CAMERA_DISTORTION: self.distortion.tolist(),
            F.CAMERA_R: self.R.ravel().tolist(),
            F.CAMERA_T: self.t.tolist(),
            F.CAMERA_FISHEYE: self.fisheye,
        }

    @classmethod
    def from_row(cls, row: dict, image_size: tuple[int, int]) -> "Camera":
        return cls(
            K=np.asarray(row[F.CAMERA_K]).reshape(3, 3), distortion=np.asarray(row[F.CAMERA_DISTORTION]),
            R=np.asarray(row[F.CAMERA_R]).reshape(3, 3), t=np.asarray(row[F.CAMERA_T]),
            image_size=image_size, fisheye=bool(row[F.CAMERA_FISHEYE]),
        )  # fmt: skip


def _label_column(labels: Sequence[Any], column: str, shape: tuple[int, ...], counts: np.ndarray) -> np.ndarray:
    attr = LABEL_ATTRIBUTES[column]
    parts = []
    for i, lab in enumerate(labels):
        try:
            val = getattr(lab, attr)
        except AttributeError:
            raise ValueError(f"frame labels [{i}] (time {getattr(lab, 'time_s', '?')}): missing field {attr!r}") from None
        arr = np.asarray(val)
        if arr.shape != (counts[i], *shape):
            raise ValueError(
                f"frame labels [{i}] (time {getattr(lab, 'time_s', '?')}): {attr} has shape {arr.shape}, "
                f"expected {(int(counts[i]), *shape)}"
            )
        parts.append(arr)
    if not parts:
        return np.zeros((0, *shape))
    return np.concatenate(parts, axis=0)


def objects_array(labels: Sequence[Any]) -> pa.ListArray:
    """``objects`` column of a run of frames.

    Args:
        labels: per frame, an object with the FrameLabels fields (``track_id (n,)``,
            ``class_name (n,)``, ``bbox_xyxy (n, 4)``, ``quad_px (n, 4, 2)``,
            ``cuboid_px (n, 8, 2)``, ... see ``schemas.frames.OBJECT_COLUMNS``).

    Returns:
        ``list<struct>`` array, one list per frame.
    """
    counts = np.array([len(np.asarray(getattr(lab, "track_id"))) for lab in labels], dtype=np.int64)
    typ = F.object_type()
    children = []
    for fld in typ:
        shape = F.OBJECT_COLUMNS[fld.name][0]
        values = _label_column(labels, fld.name, shape, counts)
        if fld.name == F.OBJ_CLASS:
            arr = pa.array([str(v) for v in values.tolist()], pa.string())
        elif fld.name == F.OBJ_TRACK_ID:
            arr = pa.array(values.astype(np.int64))
        elif fld.name == F.OBJ_OCCLUSION_LEVEL:
            arr = pa.array(values.astype(np.int8))
        else:
            flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel())
            arr = flat
            for n in reversed(shape):
                arr = pa.FixedSizeListArray.from_arrays(arr, n)
        children.append(arr)
    structs = pa.StructArray.from_arrays(children, fields=list(typ))
    offsets = pa.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32))
    return pa.ListArray.from_arrays(offsets, structs, type=pa.list_(typ))


def frames_table(
    *,
    capture_id: str,
    frame: Sequence[int],
    time_s: Sequence[float],
    drone_time_s: Sequence[float],
    jpeg: Sequence[bytes],
    image_names: Sequence[str],
    camera: Camera,
    labels: Sequence[Any],
) -> pa.Table:
    """One frames-table row per roadside frame (all sequences of the same length n).

    Args:
        capture_id: the capture's id (spec name).
        frame: roadside frame indices; time_s: their times (container PTS), seconds;
            drone_time_s: the same instants on the drone clock.
        jpeg: encoded frames; image_names: their file names (``image.path``).
        camera: the roadside camera; its image_size is the frames' width, height.
        labels: FrameLabels-like objects, one per frame.
    """
    n = len(frame)
    for name, seq in (("time_s", time_s), ("drone_time_s", drone_time_s), ("jpeg", jpeg), ("image_names", image_names), ("labels", labels)):
        if len(seq) != n:
            raise ValueError(f"frames_table: {name} has {len(seq)} entries, expected {n} (one per frame)")
    w, h = camera.image_size
    cam = camera.to_row()
    cols = {
        F.FRAME: pa.array(np.asarray(frame, dtype=np.int64)),
        F.TIME_S: pa.array(np.asarray(time_s, dtype=np.float64)),
        F.DRONE_TIME_S: pa.array(np.asarray(drone_time_s, dtype=np.float64)),
        F.CAPTURE_ID: pa.array([capture_id] * n, pa.string()),
        F.IMAGE: pa.StructArray.from_arrays(
            [pa.array(list(jpeg), pa.binary()), pa.array(list(image_names), pa.string())],
            fields=list(F.image_type()),
        ),
        F.WIDTH: pa.array(np.full(n, w, dtype=np.int32)),
        F.HEIGHT: pa.array(np.full(n, h, dtype=np.int32)),
        F.CAMERA: pa.array([cam] * n, F.camera_type()),
        F.OBJECTS: objects_array(labels),
    }
    schema = F.frames_schema()
    return pa.Table.from_arrays([cols[name] for name in schema.names], schema=schema)


def tracks_table(capture_id: str, tracks: pa.Table, reference_points: Sequence[str]) -> pa.Table:
    """A capture's tracks table with ``capture_id`` prepended, cast to the tracks config schema.

    Columns of the config schema missing from ``tracks`` (reference points of
    other captures, drone-view extras) are filled with nulls; extra columns are
    dropped. Rows are sorted by (frame, track_id).
    """
    schema = F.tracks_shard_schema(reference_points, with_drone_view=True)
    missing_required = [c for c in ("frame", "time_s", "track_id", "class") if c not in tracks.column_names]
    if missing_required:
        raise ValueError(f"tracks of capture {capture_id!r}: missing required columns {missing_required}")
    n = tracks.num_rows
    idx = pc.sort_indices(tracks, sort_keys=[("frame", "ascending"), ("track_id", "ascending")])
    tracks = tracks.take(idx)
    arrays = []
    for fld in schema:
        if fld.name == F.CAPTURE_ID:
            arrays.append(pa.array([capture_id] * n, pa.string()))
        elif fld.name in tracks.column_names:
            arrays.append(tracks.column(fld.name).cast(fld.type))
        else:
            arrays.append(pa.nulls(n, fld.type))
    return pa.Table.from_arrays(arrays, schema=schema)


# -- writing ----------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _leaf_paths(schema_bytes: bytes) -> tuple[str, ...]:
    schema = pa.ipc.read_schema(pa.py_buffer(schema_bytes))
    buf = io.BytesIO()
    pq.write_table(pa.Table.from_batches([], schema=schema), buf)  # (empty_table() imports pandas)
    pf = pq.ParquetFile(io.BytesIO(buf.getvalue()))
    return tuple(pf.schema.column(i).path for i in range(len(pf.schema)))


def writer_options(schema: pa.Schema) -> dict:
    """Pinned ``pq.ParquetWriter`` options: zstd everywhere except the JPEG bytes (stored as is)."""
    leaves = _leaf_paths(schema.serialize().to_pybytes())
    jpeg_leaf = f"{F.IMAGE}.{F.IMAGE_BYTES}"
    return {
        "version": "2.6",
        "compression": {p: ("NONE" if p == jpeg_leaf else COMPRESSION) for p in leaves},
        "compression_level": {p: COMPRESSION_LEVEL for p in leaves if p != jpeg_leaf} or None,
        "use_dictionary": [p for p in leaves if p != jpeg_leaf],
        "write_statistics": [p for p in leaves if p != jpeg_leaf],
        "data_page_size": DATA_PAGE_SIZE,
        "write_page_index": False,
        "store_schema": True,
    }


class ShardWriter:
    """Context-managed Parquet sink for one shard.

    ``with ShardWriter(path, schema) as w: w.write(table)`` writes row groups of
    at most ``row_group_rows`` rows to a temporary file that is renamed to
    ``path`` on a clean exit; an exception leaves no file behind (and any
    earlier file at ``path`` untouched).
    """

    def __init__(self, path: Path | str, schema: pa.Schema, row_group_rows: int = ROW_GROUP_ROWS):
        if row_group_rows < 1:
            raise ValueError(f"row_group_rows must be >= 1, got {row_group_rows}")
        self.path = Path(path)
        self.schema = schema
        self.row_group_rows = row_group_rows
        self.rows = 0
        self._ctx = None
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[pa.Table] = []
        self._pending_rows = 0

    def __enter__(self) -> "ShardWriter":
        self._ctx = atomic_path(self.path)
        tmp = self._ctx.__enter__()
        self._writer = pq.ParquetWriter(tmp, self.schema, **writer_options(self.schema))
        return self

    def write(self, table: pa.Table) -> None:
        """Append rows; row groups are cut every ``row_group_rows`` rows of the shard."""
        if self._writer is None:
            raise RuntimeError("ShardWriter.write outside its with-block")
        if not table.schema.equals(self.schema, check_metadata=False):
            table = table.select(self.schema.names).cast(self.schema)
        self._pending.append(table)
        self._pending_rows += table.num_rows
        if self._pending_rows >= self.row_group_rows:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        if not self._pending:
            return
        data = pa.concat_tables(self._pending)
        full = (data.num_rows // self.row_group_rows) * self.row_group_rows
        cut = data.num_rows if final else full
        for start in range(0, cut, self.row_group_rows):
            # one chunk per row group, so the bytes never depend on how the rows arrived
            chunk = data.slice(start, min(self.row_group_rows, cut - start)).combine_chunks()
            self._writer.write_table(chunk, row_group_size=self.row_group_rows)
        rest = data.slice(cut)
        self._pending = [rest] if rest.num_rows else []
        self._pending_rows = rest.num_rows
        self.rows += cut

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                self._flush(final=True)
                if self.rows == 0:
                    self._writer.write_table(pa.Table.from_batches([], schema=self.schema))
            self._writer.close()
        except BaseException as err:
            self._ctx.__exit__(type(err), err, err.__traceback__)
            raise
        self._writer = None
        return bool(self._ctx.__exit__(exc_type, exc, tb))


def shard_name(split: str, index: int, count: int) -> str:
    """``{split}-{index:05d}-of-{count:05d}.parquet``."""
    return f"{split}-{index:05d}-of-{count:05d}.parquet"


def plan_shards(row_bytes: np.ndarray, max_rows: int, max_bytes: int) -> list[tuple[int, int]]:
    """Cut a sequence of rows into shards of at most ``max_rows`` rows and about ``max_bytes`` bytes.

    Args:
        row_bytes: ``(n,)`` approximate encoded size of each row (its JPEG), bytes.
        max_rows: rows per shard at most.
        max_bytes: a shard is closed before the row that would take it over
            this size (a single larger row still gets a shard of its own).

    Returns:
        ``[(start, stop), ...]`` half-open row ranges covering ``0..n``; one
        empty range for n = 0 (every split has at least one shard).
    """
    if max_rows < 1 or max_bytes < 1:
        raise ValueError(f"shard limits must be positive, got max_rows={max_rows}, max_bytes={max_bytes}")
    sizes = np.asarray(row_bytes, dtype=np.int64).ravel()
    out: list[tuple[int, int]] = []
    start, acc = 0, 0
    for i, s in enumerate(sizes.tolist()):
        if i > start and (i - start >= max_rows or acc + s > max_bytes):
            out.append((start, i))
            start, acc = i, 0
        acc += s
    out.append((start, int(sizes.size)))
    return out
