import json

import numpy as np
import pytest

from truebox.generator.evaluation import evaluate
from truebox.generator.evaluation.adapters import OutputSpec, nms, obb_to_quads, select_adapter

from .helpers import constant_model, write_split

# One truck per image at x, y, w, h = 30, 20, 20, 32 in a 128 x 64 image. A 64 x 64
# input letterboxes it at scale 0.5 with 16 px of padding on top: in input pixels
# the box is x0, y0, x1, y1 = 15, 26, 25, 42 (centre 20, 34, size 10 x 16).
TRUCK = 2
IMAGE_WH = (128, 64)
BOX_IN = np.array([15.0, 26.0, 25.0, 42.0])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    return write_split(root, [[(TRUCK, 30, 20, 20, 32)], [(TRUCK, 30, 20, 20, 32)]], size_wh=IMAGE_WH)


def yolo_head(n_cls=2, n=12, extra=0):
    out = np.zeros((4 + n_cls + extra, n), np.float32)
    out[2:4] = 1.0
    out[:4, 0] = [20, 34, 10, 16]
    out[4 + 1, 0] = 0.9  # class 1: truck
    out[:4, 1] = [20.5, 34, 10, 16]  # a duplicate, to be suppressed
    out[4 + 1, 1] = 0.8
    out[:4, 2] = [50, 50, 4, 4]  # a false positive of lower score
    out[4 + 0, 2] = 0.3
    return out


def test_yolov8_with_names_and_nms(dataset, tmp_path):
    path = constant_model(tmp_path / "m.onnx", {"output0": yolo_head()}, metadata={"names": "{0: 'car', 1: 'truck'}"})
    rep = evaluate(path, dataset, batch_size=2, progress=False)
    assert rep.adapter == "yolov8"
    assert rep.class_map == {0: "car", 1: "truck"}
    assert rep.n_detections == 4  # per image: the truck and the false car; the duplicate is gone
    assert rep.coco["AP"] == pytest.approx(1.0)  # the false car is of another class
    truck = [d for d in rep.detections if d["category_id"] == TRUCK]
    np.testing.assert_allclose(truck[0]["bbox"], [30, 20, 20, 32], atol=1e-6)
    assert {d["image_id"] for d in rep.detections} == {10, 11}


def test_yolov8_obb_quads(dataset, tmp_path):
    head = yolo_head(extra=1)
    # Rotated by 90 degrees with width and height swapped: the same rectangle.
    head[:4, 0] = [20, 34, 16, 10]
    head[-1, 0] = np.pi / 2
    path = constant_model(tmp_path / "m.onnx", {"output0": head}, metadata={"task": "obb", "names": json.dumps({0: "car", 1: "truck"})})
    rep = evaluate(path, dataset, progress=False)
    assert rep.adapter == "yolov8-obb"
    assert rep.quad is not None
    assert rep.quad["AP"] == pytest.approx(1.0)
    assert rep.coco["AP"] == pytest.approx(1.0)
    q = np.array([d["quad_px"] for d in rep.detections if d["category_id"] == TRUCK][0])
    np.testing.assert_allclose(np.sort(q[:, 0]), [30, 30, 50, 50], atol=1e-4)


def test_end2end_single_tensor(dataset, tmp_path):
    out = np.zeros((20, 6), np.float32)
    out[0] = [*BOX_IN, 0.95, 1]
    path = constant_model(tmp_path / "m.onnx", {"output0": out})
    rep = evaluate(path, dataset, progress=False)
    assert rep.adapter == "end2end"
    # No names: class i is the i-th dataset category, so class 1 is the truck.
    assert rep.coco["AP"] == pytest.approx(1.0)
    assert rep.n_detections == 2


def test_end2end_separate_tensors_with_count(dataset, tmp_path):
    boxes = np.zeros((10, 4), np.float32)
    boxes[0] = BOX_IN
    boxes[1] = [0, 0, 5, 5]  # beyond num_dets: must be dropped
    scores = np.zeros(10, np.float32)
    scores[:2] = [0.9, 0.9]
    labels = np.ones(10, np.int64)
    outs = {"num_dets": np.array([1], np.int64), "det_boxes": boxes, "det_scores": scores, "det_classes": labels}
    path = constant_model(tmp_path / "m.onnx", outs)
    rep = evaluate(path, dataset, progress=False)
    assert rep.adapter == "end2end"
    assert rep.n_detections == 2
    assert rep.coco["AP"] == pytest.approx(1.0)


def test_torchvision_export(dataset, tmp_path):
    # Boxes in image pixels, labels are category ids, one image per call, no batch axis.
    outs = {"boxes": np.array([[30, 20, 50, 52], [0, 0, 8, 8]], np.float32), "labels": np.array([TRUCK, 1], np.int64),
            "scores": np.array([0.9, 0.2], np.float32)}  # fmt: skip
    path = constant_model(tmp_path / "m.onnx", outs, input_hw=(64, 128), batched=False)
    rep = evaluate(path, dataset, batch_size=4, progress=False)
    assert rep.adapter == "torchvision"
    assert rep.coco["AP"] == pytest.approx(1.0)
    assert rep.n_detections == 4


def test_no_adapter_names_the_shapes(dataset, tmp_path):
    path = constant_model(tmp_path / "m.onnx", {"logits": np.zeros(7, np.float32), "embedding": np.zeros((3, 5), np.float32)})
    with pytest.raises(ValueError, match=r"match no adapter: saw logits\[1, 7\], embedding\[1, 3, 5\]"):
        evaluate(path, dataset, progress=False)
    with pytest.raises(ValueError, match="unknown adapter 'yolo5'"):
        select_adapter([OutputSpec("x", (1, 84, 100))], {}, "yolo5")


def test_named_adapter_with_python_network(dataset):
    head = yolo_head()

    def network(batch):
        assert batch.shape[1:] == (3, 640, 640) and batch.dtype == np.float32
        out = np.repeat(head[None] * 10, batch.shape[0], 0)  # 640 input: 10x the 64 px layout
        out[:, 4:] = head[4:]
        return out

    rep = evaluate(network, dataset, adapter="yolov8", class_map={1: "truck"}, progress=False)
    assert rep.n_detections == 2  # class 0 is not mapped: dropped
    assert rep.coco["AP"] == pytest.approx(1.0)


def test_nms_and_obb_corners():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [0, 0, 10, 10], [20, 20, 30, 30]], float)
    keep = nms(boxes, np.array([0.9, 0.8, 0.7, 0.6]), 0.5, classes=np.array([0, 0, 1, 0]))
    assert keep.tolist() == [0, 2, 3]
    q = obb_to_quads(np.array([[0, 0, 4, 2, np.pi / 2]]))[0]
    np.testing.assert_allclose(np.abs(q).max(0), [1, 2], atol=1e-12)
