"""The COCO side of the dataset: categories, keypoints and the truebox extension keys.

``annotations/instances_{split}.json`` is a standard COCO detection file
(pycocotools, torchvision's ``CocoDetection``, faster-coco-eval read it). Every
annotation also carries the 8 cuboid corners as COCO keypoints (``[x, y, v] * 8``
with v = 0 not labelled / outside the image, 1 labelled but hidden, 2 visible)
and a ``truebox`` dict of extra fields, which COCO tools ignore.
"""

from __future__ import annotations

# Category ids are fixed forever: a new class gets a new id, an id is never reused.
CATEGORIES: tuple[dict, ...] = (
    {"id": 1, "name": "car", "supercategory": "vehicle"},
    {"id": 2, "name": "truck", "supercategory": "vehicle"},
    {"id": 3, "name": "bus", "supercategory": "vehicle"},
    {"id": 4, "name": "van", "supercategory": "vehicle"},
    {"id": 5, "name": "motorcycle", "supercategory": "vehicle"},
    {"id": 6, "name": "bicycle", "supercategory": "vehicle"},
    {"id": 7, "name": "trailer", "supercategory": "vehicle"},
    {"id": 8, "name": "vehicle", "supercategory": "vehicle"},  # class not known more precisely
)
CATEGORY_IDS: dict[str, int] = {c["name"]: c["id"] for c in CATEGORIES}

# Cuboid corners in DESIGN order: the footprint FL FR RR RL, then the same four on top.
KEYPOINT_NAMES: tuple[str, ...] = (
    "bottom_front_left", "bottom_front_right", "bottom_rear_right", "bottom_rear_left",
    "top_front_left", "top_front_right", "top_rear_right", "top_rear_left",
)  # fmt: skip
# Cuboid edges as 1-based keypoint index pairs (COCO "skeleton").
SKELETON: tuple[tuple[int, int], ...] = (
    (1, 2), (2, 3), (3, 4), (4, 1),
    (5, 6), (6, 7), (7, 8), (8, 5),
    (1, 5), (2, 6), (3, 7), (4, 8),
)  # fmt: skip
NUM_KEYPOINTS = len(KEYPOINT_NAMES)

VISIBILITY_NOT_LABELLED = 0  # outside the image or behind the camera (x = y = 0)
VISIBILITY_HIDDEN = 1  # inside the image, hidden by the vehicle's own body
VISIBILITY_VISIBLE = 2

# Keys of the extension dict on every annotation (``ann["truebox"]``), with the
# frames-table names (schemas.frames) they mirror.
EXTENSION_KEY = "truebox"
EXT_TRACK_ID = "track_id"
EXT_CAPTURE_ID = "capture_id"
EXT_FRAME = "frame"
EXT_TIME_S = "time_s"
EXT_QUAD_PX = "quad_px"  # [[x, y] * 4]
EXT_CUBOID_PX = "cuboid_px"  # [[x, y] * 8]
EXT_TRUNCATION = "truncation"
EXT_VISIBLE_FRACTION = "visible_fraction"
EXT_OCCLUSION_LEVEL = "occlusion_level"
EXT_CENTER_CAM_M = "center_cam_m"
EXT_SIZE_LWH_M = "size_lwh_m"
EXT_YAW_CAM_RAD = "yaw_cam_rad"
EXT_DISTANCE_M = "distance_m"
EXT_KINEMATICS = "kinematics"  # {x_m, y_m, yaw_rad, speed_mps, ...} as in schemas.frames.KINEMATIC_COLUMNS

# Keys of the extension dict on every image (``img["truebox"]``).
IMG_EXT_CAPTURE_ID = "capture_id"
IMG_EXT_FRAME = "frame"
IMG_EXT_TIME_S = "time_s"
IMG_EXT_CAMERA = "camera"  # {K, distortion, R, t, fisheye} as in schemas.frames

ANNOTATION_EXTENSION_KEYS: tuple[str, ...] = (
    EXT_TRACK_ID, EXT_CAPTURE_ID, EXT_FRAME, EXT_TIME_S, EXT_QUAD_PX, EXT_CUBOID_PX, EXT_TRUNCATION,
    EXT_VISIBLE_FRACTION, EXT_OCCLUSION_LEVEL, EXT_CENTER_CAM_M, EXT_SIZE_LWH_M, EXT_YAW_CAM_RAD,
    EXT_DISTANCE_M, EXT_KINEMATICS,
)  # fmt: skip


def coco_categories() -> list[dict]:
    """COCO ``categories`` list: every category with the cuboid keypoints and skeleton."""
    return [
        {**c, "keypoints": list(KEYPOINT_NAMES), "skeleton": [list(e) for e in SKELETON]} for c in CATEGORIES
    ]


def category_id(name: str) -> int:
    """Category id of a class name; raises ValueError naming the known classes."""
    try:
        return CATEGORY_IDS[name]
    except KeyError:
        raise ValueError(f"unknown vehicle class {name!r} (expected one of: {', '.join(CATEGORY_IDS)})") from None


def annotations_path(split: str) -> str:
    """Path of a split's COCO file inside the dataset folder."""
    return f"annotations/instances_{split}.json"


def images_dir(split: str) -> str:
    """Folder of a split's COCO images inside the dataset folder."""
    return f"images/{split}"
