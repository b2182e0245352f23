"""The ``objects`` column of a frames table as flat numpy arrays (one row per object).

Shared by the COCO writer and the dataset checker, which both work on every
object of a shard at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from truebox.schemas import frames as F


def fixed_array(arr: pa.Array, shape: tuple[int, ...]) -> np.ndarray:
    """A (nested) fixed-size-list Arrow array as float64 ``(len(arr), *shape)``."""
    flat = arr
    for _ in shape:
        flat = pc.list_flatten(flat)
    return flat.to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(arr), *shape)


@dataclass(frozen=True)
class FlatObjects:
    """Every object of a frames table, flattened.

    Attributes:
        parent: ``(m,)`` the table row (frame) each object belongs to.
        fields: the object struct's child arrays by name (``schemas.frames.OBJECT_COLUMNS``).
        bbox: ``(m, 4)``; quad: ``(m, 4, 2)``; cuboid: ``(m, 8, 2)`` pixels.
        size: ``(m, 3)`` length, width, height, metres; center_cam: ``(m, 3)`` metres.
    """

    parent: np.ndarray
    fields: dict[str, pa.Array]
    bbox: np.ndarray
    quad: np.ndarray
    cuboid: np.ndarray
    size: np.ndarray
    center_cam: np.ndarray

    def __len__(self) -> int:
        return int(self.parent.shape[0])

    def scalars(self, names) -> dict[str, np.ndarray]:
        """Float64 ``(m,)`` arrays of the named scalar fields."""
        return {k: self.fields[k].to_numpy(zero_copy_only=False).astype(np.float64) for k in names}


def flatten_objects(table: pa.Table) -> FlatObjects:
    """The objects of ``table`` (a frames table or a slice of one) as :class:`FlatObjects`."""
    objects = table.column(F.OBJECTS).combine_chunks()
    parent = pc.list_parent_indices(objects).to_numpy()
    flat = pc.list_flatten(objects)
    fields = {name: flat.field(name) for name in F.OBJECT_COLUMNS}
    return FlatObjects(
        parent=parent,
        fields=fields,
        bbox=fixed_array(fields[F.OBJ_BBOX_XYXY], (4,)),
        quad=fixed_array(fields[F.OBJ_QUAD_PX], (4, 2)),
        cuboid=fixed_array(fields[F.OBJ_CUBOID_PX], (8, 2)),
        size=fixed_array(fields[F.OBJ_SIZE_LWH_M], (3,)),
        center_cam=fixed_array(fields[F.OBJ_CENTER_CAM_M], (3,)),
    )
