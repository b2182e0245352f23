"""COCO detection files from frames tables (``annotations/instances_{split}.json``).

Per object: ``bbox`` (xywh of the part inside the image), ``area`` (of the
segmentation), ``iscrowd`` 0, ``segmentation`` the cuboid's silhouette (convex
hull of its 8 projected corners, clipped to the image; the clipped footprint
quad when the cuboid is not available, the box as a last resort), the 8
cuboid corners as keypoints with COCO visibility, and the truebox labels under
``ann["truebox"]``. Image ids and annotation ids count from 1 in the order
frames are added, so the same frames give the same file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa

from truebox.generator.emit import projection as P
from truebox.generator.emit.atomic import write_json_atomic
from truebox.schemas import coco as C
from truebox.schemas import frames as F

DECIMALS = 3  # pixels and metres in the JSON: millimetre / milli-pixel resolution


def _num(x: float) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else round(x, DECIMALS + 2) if abs(x) < 1 else round(x, DECIMALS)


def _nums(a) -> list:
    return [_num(v) for v in np.asarray(a, dtype=np.float64).ravel().tolist()]


def _pairs(a) -> list:
    return [[_num(x), _num(y)] for x, y in np.asarray(a, dtype=np.float64).reshape(-1, 2).tolist()]


def keypoints_for(obj: dict, camera: dict, width: int, height: int) -> list[int | float]:
    """COCO keypoints ``[x, y, v] * 8`` of one object (a frames-table ``objects`` entry).

    v = 2 when the corner is in the image and on a face that looks at the camera,
    1 when in the image but on the far side of the vehicle, 0 (with x = y = 0)
    when outside the image or behind the camera. Occlusion by other objects is
    not resolved per corner (see ``visible_fraction``).
    """
    px = np.asarray(obj[F.OBJ_CUBOID_PX], dtype=np.float64).reshape(8, 2)
    inside = np.isfinite(px).all(axis=1) & (px[:, 0] >= 0) & (px[:, 0] <= width) & (px[:, 1] >= 0) & (px[:, 1] <= height)
    seen = np.ones(8, dtype=bool)
    pose = [obj.get(k) for k in (F.OBJ_X_M, F.OBJ_Y_M, F.OBJ_YAW_RAD)]
    size = obj.get(F.OBJ_SIZE_LWH_M)
    if all(v is not None and math.isfinite(v) for v in pose) and size is not None and np.isfinite(size).all():
        ground = P.cuboid_corners_ground(np.array([pose[0]]), np.array([pose[1]]), np.array([pose[2]]), np.asarray([size]))
        cam = P.to_camera(ground, np.asarray(camera[F.CAMERA_R]).reshape(3, 3), np.asarray(camera[F.CAMERA_T]))[0]
        inside &= cam[:, 2] > 0
        seen = P.corner_visibility(cam[None])[0]
    out: list[int | float] = []
    for k in range(8):
        if not inside[k]:
            out += [0, 0, C.VISIBILITY_NOT_LABELLED]
        else:
            out += [_num(px[k, 0]), _num(px[k, 1]), C.VISIBILITY_VISIBLE if seen[k] else C.VISIBILITY_HIDDEN]
    return out


def segmentation_for(obj: dict, width: int, height: int) -> list[float]:
    """Flat polygon ``[x0, y0, x1, y1, ...]`` of the object's silhouette inside the image."""
    for key in (F.OBJ_CUBOID_PX, F.OBJ_QUAD_PX):
        pts = np.asarray(obj[key], dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(pts).all():
            continue
        poly = P.clip_polygon_to_rect(P.convex_hull(pts), width, height)
        if poly.shape[0] >= 3 and P.polygon_area(poly) > 0:
            return [v for xy in _pairs(poly) for v in xy]
    x0, y0, x1, y1 = (float(v) for v in obj[F.OBJ_BBOX_XYXY])
    return [v for xy in _pairs([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) for v in xy]


class CocoWriter:
    """Accumulates one split's COCO file; ``write(path)`` writes it atomically.

    Args:
        split: split name (recorded in ``info``).
        description: ``info.description``.
    """

    def __init__(self, split: str, description: str = "truebox roadside dataset"):
        self.split = split
        self.description = description
        self.images: list[dict] = []
        self.annotations: list[dict] = []
        self.cameras: dict[str, dict] = {}

    def add(self, table: pa.Table) -> None:
        """Add frames (rows of a frames table; the ``image`` bytes are not read, only ``image.path``)."""
        cols = [c for c in table.column_names if c != F.IMAGE]
        names = table.column(F.IMAGE).combine_chunks().field(F.IMAGE_PATH).to_pylist() if F.IMAGE in table.column_names else None
        rows = table.select(cols).to_pylist()
        for i, row in enumerate(rows):
            image_id = len(self.images) + 1
            w, h = int(row[F.WIDTH]), int(row[F.HEIGHT])
            cap = row[F.CAPTURE_ID]
            if cap not in self.cameras:
                self.cameras[cap] = {k: _nums(v) if isinstance(v, list) else v for k, v in row[F.CAMERA].items()}
            self.images.append(
                {
                    "id": image_id,
                    "file_name": names[i] if names is not None else f"{cap}_{row[F.FRAME]:06d}.jpg",
                    "width": w,
                    "height": h,
                    C.EXTENSION_KEY: {
                        C.IMG_EXT_CAPTURE_ID: cap,
                        C.IMG_EXT_FRAME: int(row[F.FRAME]),
                        C.IMG_EXT_TIME_S: _num(row[F.TIME_S]),
                    },
                }
            )
            for obj in row[F.OBJECTS] or []:
                self.annotations.append(self._annotation(obj, image_id, row, w, h))

    def _annotation(self, obj: dict, image_id: int, row: dict, w: int, h: int) -> dict:
        x0, y0, x1, y1 = (float(v) for v in obj[F.OBJ_BBOX_XYXY])
        seg = segmentation_for(obj, w, h)
        kps = keypoints_for(obj, row[F.CAMERA], w, h)
        ext = {
            C.EXT_TRACK_ID: int(obj[F.OBJ_TRACK_ID]),
            C.EXT_CAPTURE_ID: row[F.CAPTURE_ID],
            C.EXT_FRAME: int(row[F.FRAME]),
            C.EXT_TIME_S: _num(row[F.TIME_S]),
            C.EXT_QUAD_PX: _pairs(obj[F.OBJ_QUAD_PX]),
            C.EXT_CUBOID_PX: _pairs(obj[F.OBJ_CUBOID_PX]),
            C.EXT_TRUNCATION: _num(obj[F.OBJ_TRUNCATION]),
            C.EXT_VISIBLE_FRACTION: _num(obj[F.OBJ_VISIBLE_FRACTION]),
            C.EXT_OCCLUSION_LEVEL: int(obj[F.OBJ_OCCLUSION_LEVEL]),
            C.EXT_CENTER_CAM_M: _nums(obj[F.OBJ_CENTER_CAM_M]),
            C.EXT_SIZE_LWH_M: _nums(obj[F.OBJ_SIZE_LWH_M]),
            C.EXT_YAW_CAM_RAD: _num(obj[F.OBJ_YAW_CAM_RAD]),
            C.EXT_DISTANCE_M: _num(obj[F.OBJ_DISTANCE_M]),
            C.EXT_KINEMATICS: {k: _num(obj[k]) for k in F.KINEMATIC_COLUMNS},
        }
        return {
            "id": len(self.annotations) + 1,
            "image_id": image_id,
            "category_id": C.category_id(obj[F.OBJ_CLASS]),
            "bbox": [_num(x0), _num(y0), _num(x1 - x0), _num(y1 - y0)],
            "area": _num(P.polygon_area(np.asarray(seg).reshape(-1, 2))),
            "iscrowd": 0,
            "segmentation": [seg],
            "keypoints": kps,
            "num_keypoints": int(sum(1 for v in kps[2::3] if v > 0)),
            C.EXTENSION_KEY: ext,
        }

    def to_dict(self) -> dict:
        return {
            "info": {"description": self.description, "version": F.SCHEMA_VERSION, "split": self.split},
            "licenses": [],
            "categories": C.coco_categories(),
            "images": self.images,
            "annotations": self.annotations,
            C.EXTENSION_KEY: {"cameras": self.cameras},
        }

    def write(self, path: Path | str) -> None:
        write_json_atomic(path, self.to_dict(), compact=True)
