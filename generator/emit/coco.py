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
from truebox.generator.emit.objects import flatten_objects
from truebox.generator.emit.atomic import write_json_atomic
from truebox.schemas import coco as C
from truebox.schemas import frames as F

DECIMALS = 3  # pixels and metres in the JSON: millimetre / milli-pixel resolution


def _num(x: float) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else round(x, DECIMALS + 2) if abs(x) < 1 else round(x, DECIMALS)


def _nums(a) -> list:
    return [_num(v) for v in np.asarray(a, dtype=np.float64).ravel().tolist()]


def _rounded(a: np.ndarray) -> list:
    """Nested lists of ``a`` rounded to DECIMALS, NaN / inf as None (JSON has no NaN)."""
    r = np.round(np.asarray(a, dtype=np.float64), DECIMALS)
    if np.isfinite(r).all():
        return r.tolist()
    return np.where(np.isfinite(r), r, None).tolist()


def keypoints_array(cuboid_px: np.ndarray, corners_cam: np.ndarray | None, width: np.ndarray, height: np.ndarray) -> np.ndarray:
    """COCO keypoints of m objects: ``(m, 8, 3)`` float64 ``[x, y, v]`` per cuboid corner.

    v = 2 when the corner is in the image and on a face that looks at the camera,
    1 when in the image but on the far side of the vehicle, 0 (with x = y = 0)
    when outside the image or behind the camera. Occlusion by other objects is
    not resolved per corner (see ``visible_fraction``).

    Args:
        cuboid_px: ``(m, 8, 2)`` projected corners, pixels.
        corners_cam: ``(m, 8, 3)`` the same corners in the camera frame, metres, or None
            (unknown 3D box: every corner in the image counts as visible).
        width, height: ``(m,)`` image size of each object's frame, pixels.
    """
    px = np.asarray(cuboid_px, dtype=np.float64).reshape(-1, 8, 2)
    w = np.asarray(width, dtype=np.float64).reshape(-1, 1)
    h = np.asarray(height, dtype=np.float64).reshape(-1, 1)
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(px).all(axis=2) & (px[..., 0] >= 0) & (px[..., 0] <= w) & (px[..., 1] >= 0) & (px[..., 1] <= h)
    seen = np.ones(inside.shape, dtype=bool)
    if corners_cam is not None and len(px):
        cam = np.asarray(corners_cam, dtype=np.float64)
        known = np.isfinite(cam).all(axis=(1, 2))
        inside &= ~known[:, None] | (np.nan_to_num(cam[..., 2], nan=1.0) > 0)
        seen[known] = P.corner_visibility(cam[known])
    out = np.zeros(px.shape[:2] + (3,))
    out[..., :2] = np.where(inside[..., None], px, 0.0)
    out[..., 2] = np.where(inside, np.where(seen, C.VISIBILITY_VISIBLE, C.VISIBILITY_HIDDEN), C.VISIBILITY_NOT_LABELLED)
    return out


