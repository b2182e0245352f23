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
    each, ~30 per frame). This pickles them in-band as numpy arrays instead, one
    array per key for the whole batch (the targets' entries concatenated), and
    rebuilds the same tensors and tv_tensors on the other side as views of it.
    """

    def __reduce__(self):
        columns = _pack_columns(self)
        if columns is not None:
            return _unpack_columns, columns
        return _unpack_targets, ([_pack(t) for t in self],)


def _kind(v: Any) -> str:
    if isinstance(v, tv_tensors.BoundingBoxes):
        return "boxes"
    if isinstance(v, tv_tensors.KeyPoints):
        return "keypoints"
    if type(v) is torch.Tensor and v.device.type == "cpu" and not v.requires_grad:
        return "tensor"
    return "object"


def _meta(kind: str, v: Any):
    if kind == "boxes":
        return v.format.name, v.canvas_size, v.clamping_mode
    if kind == "keypoints":
        return v.canvas_size
    return None


def _pack(target: dict) -> list:
    out = []
    for k, v in target.items():
        kind = _kind(v)
        if kind == "object":
            out.append((k, kind, v, None))
        else:
            out.append((k, kind, v.as_subclass(torch.Tensor).numpy(), _meta(kind, v)))
    return out


def _wrap(kind: str, t: torch.Tensor, meta) -> Any:
    if kind == "boxes":
        fmt, canvas, clamping = meta
        return tv_tensors.BoundingBoxes(t, format=fmt, canvas_size=canvas, clamping_mode=clamping)
    if kind == "keypoints":
        return tv_tensors.KeyPoints(t, canvas_size=meta)
    return t


def _unpack_targets(packed: list) -> TargetList:
    targets = TargetList()
    for items in packed:
        t = {}
        for k, kind, v, meta in items:
            t[k] = v if kind == "object" else _wrap(kind, torch.from_numpy(v) if isinstance(v, np.ndarray) else v, meta)
        targets.append(t)
    return targets


def _pack_columns(targets: Sequence[dict]) -> tuple | None:
    """``(n, keys, columns)``: per key, every target's entry joined into one array; None when the targets differ in keys or types.

    A column is ``(kind, data, lengths, metas)``: ``data`` the entries concatenated on their
    first axis (``lengths`` their sizes) or stacked (0-d entries, ``lengths`` None), or the
    list of entries for ``object`` values and entries that do not join (dtype or trailing shape).
    """
    if not targets:
        return None
    keys = tuple(targets[0])
    types = tuple(map(type, targets[0].values()))
    if any(tuple(t) != keys or tuple(map(type, t.values())) != types for t in targets[1:]):
        return None
    columns = []
    for k in keys:
        values = [t[k] for t in targets]
        kind = _kind(values[0])
        if kind == "object":
            columns.append((kind, values, None, None))
            continue
        metas = None
        if kind != "tensor":
            metas = [_meta(kind, v) for v in values]
            values = [v.as_subclass(torch.Tensor) for v in values]  # attribute access on a tv_tensor is slow
        joined = None
        if len({v.dtype for v in values}) == 1:  # (torch.cat would promote mixed dtypes)
            try:
                if values[0].dim() == 0:
                    joined, lengths = torch.stack(values), None
                else:
                    joined, lengths = torch.cat(values), [v.shape[0] for v in values]  # (len() of a tensor is slow)
            except RuntimeError:  # shapes that do not join, or tensors on different devices
                joined = None
        if joined is not None and joined.device.type == "cpu" and not joined.requires_grad:
            columns.append((kind, joined.numpy(), lengths, metas))
        elif all(v.device.type == "cpu" and not v.requires_grad for v in values):
            columns.append((kind, [v.numpy() for v in values], "list", metas))
        else:
            return None
    return len(targets), keys, columns


def _unpack_columns(n: int, keys: tuple, columns: list) -> TargetList:
    per_key = []
    for kind, data, lengths, metas in columns:
        if kind == "object":
            per_key.append(data)
            continue
        if lengths == "list":
            parts = [torch.from_numpy(a) for a in data]
        else:
            whole = torch.from_numpy(data)
            parts = whole.unbind(0) if lengths is None else whole.split_with_sizes(lengths)
        per_key.append(parts if kind == "tensor" else [_wrap(kind, t, m) for t, m in zip(parts, metas)])
    if not keys:
        return TargetList({} for _ in range(n))
    return TargetList(dict(zip(keys, entries)) for entries in zip(*per_key))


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
