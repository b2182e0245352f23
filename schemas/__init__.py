"""truebox.schemas: the contract between producing and consuming code.

Arrow schemas, column names, COCO categories and keypoints. Imports only
pyarrow and the standard library.
"""

from truebox.schemas.coco import CATEGORIES, CATEGORY_IDS, KEYPOINT_NAMES, category_id, coco_categories
from truebox.schemas.frames import frames_schema, object_type, tracks_shard_schema
from truebox.schemas.tracks import tracks_schema

__all__ = [
    "CATEGORIES",
    "CATEGORY_IDS",
    "KEYPOINT_NAMES",
    "category_id",
    "coco_categories",
    "frames_schema",
    "object_type",
    "tracks_schema",
    "tracks_shard_schema",
]
