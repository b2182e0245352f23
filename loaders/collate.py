"""Batching samples with a variable number of objects."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from truebox.loaders.frames import object_keys


def collate_frames(batch: Sequence[tuple[Any, dict]]) -> tuple[torch.Tensor | list | None, list[dict]]:
    """``[(image, target), ...] -> (images, targets)``.

    ``images`` is a ``(B, C, H, W)`` tensor when every image has the same shape,
    else the list of images (what torchvision detectors take); None in labels-only
    mode; the list of encoded ``(bytes,)`` tensors with ``decode=False``.
    ``targets`` is the list of target dicts, unchanged.
    """
    images = [b[0] for b in batch]
    targets = [b[1] for b in batch]
    if all(im is None for im in images):
        return None, targets
    if any(im is None for im in images):
        raise ValueError("collate_frames: a batch mixes samples with and without images")
    if all(im.dim() == 3 for im in images) and len({tuple(im.shape) for im in images}) == 1:
        return torch.stack([im.as_subclass(torch.Tensor) for im in images]), targets
    return images, targets


def concat_objects(targets: Sequence[dict]) -> dict[str, torch.Tensor]:
    """The per-object fields of a batch concatenated, with ``batch_index (m,)`` int64.

    Box and keypoint tv_tensors become plain tensors (their canvases may differ).
    Useful for heads that see objects, not images (e.g. kinematics regression).
    """
    if not targets:
        raise ValueError("concat_objects: empty batch")
    keys = object_keys(targets[0])
    for i, t in enumerate(targets[1:], 1):
        if object_keys(t) != keys:
            raise ValueError(f"concat_objects: target {i} has object fields {object_keys(t)}, target 0 has {keys}")
    out = {k: torch.cat([t[k].as_subclass(torch.Tensor) for t in targets]) for k in keys}
    counts = torch.tensor([len(t[keys[0]]) for t in targets], dtype=torch.int64)
    out["batch_index"] = torch.repeat_interleave(torch.arange(len(targets)), counts)
    return out
