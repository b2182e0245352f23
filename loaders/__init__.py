"""truebox.loaders: PyTorch datasets over the truebox Parquet shards.

Imports ``truebox.schemas``, torch, torchvision and pyarrow only, never the
extraction pipeline (no OpenCV, PyAV or onnxruntime), so training code stays light.

    from truebox.loaders import FrameStream, collate_frames
    ds = FrameStream("DIR", "train", seed=0)
    loader = torch.utils.data.DataLoader(ds, batch_size=8, num_workers=4, collate_fn=collate_frames)
"""

from truebox.loaders.collate import collate_frames, concat_objects
from truebox.loaders.datasets import FrameDataset, FrameStream, RowGroupShuffleSampler
from truebox.loaders.frames import FrameBlock, ObjectFilter, object_keys
from truebox.loaders.shards import ShardError, ShardIndex, find_shards
from truebox.loaders.transforms import RandomHorizontalFlip, SanitizeObjects, select_objects

__all__ = [
    "FrameBlock",
    "FrameDataset",
    "FrameStream",
    "ObjectFilter",
    "RandomHorizontalFlip",
    "RowGroupShuffleSampler",
    "SanitizeObjects",
    "ShardError",
    "ShardIndex",
    "collate_frames",
    "concat_objects",
    "find_shards",
    "object_keys",
    "select_objects",
]
