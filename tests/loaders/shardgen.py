"""Small seeded frames shards written with pyarrow and the frames schema (test data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torchvision.io import encode_jpeg

from truebox.schemas import coco as C
from truebox.schemas import frames as F

CLASSES = ("car", "truck", "bus")
HEIGHT, WIDTH = 96, 128


def make_objects(rng: np.random.Generator, n: int, height: int = HEIGHT, width: int = WIDTH) -> list[dict]:
    """``n`` random objects; each bbox is at least 12 px wide and high, inside the image."""
    objs = []
    for _ in range(n):
        w, h = rng.uniform(12, width / 3), rng.uniform(12, height / 3)
        x0, y0 = rng.uniform(0, width - w), rng.uniform(0, height - h)
        x1, y1 = x0 + w, y0 + h
        quad = [[x0, y1], [x1, y1], [x1 - 2, y1 - h / 3], [x0 + 2, y1 - h / 3]]
        top = [[x, y - h / 2] for x, y in quad]
        objs.append({
            F.OBJ_TRACK_ID: int(rng.integers(0, 1000)),
            F.OBJ_CLASS: str(rng.choice(CLASSES)),
            F.OBJ_BBOX_XYXY: [x0, y0, x1, y1],
            F.OBJ_QUAD_PX: quad,
            F.OBJ_CUBOID_PX: quad + top,
            F.OBJ_TRUNCATION: float(rng.uniform(0, 0.5)),
            F.OBJ_VISIBLE_FRACTION: float(rng.uniform(0, 1)),
            F.OBJ_OCCLUSION_LEVEL: int(rng.integers(0, 4)),
            F.OBJ_CENTER_CAM_M: rng.normal(0, 10, 3).tolist(),
            F.OBJ_SIZE_LWH_M: rng.uniform(1, 5, 3).tolist(),
            **{name: float(rng.normal()) for name in (F.OBJ_YAW_CAM_RAD, F.OBJ_DISTANCE_M) + F.KINEMATIC_COLUMNS},
        })  # fmt: skip
    return objs


def draw_frame(rng: np.random.Generator, objects: list[dict], height: int = HEIGHT, width: int = WIDTH) -> torch.Tensor:
    """Dark noise with every object's bbox filled bright (``(3, H, W)`` uint8)."""
    img = rng.integers(0, 40, (3, height, width), dtype=np.uint8)
    for o in objects:
        x0, y0, x1, y1 = o[F.OBJ_BBOX_XYXY]
        img[:, int(np.ceil(y0)) : int(y1), int(np.ceil(x0)) : int(x1)] = 230
    return torch.from_numpy(img)


def write_shards(
    folder: Path,
    rng: np.random.Generator,
    rows_per_shard: tuple[int, ...] = (23, 17),
    row_group_rows: int = 5,
    split: str = "train",
    max_objects: int = 4,
) -> tuple[list[Path], list[dict]]:
    """Shards ``folder/data/{split}-{i:05d}-of-{n:05d}.parquet``; returns them and every row written (as dicts)."""
    data = folder / "data"
    data.mkdir(parents=True, exist_ok=True)
    paths, rows = [], []
    n = len(rows_per_shard)
    frame = 0
    for i, count in enumerate(rows_per_shard):
        shard_rows = []
        for _ in range(count):
            objs = make_objects(rng, int(rng.integers(0, max_objects + 1)))
            jpeg = encode_jpeg(draw_frame(rng, objs), quality=95).numpy().tobytes()
            shard_rows.append({
                F.FRAME: frame, F.TIME_S: frame / 30.0, F.DRONE_TIME_S: frame / 30.0 - 0.5,
                F.CAPTURE_ID: "cap-a" if frame % 2 else "cap-b",
                F.IMAGE: {F.IMAGE_BYTES: jpeg, F.IMAGE_PATH: f"{frame:06d}.jpg"},
                F.WIDTH: WIDTH, F.HEIGHT: HEIGHT,
                F.CAMERA: {
                    F.CAMERA_K: [100.0, 0, 64, 0, 100, 48, 0, 0, 1], F.CAMERA_DISTORTION: [0.1, -0.01, 0, 0, 0.001],
                    F.CAMERA_R: np.eye(3).ravel().tolist(), F.CAMERA_T: [0.0, 1.5, float(frame)], F.CAMERA_FISHEYE: False,
                },
                F.OBJECTS: objs,
            })  # fmt: skip
            frame += 1
        path = data / f"{split}-{i:05d}-of-{n:05d}.parquet"
        schema = F.frames_schema()
        table = pa.Table.from_arrays([build_array([r[f.name] for r in shard_rows], f.type) for f in schema], schema=schema)
        pq.write_table(table, path, row_group_size=row_group_rows)
        paths.append(path)
        rows += shard_rows
    return paths, rows


def _buf(a: np.ndarray) -> pa.Buffer:
    return pa.py_buffer(np.ascontiguousarray(a))


def build_array(values: list, typ: pa.DataType) -> pa.Array:
    """An Arrow array of Python values, built from buffers.

    ``pa.array`` on Python objects imports pandas, which takes seconds in a
    fresh process without bytecode caches; the tests stay clear of it.
    """
    n = len(values)
    if pa.types.is_struct(typ):
        children = [build_array([v[f.name] for v in values], f.type) for f in typ]
        return pa.StructArray.from_arrays(children, fields=list(typ))
    if pa.types.is_fixed_size_list(typ):
        flat = [x for v in values for x in v]
        return pa.FixedSizeListArray.from_arrays(build_array(flat, typ.value_type), typ.list_size)
    if pa.types.is_list(typ):
        off = np.concatenate([[0], np.cumsum([len(v) for v in values])]).astype(np.int32)
        child = build_array([x for v in values for x in v], typ.value_type)
        return pa.Array.from_buffers(typ, n, [None, _buf(off)], children=[child])
    if pa.types.is_string(typ) or pa.types.is_binary(typ):
        raw = [v.encode() if isinstance(v, str) else bytes(v) for v in values]
        off = np.concatenate([[0], np.cumsum([len(b) for b in raw])]).astype(np.int32)
        return pa.Array.from_buffers(typ, n, [None, _buf(off), pa.py_buffer(b"".join(raw))])
    if pa.types.is_boolean(typ):
        bits = np.packbits(np.asarray(values, dtype=bool), bitorder="little")
        return pa.Array.from_buffers(typ, n, [None, _buf(bits)])
    dtype = {pa.int8(): np.int8, pa.int32(): np.int32, pa.int64(): np.int64, pa.float32(): np.float32, pa.float64(): np.float64}[typ]
    return pa.Array.from_buffers(typ, n, [None, _buf(np.asarray(values, dtype=dtype))])


def category(name: str) -> int:
    return C.category_id(name)
