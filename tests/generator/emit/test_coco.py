import contextlib
import io
import json

import numpy as np
import pytest

from truebox.generator.emit import projection as P
from truebox.schemas import coco as C


def _load(dataset, split="train"):
    return json.loads((dataset / C.annotations_path(split)).read_text())


def test_pycocotools_self_evaluation_gives_ap_one(dataset):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(dataset / C.annotations_path("train")))
        dets = [{"image_id": a["image_id"], "category_id": a["category_id"], "bbox": a["bbox"], "score": 1.0} for a in gt.dataset["annotations"]]
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)
    assert len(gt.getCatIds()) == len(C.CATEGORIES)


@pytest.mark.slow  # importing torchvision dominates
def test_torchvision_coco_detection_reads_images_and_targets(dataset):
    from torchvision.datasets import CocoDetection

    with contextlib.redirect_stdout(io.StringIO()):
        ds = CocoDetection(str(dataset / C.images_dir("train")), str(dataset / C.annotations_path("train")))
    img, target = ds[0]
    coco = _load(dataset)
    assert img.size == (coco["images"][0]["width"], coco["images"][0]["height"])
    assert len(target) == sum(a["image_id"] == coco["images"][0]["id"] for a in coco["annotations"])
    assert len(target[0]["keypoints"]) == 24 and "truebox" in target[0]


def test_annotations_follow_the_coco_conventions(dataset):
    coco = _load(dataset)
    ids = [a["id"] for a in coco["annotations"]]
    assert ids == list(range(1, len(ids) + 1))
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        img = coco["images"][a["image_id"] - 1]
        assert 0 <= x and 0 <= y and x + w <= img["width"] + 1e-6 and y + h <= img["height"] + 1e-6
        assert a["iscrowd"] == 0 and a["area"] > 0
        seg = np.asarray(a["segmentation"][0]).reshape(-1, 2)
        assert seg.shape[0] >= 3 and (seg >= -1e-6).all()
        assert a["num_keypoints"] == sum(v > 0 for v in a["keypoints"][2::3])


def test_corner_visibility_hides_the_far_side():
    # a unit cube 10 m in front of a camera at the origin looking along +z (camera frame):
    # the near face (z = 10) is seen, the far face (z = 11) only where a side face shows it
    ground = np.array([[[0.5, -0.5, 10], [0.5, 0.5, 10], [-0.5, 0.5, 10], [-0.5, -0.5, 10],
                        [0.5, -0.5, 11], [0.5, 0.5, 11], [-0.5, 0.5, 11], [-0.5, -0.5, 11]]], float)  # fmt: skip
    vis = P.corner_visibility(ground)
    assert vis[0, :4].all() and not vis[0, 4:].any()
    shifted = ground + [3.0, 0.0, 0.0]  # now the cube's -x side faces the camera
    vis = P.corner_visibility(shifted)
    assert vis[0, 6] and vis[0, 7] and not vis[0, 4] and not vis[0, 5]


def test_clip_and_area():
    square = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    clipped = P.clip_polygon_to_rect(square, 10, 10)
    assert P.polygon_area(clipped) == pytest.approx(25.0)
    assert P.polygon_area(P.convex_hull(np.vstack([square, [[0.0, 0.0]]]))) == pytest.approx(100.0)


def test_keypoints_outside_the_image_or_behind_are_not_labelled():
    from truebox.generator.emit.coco import keypoints_array

    px = np.array([[[-10.0, 5.0]] + [[5.0, 5.0]] * 7])
    kp = keypoints_array(px, None, np.array([20]), np.array([20]))
    assert kp[0, 0].tolist() == [0, 0, C.VISIBILITY_NOT_LABELLED] and kp[0, 1].tolist() == [5, 5, C.VISIBILITY_VISIBLE]
    cam = np.tile([[0.0, 0.0, 10.0]], (1, 8, 1))
    cam[0, 2, 2] = -1.0  # behind the camera
    assert keypoints_array(px, cam, np.array([20]), np.array([20]))[0, 2, 2] == C.VISIBILITY_NOT_LABELLED


def test_segmentation_is_the_clipped_silhouette():
    from truebox.generator.emit.coco import segmentation_for

    cub = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]] * 2)
    seg, area = segmentation_for(cub, cub[:4], np.array([0, 0, 5, 5]), 10, 10)
    assert P.polygon_area(seg) == pytest.approx(25.0) == area
    nan = np.full((8, 2), np.nan)
    box, area = segmentation_for(nan, nan[:4], np.array([1.0, 2.0, 4.0, 6.0]), 10, 10)
    assert P.polygon_area(box) == pytest.approx(12.0) == area
