"""Transforms v2 move boxes, quads and cuboid corners with the image."""

import numpy as np
import pytest
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

from truebox.loaders import FrameDataset, object_keys
from truebox.loaders.transforms import QuadsFromPoints, RandomHorizontalFlip, SanitizeObjects


def _bright(image):
    return image.as_subclass(torch.Tensor).float().mean(0) > 150


def _box_fill(mask, box):
    x0, y0, x1, y1 = box.tolist()
    h, w = mask.shape
    xs, ys = torch.arange(w) + 0.5, torch.arange(h) + 0.5
    inside = ((xs >= x0) & (xs <= x1))[None, :] & ((ys >= y0) & (ys <= y1))[:, None]
    return mask[inside].float().mean().item() if inside.any() else 0.0


def _sample_with_one_object(folder):
    ds = FrameDataset(folder, "train")
    for i in range(len(ds)):
        image, t = ds[i]
        if len(t["boxes"]) == 1:
            return image, t
    raise AssertionError("no frame with one object")


PIPELINES = {
    "flip": v2.Compose([v2.RandomHorizontalFlip(p=1.0), QuadsFromPoints()]),
    "truebox_flip": v2.Compose([RandomHorizontalFlip(p=1.0), QuadsFromPoints()]),
    "resize": v2.Compose([v2.Resize((150, 210)), QuadsFromPoints()]),
    "crop": v2.Compose([v2.Pad(20), v2.RandomCrop((100, 120)), QuadsFromPoints()]),
    "affine": v2.Compose([v2.RandomAffine(degrees=(20, 20), translate=(0.05, 0.05), scale=(0.9, 0.9)), QuadsFromPoints()]),
    "iou_crop": v2.Compose([v2.RandomIoUCrop(min_scale=0.5, sampler_options=[0.0]), SanitizeObjects(), QuadsFromPoints()]),
}


@pytest.mark.parametrize("name", list(PIPELINES))
def test_boxes_stay_on_the_vehicle(dataset_dir, name):
    torch.manual_seed(0)
    image, t = _sample_with_one_object(dataset_dir[0])
    before = _box_fill(_bright(image), t["boxes"][0])
    assert before > 0.8  # the drawn vehicle fills its box
    out_img, out = PIPELINES[name](image, t)
    assert isinstance(out["boxes"], tv_tensors.BoundingBoxes) and isinstance(out["cuboids"], tv_tensors.KeyPoints)
    assert out["boxes"].canvas_size == tuple(out_img.shape[-2:]) == out["cuboids"].canvas_size
    if len(out["boxes"]) == 0:
        assert name == "iou_crop" and all(len(out[k]) == 0 for k in object_keys(out))
        return
    mask = _bright(out_img)
    box = out["boxes"][0]
    # the mark is inside the moved box: bright pixels fill it, and few bright pixels lie outside it
    expected = 1.0
    if name == "affine":  # the box of a rectangle turned by 20 degrees is partly empty
        w0, h0 = (t["boxes"][0, 2:] - t["boxes"][0, :2]).tolist()
        c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
        expected = w0 * h0 / ((w0 * c + h0 * s) * (w0 * s + h0 * c))
    assert _box_fill(mask, box) > 0.8 * expected
    x0, y0, x1, y1 = box.tolist()
    ys, xs = torch.nonzero(mask, as_tuple=True)
    outside = ((xs + 0.5 < x0 - 2) | (xs + 0.5 > x1 + 2) | (ys + 0.5 < y0 - 2) | (ys + 0.5 > y1 + 2)).float().mean()
    assert outside < 0.05
    # the footprint corners move exactly like the cuboid's bottom (both keypoints), and
    # QuadsFromPoints gives the quad boxes the same corners
    np.testing.assert_allclose(out["quad_points"][0].numpy(), out["cuboids"][0, :4].numpy(), atol=1e-4)
    np.testing.assert_allclose(out["quads"][0].numpy(), out["quad_points"][0].reshape(8).numpy(), atol=1e-5)
    assert out["quads"].format == tv_tensors.BoundingBoxFormat.XYXYXYXY
    # the footprint lies in the box, which is clamped to the image (v2's flip moves keypoints 1 px off)
    h, w = out_img.shape[-2:]
    pts = torch.stack([out["quad_points"][0, :, 0].clamp(0, w), out["quad_points"][0, :, 1].clamp(0, h)], dim=1)
    assert x0 - 1.01 <= pts[:, 0].min() and pts[:, 0].max() <= x1 + 1.01
    assert y0 - 1.01 <= pts[:, 1].min() and pts[:, 1].max() <= y1 + 1.01


def test_v2_moves_quads_as_rotated_rectangles(dataset_dir):
    # why QuadsFromPoints exists: a trapezoid footprint comes out of a v2 crop squared off
    image, t = _sample_with_one_object(dataset_dir[0])
    _, out = v2.RandomCrop((90, 120))(image, t)
    q, p = out["quads"][0].reshape(4, 2), out["quad_points"][0]
    assert torch.cdist(p, q).min(dim=1).values.max() > 1.0
    _, fixed = QuadsFromPoints()(image, out)
    assert torch.allclose(fixed["quads"][0].reshape(4, 2), p)


def test_flip_keeps_front_left_first(dataset_dir):
    image, t = _sample_with_one_object(dataset_dir[0])
    _, ours = RandomHorizontalFlip(p=1.0)(image, t)
    w = image.shape[-1]
    q = t["quads"][0].reshape(4, 2).clone()
    q[:, 0] = w - q[:, 0]
    c = t["cuboids"][0].as_subclass(torch.Tensor).clone()
    c[:, 0] = w - c[:, 0]
    # the mirrored vehicle's front-left is the mirror of the old front-right
    np.testing.assert_allclose(ours["quads"][0].reshape(4, 2).numpy(), q[[1, 0, 3, 2]].numpy(), atol=1e-4)
    np.testing.assert_allclose(ours["cuboids"][0].numpy(), c[[1, 0, 3, 2, 5, 4, 7, 6]].numpy(), atol=1e-4)
    np.testing.assert_allclose(ours["quad_points"][0].numpy(), q[[1, 0, 3, 2]].numpy(), atol=1e-4)
    np.testing.assert_allclose(ours["boxes"][0].numpy(), [w - t["boxes"][0, 2], t["boxes"][0, 1], w - t["boxes"][0, 0], t["boxes"][0, 3]], atol=1e-4)


def test_sanitize_drops_objects_from_every_field(dataset_dir):
    ds = FrameDataset(dataset_dir[0], "train")
    image, t = next((im, t) for im, t in (ds[i] for i in range(len(ds))) if len(t["boxes"]) >= 3)
    boxes = t["boxes"].clone()
    boxes[1] = torch.tensor([-30.0, -30.0, -10.0, -10.0])  # left the image
    t = {**t, "boxes": tv_tensors.wrap(boxes, like=t["boxes"])}
    _, out = SanitizeObjects()(image, t)
    n = len(t["boxes"])
    keep = [i for i in range(n) if i != 1]
    for k in object_keys(t):
        assert len(out[k]) == n - 1, k
        assert torch.equal(out[k].as_subclass(torch.Tensor), t[k].as_subclass(torch.Tensor)[keep]) or k == "boxes"
        assert type(out[k]) is type(t[k])
    assert torch.equal(out["camera_K"], t["camera_K"]) and out["frame"] == t["frame"]
