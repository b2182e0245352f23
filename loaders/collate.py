"""Batching samples with a variable number of objects."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import get_worker_info
from torchvision import tv_tensors

from truebox.loaders.frames import object_keys


class TargetList(list):
    """The targets of a batch: a plain list of dicts, cheap to send between processes.

    Sent from a DataLoader worker, every tensor of every target would otherwise
    become its own shared-memory segment (a file descriptor and a few syscalls
    each, ~30 per frame); this pickles them in-band as numpy arrays instead and
    rebuilds the same tensors and tv_tensors on the other side.
    """

    def __reduce__(self):
        return _unpack_targets, ([_pack(t) for t in self],)


def _pack(target: dict) -> list:
    out = []
    for k, v in target.items():
        if isinstance(v, tv_tensors.BoundingBoxes):
            out.append((k, "boxes", v.as_subclass(torch.Tensor).numpy(), (v.format.name, v.canvas_size, v.clamping_mode)))
        elif isinstance(v, tv_tensors.KeyPoints):
            out.append((k, "keypoints", v.as_subclass(torch.Tensor).numpy(), v.canvas_size))
        elif type(v) is torch.Tensor and v.device.type == "cpu" and not v.requires_grad:
            out.append((k, "tensor", v.numpy(), None))
        else:
            out.append((k, "object", v, None))
    return out


def _unpack_targets(packed: list) -> TargetList:
    targets = TargetList()
    for items in packed:
        t = {}
        for k, kind, v, meta in items:
            if kind == "boxes":
                fmt, canvas, clamping = meta
                t[k] = tv_tensors.BoundingBoxes(torch.from_numpy(v), format=fmt, canvas_size=canvas, clamping_mode=clamping)
            elif kind == "keypoints":
                t[k] = tv_tensors.KeyPoints(torch.from_numpy(v), canvas_size=meta)
            elif kind == "tensor":
                t[k] = torch.from_numpy(v) if isinstance(v, np.ndarray) else v
            else:
                t[k] = v
        targets.append(t)
    return targets


def _channels_last(im: torch.Tensor) -> bool:
    """A ``(C, H, W)`` view of ``(H, W, C)`` memory, the layout ``decode_jpeg`` and PIL produce."""
    return im.permute(1, 2, 0).is_contiguous() and not im.is_contiguous()


def _stack(images: list[torch.Tensor]) -> torch.Tensor:
    plain = [im.as_subclass(torch.Tensor) for im in images]
    # decoders hand out (C, H, W) views of (H, W, C) memory: stacking those as (B, H, W, C)
    # is a plain copy, while a (B, C, H, W)-contiguous batch would transpose every pixel
    # (about 3x the cost of the copy); the batch keeps the channels-last layout instead
    hwc = all(_channels_last(im) for im in plain)
    if hwc:
        plain = [im.permute(1, 2, 0) for im in plain]
    if get_worker_info() is None:
        out = torch.stack(plain)
    else:
        # in a worker, stack straight into shared memory (one copy instead of two), as default_collate does
        numel = sum(im.numel() for im in plain)
        storage = plain[0]._typed_storage()._new_shared(numel, device=plain[0].device)
        out = plain[0].new(storage).resize_(len(plain), *plain[0].shape)
        torch.stack(plain, out=out)
    return out.permute(0, 3, 1, 2) if hwc else out


def collate_frames(batch: Sequence[tuple[Any, dict]]) -> tuple[torch.Tensor | list | None, list[dict]]:
    """``[(image, target), ...] -> (images, targets)``.

    ``images`` is a ``(B, C, H, W)`` tensor when every image has the same shape,
    else the list of images (what torchvision detectors take). Decoded frames are
    ``(C, H, W)`` views of ``(H, W, C)`` memory, and the batch keeps that layout
    (``images.is_contiguous(memory_format=torch.channels_last)``: what convolutions
    take as is; ``.contiguous()`` gives ``(B, C, H, W)`` memory); images of any other
    layout are stacked ``(B, C, H, W)``-contiguous. None in labels-only
    mode; the list of encoded ``(bytes,)`` tensors with ``decode=False``.
    ``targets`` is the list of target dicts, unchanged (a :class:`TargetList`,
    which crosses from DataLoader workers in one piece).
    """
    images = [b[0] for b in batch]
    targets = TargetList(b[1] for b in batch)
    if all(im is None for im in images):
        return None, targets
    if any(im is None for im in images):
        raise ValueError("collate_frames: a batch mixes samples with and without images")
    if all(im.dim() == 3 for im in images) and len({tuple(im.shape) for im in images}) == 1:
        return _stack(images), targets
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