def segmentation_for(cuboid_px: np.ndarray, quad_px: np.ndarray, bbox_xyxy: np.ndarray, width: int, height: int) -> tuple[np.ndarray, float]:
    """``(k, 2)`` polygon of one object's silhouette inside the image and its area, pixels.

    The convex hull of the projected cuboid clipped to the image; the clipped
    footprint when the cuboid is not finite; the box as a last resort.
    """
    import cv2

    rect = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=np.float32)
    for pts in (cuboid_px, quad_px):
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(pts).all():
            continue
        hull = cv2.convexHull(pts.astype(np.float32))
        if hull.shape[0] < 3:
            continue
        area, poly = cv2.intersectConvexConvex(hull, rect)
        if area > 0 and poly is not None and poly.shape[0] >= 3:
            return poly.reshape(-1, 2).astype(np.float64), float(area)
    x0, y0, x1, y1 = (float(v) for v in bbox_xyxy)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), max(0.0, (x1 - x0) * (y1 - y0))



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
        n = table.num_rows
        names = table.column(F.IMAGE).combine_chunks().field(F.IMAGE_PATH).to_pylist() if F.IMAGE in table.column_names else [None] * n
        caps = table.column(F.CAPTURE_ID).to_pylist()
        frames = table.column(F.FRAME).to_pylist()
        times = table.column(F.TIME_S).to_pylist()
        widths = table.column(F.WIDTH).to_pylist()
        heights = table.column(F.HEIGHT).to_pylist()
        cams = table.column(F.CAMERA).to_pylist()
        first_id = len(self.images) + 1
        for r in range(n):
            cap = caps[r]
            if cap not in self.cameras:
                self.cameras[cap] = {k: _nums(v) if isinstance(v, list) else v for k, v in cams[r].items()}
            self.images.append({
                "id": first_id + r,
                "file_name": names[r] if names[r] else f"{cap}_{frames[r]:06d}.jpg",
                "width": int(widths[r]),
                "height": int(heights[r]),
                C.EXTENSION_KEY: {C.IMG_EXT_CAPTURE_ID: cap, C.IMG_EXT_FRAME: int(frames[r]), C.IMG_EXT_TIME_S: _num(times[r])},
            })  # fmt: skip
        objs = flatten_objects(table)
        parent = objs.parent
        m = len(objs)
        if m == 0:
            return
        col = objs.fields
        bbox, quad, cub, size, ccam = objs.bbox, objs.quad, objs.cuboid, objs.size, objs.center_cam
        scal = objs.scalars((F.OBJ_TRUNCATION, F.OBJ_VISIBLE_FRACTION, F.OBJ_YAW_CAM_RAD, F.OBJ_DISTANCE_M) + F.KINEMATIC_COLUMNS)
        W = np.array(widths, dtype=np.float64)[parent]
        Hh = np.array(heights, dtype=np.float64)[parent]
        # 3D corners in each frame's camera, for the keypoint visibility
        ground = P.cuboid_corners_ground(scal[F.OBJ_X_M], scal[F.OBJ_Y_M], scal[F.OBJ_YAW_RAD], size)
        corners_cam = np.full(ground.shape, np.nan)
        for r in np.unique(parent).tolist():
            idx = parent == r
            R = np.asarray(cams[r][F.CAMERA_R], dtype=np.float64).reshape(3, 3)
            corners_cam[idx] = P.to_camera(ground[idx], R, np.asarray(cams[r][F.CAMERA_T], dtype=np.float64))
        kps = keypoints_array(cub, corners_cam, W, Hh)
        kps_list = np.where(kps[..., 2:] > 0, np.round(kps, DECIMALS), kps).reshape(m, -1).tolist()
        nkp = (kps[..., 2] > 0).sum(axis=1).tolist()
        cats = [C.category_id(c) for c in col[F.OBJ_CLASS].to_pylist()]
        tids = col[F.OBJ_TRACK_ID].to_pylist()
        occ = col[F.OBJ_OCCLUSION_LEVEL].to_pylist()
        xywh = _rounded(np.concatenate([bbox[:, :2], bbox[:, 2:] - bbox[:, :2]], axis=1))
        quad_l, cub_l, size_l, ccam_l = _rounded(quad), _rounded(cub), _rounded(size), _rounded(ccam)
        sc = {k: _rounded(v) for k, v in scal.items()}
        for i in range(m):
            r = int(parent[i])
            kp = [int(v) if j % 3 == 2 or v == 0 else v for j, v in enumerate(kps_list[i])]
            seg, area = segmentation_for(cub[i], quad[i], bbox[i], int(W[i]), int(Hh[i]))
            self.annotations.append({
                "id": len(self.annotations) + 1,
                "image_id": first_id + r,
                "category_id": cats[i],
                "bbox": xywh[i],
                "area": _num(area),
                "iscrowd": 0,
                "segmentation": [[v for xy in _rounded(seg) for v in xy]],
                "keypoints": kp,
                "num_keypoints": int(nkp[i]),
                C.EXTENSION_KEY: {
                    C.EXT_TRACK_ID: int(tids[i]),
                    C.EXT_CAPTURE_ID: caps[r],
                    C.EXT_FRAME: int(frames[r]),
                    C.EXT_TIME_S: _num(times[r]),
                    C.EXT_QUAD_PX: quad_l[i],
                    C.EXT_CUBOID_PX: cub_l[i],
                    C.EXT_TRUNCATION: sc[F.OBJ_TRUNCATION][i],
                    C.EXT_VISIBLE_FRACTION: sc[F.OBJ_VISIBLE_FRACTION][i],
                    C.EXT_OCCLUSION_LEVEL: int(occ[i]),
                    C.EXT_CENTER_CAM_M: ccam_l[i],
                    C.EXT_SIZE_LWH_M: size_l[i],
                    C.EXT_YAW_CAM_RAD: sc[F.OBJ_YAW_CAM_RAD][i],
                    C.EXT_DISTANCE_M: sc[F.OBJ_DISTANCE_M][i],
                    C.EXT_KINEMATICS: {k: sc[k][i] for k in F.KINEMATIC_COLUMNS},
                },
            })  # fmt: skip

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
