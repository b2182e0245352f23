"""truebox.loaders: PyTorch datasets over the truebox Parquet shards.

Imports ``truebox.schemas``, torch, torchvision and pyarrow only, never the
extraction pipeline (no OpenCV, PyAV or onnxruntime), so training code stays light.

    from truebox.loaders import FrameStream, collate_frames
    ds = FrameStream("DIR", "train", seed=0)
    loader = torch.utils.data.DataLoader(ds, batch_size=8, num_workers=4, collate_fn=collate_frames)

Training at 1/2 or 1/4 resolution? ``FrameStream(..., downscale=2)`` decodes with libjpeg's
scaled IDCT and scales every pixel label (several times cheaper than a full decode and a resize).
"""

from truebox.loaders.collate import TargetList, collate_frames, concat_objects
from truebox.loaders.datasets import FrameDataset, FrameStream, RowGroupShuffleSampler
from truebox.loaders.drone import DroneChipDataset, DroneViewDataset, PlateImages
from truebox.loaders.frames import DOWNSCALES, FrameBlock, ObjectFilter, decode_jpeg_scaled, object_keys
from truebox.loaders.shards import ShardError, ShardIndex, find_shards
from truebox.loaders.transforms import QuadsFromPoints, RandomHorizontalFlip, SanitizeObjects, select_objects

__all__ = [
    "DOWNSCALES",
    "DroneChipDataset",
    "DroneViewDataset",
    "FrameBlock",
    "FrameDataset",
    "FrameStream",
    "ObjectFilter",
    "PlateImages",
    "QuadsFromPoints",
    "RandomHorizontalFlip",
    "RowGroupShuffleSampler",
    "SanitizeObjects",
    "ShardError",
    "ShardIndex",
    "TargetList",
    "collate_frames",
    "concat_objects",
    "decode_jpeg_scaled",
    "find_shards",
    "object_keys",
    "select_objects",
]
