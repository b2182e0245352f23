"""Transforms that know the per-object fields of a truebox target.

``torchvision.transforms.v2`` already moves ``boxes``, ``quads``, ``quad_points``
and ``cuboids`` with the image (they are tv_tensors). These add what it cannot
know: dropping an object drops it from every per-object field
(:class:`SanitizeObjects`), a projected footprint is a general quadrilateral, not
the rotated rectangle v2 assumes for XYXYXYXY (:class:`QuadsFromPoints`), and a
mirror image mirrors the corner order (:class:`RandomHorizontalFlip`).

A typical pipeline::

    v2.Compose([RandomHorizontalFlip(), v2.RandomIoUCrop(), v2.Resize(640),
                SanitizeObjects(), QuadsFromPoints(), v2.ToDtype(torch.float32, scale=True)])
"""

from __future__ import annotations

from typing import Any

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

from truebox.loaders.frames import BOXES, QUAD_POINTS, QUADS, object_keys

# FL FR RR RL -> mirrored: the old FR is the new FL, the old RL the new RR
_QUAD_MIRROR = [1, 0, 3, 2]
_CUBOID_MIRROR = [1, 0, 3, 2, 5, 4, 7, 6]


def select_objects(target: dict, keep: torch.Tensor) -> dict:
    """``target`` with only the objects where ``keep`` ``(n,)`` bool is true (every per-object field)."""
    out = dict(target)
    for k in object_keys(target):
        v = target[k]
        sel = v.as_subclass(torch.Tensor)[keep]
        out[k] = tv_tensors.wrap(sel, like=v) if isinstance(v, tv_tensors.TVTensor) else sel
    return out


class SanitizeObjects(v2.Transform):
    """Drop objects whose ``boxes`` became degenerate or left the image, from every per-object field.

    The counterpart of ``v2.SanitizeBoundingBoxes`` for truebox targets (which
    also hold quads, cuboid keypoints, ids and 3D/kinematic labels). Call it
    after crops (``RandomIoUCrop``, ``RandomCrop``) and affine transforms.

    Args:
        min_size: minimum width and height of the clamped box, pixels.
        min_area: minimum area of the clamped box, pixels^2.
    """

    def __init__(self, min_size: float = 1.0, min_area: float = 1.0):
        super().__init__()
        self.min_size = float(min_size)
        self.min_area = float(min_area)

    def forward(self, *inputs: Any) -> Any:
        image, target = inputs if len(inputs) == 2 else inputs[0]
        boxes = target[BOXES]
        h, w = boxes.canvas_size
        b = boxes.as_subclass(torch.Tensor)
        x0, y0 = b[:, 0].clamp(0, w), b[:, 1].clamp(0, h)
        x1, y1 = b[:, 2].clamp(0, w), b[:, 3].clamp(0, h)
        bw, bh = x1 - x0, y1 - y0
        keep = (bw >= self.min_size) & (bh >= self.min_size) & (bw * bh >= self.min_area)
        target = select_objects(target, keep)
        target[BOXES] = tv_tensors.wrap(torch.stack([x0, y0, x1, y1], dim=1)[keep], like=boxes)
        return image, target


class QuadsFromPoints(v2.Transform):
    """Set ``quads`` (XYXYXYXY boxes) from ``quad_points`` (keypoints), e.g. after ``RandomAffine``.

    ``v2`` moves XYXYXYXY boxes as rotated rectangles, which squares a projected
    footprint off under resizes with unequal scales and affine maps; keypoints move
    exactly. Put this after the geometric transforms.
    """

    def forward(self, *inputs: Any) -> Any:
        image, target = inputs if len(inputs) == 2 else inputs[0]
        if QUAD_POINTS not in target:
            return image, target
        pts = target[QUAD_POINTS]
        target = dict(target)
        q = pts.as_subclass(torch.Tensor).reshape(-1, 8)
        like = target.get(QUADS)
        if like is not None:
            target[QUADS] = tv_tensors.BoundingBoxes(q, format="XYXYXYXY", canvas_size=pts.canvas_size, clamping_mode=like.clamping_mode)
        else:
            target[QUADS] = tv_tensors.BoundingBoxes(q, format="XYXYXYXY", canvas_size=pts.canvas_size, clamping_mode=None)
        return image, target


class RandomHorizontalFlip(v2.RandomHorizontalFlip):
    """``v2.RandomHorizontalFlip`` that keeps quads and cuboids in FL FR RR RL order, in box coordinates.

    Quads (``XYXYXYXY`` boxes), quad points and cuboid keypoints are mirrored as
    ``x -> W - x`` (the convention of boxes; ``v2`` mirrors keypoints as
    ``W - 1 - x``, one pixel off from the boxes) and their corners re-ordered so
    the first is still the front-left of the vehicle in the mirrored image.
    3D and kinematic labels are left as they are (a mirrored image is not a view
    of the same scene).
    """

    def transform(self, inpt: Any, params: dict[str, Any]) -> Any:
        if isinstance(inpt, tv_tensors.BoundingBoxes) and inpt.format == tv_tensors.BoundingBoxFormat.XYXYXYXY:
            pts = _mirror(inpt.as_subclass(torch.Tensor).reshape(-1, 4, 2), inpt.canvas_size[1])
            return tv_tensors.wrap(pts[:, _QUAD_MIRROR].reshape(-1, 8), like=inpt)
        if isinstance(inpt, tv_tensors.KeyPoints) and inpt.dim() == 3 and inpt.shape[1] in (4, 8):
            order = _QUAD_MIRROR if inpt.shape[1] == 4 else _CUBOID_MIRROR
            return tv_tensors.wrap(_mirror(inpt.as_subclass(torch.Tensor), inpt.canvas_size[1])[:, order], like=inpt)
        return super().transform(inpt, params)


def _mirror(points: torch.Tensor, width: int) -> torch.Tensor:
    out = points.clone()
    out[..., 0] = width - out[..., 0]
    return out
