import contextlib
import copy
import io

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from truebox.generator.evaluation.metrics import (
    COCO_STATS,
    Evaluator,
    Instances,
    errors_3d,
    evaluate_coco,
    instances_from_coco,
    instances_from_results,
)


def random_split(rng, n_img=30, per=8, cats=3, crowd=0.05):
    """Truth and noisy detections: misses, wrong classes, duplicates, score ties, crowds."""
    images = [{"id": i + 1, "file_name": f"{i}.jpg", "width": 640, "height": 480} for i in range(n_img)]
    anns, res = [], []
    for im in images:
        for _ in range(rng.integers(0, per + 1)):
            w, h = rng.uniform(4, 200, 2)
            x, y = rng.uniform(0, 400, 2)
            c = int(rng.integers(1, cats + 1))
            anns.append(dict(id=len(anns) + 1, image_id=im["id"], category_id=c, bbox=[x, y, w, h],
                             area=float(w * h * rng.uniform(0.8, 1)), iscrowd=int(rng.random() < crowd)))  # fmt: skip
            for _ in range(rng.integers(0, 3)):
                res.append(dict(image_id=im["id"], category_id=c if rng.random() < 0.9 else int(rng.integers(1, cats + 1)),
                                bbox=[x + rng.normal(0, w * 0.1), y + rng.normal(0, h * 0.1), w * rng.uniform(0.8, 1.2), h * rng.uniform(0.8, 1.2)],
                                score=float(np.round(rng.random(), 1))))  # fmt: skip
        for _ in range(rng.integers(0, 3)):
            res.append(dict(image_id=im["id"], category_id=int(rng.integers(1, cats + 1)), bbox=list(rng.uniform(0, 300, 4)),
                            score=float(np.round(rng.random(), 1))))  # fmt: skip
    cats_ = [{"id": c, "name": f"c{c}"} for c in range(1, cats + 2)]  # the last category has no truth
    return {"images": images, "annotations": anns, "categories": cats_}, res


def pycoco(gt, res):
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = copy.deepcopy(gt)
        c.createIndex()
        d = c.loadRes(copy.deepcopy(res))
        e = COCOeval(c, d, "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    return e


@pytest.mark.parametrize("seed, n_img, per", [(0, 30, 8), (1, 4, 40), (2, 60, 3), (3, 10, 120)])
def test_equal_to_pycocotools(seed, n_img, per):
    gt, res = random_split(np.random.default_rng(seed), n_img, per)
    ref = pycoco(gt, res)
    got = evaluate_coco(gt, res)
    np.testing.assert_allclose([got.stats[k] for k in COCO_STATS], ref.stats, atol=1e-12)
    np.testing.assert_allclose(got.precision, ref.eval["precision"], atol=1e-12)
    np.testing.assert_allclose(got.recall, ref.eval["recall"], atol=1e-12)


def test_echo_of_truth_scores_one():
    gt, _ = random_split(np.random.default_rng(5), 20, 6, crowd=0.0)
    res = [dict(image_id=a["image_id"], category_id=a["category_id"], bbox=a["bbox"], score=1.0) for a in gt["annotations"]]
    got = evaluate_coco(gt, res)
    assert got.stats["AP"] == 1.0 and got.stats["AP50"] == 1.0 and got.stats["AR100"] == 1.0


@pytest.mark.parametrize("shift", [0.0, 0.1, 0.2, 0.35])
def test_shifted_boxes_give_pycocotools_ap(shift):
    rng = np.random.default_rng(7)
    gt, _ = random_split(rng, 15, 5, crowd=0.0)
    res = [dict(image_id=a["image_id"], category_id=a["category_id"],
                bbox=[a["bbox"][0] + shift * a["bbox"][2], a["bbox"][1], a["bbox"][2], a["bbox"][3]], score=float(rng.random()))
           for a in gt["annotations"]]  # fmt: skip
    ref = pycoco(gt, res)
    got = evaluate_coco(gt, res)
    np.testing.assert_allclose([got.stats[k] for k in COCO_STATS], ref.stats, atol=1e-12)
    # A horizontal shift of s widths gives IoU (1 - s) / (1 + s): AP50 is 1 exactly when that is >= 0.5.
    iou = (1 - shift) / (1 + shift)
    assert got.stats["AP50"] == (1.0 if iou >= 0.5 else 0.0)


def test_quads_of_rectangles_equal_boxes():
    gt, res = random_split(np.random.default_rng(9), 20, 6)

    def quads(boxes):
        x, y, w, h = boxes.T
        return np.stack([np.c_[x, y], np.c_[x + w, y], np.c_[x + w, y + h], np.c_[x, y + h]], 1)

    t = instances_from_coco(gt)
    d = instances_from_results(res)
    tq = Instances.create(t.image_id, t.category_id, quads(t.geometry), area=t.area, iscrowd=t.iscrowd)
    dq = Instances.create(d.image_id, d.category_id, quads(d.geometry), score=d.score)
    ids = [im["id"] for im in gt["images"]]
    cats = [c["id"] for c in gt["categories"]]
    box = Evaluator(t, d, ids, cats).evaluate()
    quad = Evaluator(tq, dq, ids, cats).evaluate()
    for k in COCO_STATS:
        assert quad.stats[k] == pytest.approx(box.stats[k], abs=1e-9)


def test_ignored_truth_is_neither_hit_nor_miss():
    gt = {"images": [{"id": 1}], "categories": [{"id": 1}],
          "annotations": [dict(id=1, image_id=1, category_id=1, bbox=[0, 0, 10, 10], area=100),
                          dict(id=2, image_id=1, category_id=1, bbox=[50, 50, 10, 10], area=100)]}  # fmt: skip
    # Only the first box is found.
    res = [dict(image_id=1, category_id=1, bbox=[0, 0, 10, 10], score=0.9)]
    ev = Evaluator(instances_from_coco(gt), instances_from_results(res), [1], [1])
    assert ev.evaluate().stats["AR100"] == 0.5
    assert ev.evaluate(ignore=np.array([False, True])).stats["AP"] == pytest.approx(1.0)  # the miss is ignored
    # Ignoring the found box: its detection is ignored too, and the miss remains.
    assert ev.evaluate(ignore=np.array([True, False])).stats["AR100"] == 0.0


def test_detection_on_unknown_image_is_an_error():
    gt, _ = random_split(np.random.default_rng(1), 3, 2)
    with pytest.raises(ValueError, match=r"image ids \[99\]"):
        evaluate_coco(gt, [dict(image_id=99, category_id=1, bbox=[0, 0, 1, 1], score=1.0)])


def test_errors_3d_known_offsets():
    center = np.array([[0.0, 1.0, 20.0], [5.0, 1.0, 30.0]])
    size = np.array([[4.0, 2.0, 1.5], [4.0, 2.0, 1.5]])
    yaw = np.array([0.1, 3.1])
    det_center = center + np.array([[0.3, 5.0, 0.4], [0.0, 0.0, 3.0]])  # y (height) is not in the BEV distance
    det_size = size * np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    det_size[0, 0] = 2.0  # half the length: IoU 0.5
    det_yaw = np.array([0.3, -3.1])  # 0.2 and 2 pi - 6.2 = 0.0832 wrapped
    e = errors_3d([1, 1], [1, 1], center, size, yaw, [1, 1], [1, 1], [0.9, 0.8], det_center, det_size, det_yaw)
    assert e["n_matched"] == 1  # the second is 3 m away
    assert e["ATE"] == pytest.approx(0.5)
    assert e["ASE"] == pytest.approx(0.5)
    assert e["AOE"] == pytest.approx(0.2)
