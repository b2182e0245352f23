import contextlib
import copy
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from truebox.generator.cli import main as cli_main
from truebox.generator.evaluation import EvalSplit, evaluate
from truebox.generator.evaluation.metrics import COCO_STATS

from .helpers import constant_model, write_split

ASSET = Path(__file__).resolve().parents[3] / "generator" / "evaluation" / "assets" / "tiny_detector.onnx"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    rng = np.random.default_rng(3)
    per_image, ext = [], []
    for i in range(8):
        boxes, attrs = [], []
        for j in range(4):
            w, h = rng.uniform(8, 40, 2)
            x, y = rng.uniform(0, 120), rng.uniform(0, 80)
            boxes.append((int(rng.integers(1, 4)), float(x), float(y), float(w), float(h)))
            attrs.append({"occlusion_level": j % 3, "truncation": 0.0, "distance_m": 10.0 + 15 * j,
                          "kinematics": {"speed_mps": 3.0 * j, "yaw_rate_radps": 0.1 * (j - 1)},
                          "center_cam_m": [j, 1.0, 10.0 + 15 * j], "size_lwh_m": [4.5, 1.8, 1.5], "yaw_cam_rad": 0.1 * j})  # fmt: skip
        per_image.append(boxes)
        ext.append(attrs)
    return write_split(tmp_path_factory.mktemp("ds"), per_image, size_wh=(160, 120), ext=ext)


def truth_of(root):
    coco = json.loads((root / "annotations" / "instances_test.json").read_text())
    by_file = {}
    for a in coco["annotations"]:
        by_file.setdefault(a["image_id"], []).append(a)
    return coco, by_file


def echo_model(root, shift_px=0.0, drop_every=0):
    """A Python detector that returns the truth (optionally shifted, some dropped), in image order."""
    coco, by_image = truth_of(root)
    order = iter([im["id"] for im in coco["images"]])

    def model(images):
        out = []
        for _ in images:
            anns = by_image.get(next(order), [])
            if drop_every:
                anns = [a for k, a in enumerate(anns) if k % drop_every]
            b = np.array([a["bbox"] for a in anns], float).reshape(-1, 4)
            b[:, 0] += shift_px
            xyxy = np.c_[b[:, :2], b[:, :2] + b[:, 2:]]
            quads = np.array([a["truebox"]["quad_px"] for a in anns], float).reshape(-1, 4, 2) + [shift_px, 0]
            ext = [a["truebox"] for a in anns]
            out.append({"boxes": xyxy, "scores": np.linspace(0.9, 0.5, len(anns)), "labels": [a["category_id"] - 1 for a in anns],
                        "quads": quads, "center_cam_m": [e["center_cam_m"] for e in ext], "size_lwh_m": [e["size_lwh_m"] for e in ext],
                        "yaw_cam_rad": [e["yaw_cam_rad"] for e in ext]})  # fmt: skip
        return out

    return model


def pycoco_stats(coco, results):
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = copy.deepcopy(coco)
        c.createIndex()
        e = COCOeval(c, c.loadRes(copy.deepcopy(results)), "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    return e.stats


def test_truth_echo_scores_one_everywhere(dataset):
    rep = evaluate(echo_model(dataset), dataset, batch_size=3, progress=False)
    assert rep.adapter == "callable"
    assert rep.coco["AP"] == pytest.approx(1.0) and rep.coco["AR100"] == pytest.approx(1.0)
    assert rep.quad["AP"] == pytest.approx(1.0)
    assert rep.breakdown and all(r.AP == pytest.approx(1.0) for r in rep.breakdown)
    assert {r.attribute for r in rep.breakdown} >= {"occlusion_level", "distance_m", "speed_mps", "abs_yaw_rate_radps"}
    assert rep.errors_3d["ATE"] == 0.0 and rep.errors_3d["n_matched"] == rep.n_truth


def test_shifted_and_missing_boxes_match_pycocotools(dataset):
    rep = evaluate(echo_model(dataset, shift_px=3.0, drop_every=3), dataset, progress=False)
    coco, _ = truth_of(dataset)
    ref = pycoco_stats(coco, rep.detections)
    np.testing.assert_allclose([rep.coco[k] for k in COCO_STATS], ref, atol=1e-12)
    assert 0 < rep.coco["AP"] < 1
    # The breakdown ignores out-of-bin truth: dropped boxes are the k % 3 == 0 ones, so the
    # occlusion-level-0 bin (k = 0, 3) has recall 1/2 while level 1 (k = 1) is found.
    rows = {(r.attribute, r.label): r for r in rep.breakdown}
    assert rows[("occlusion_level", "1 partly occluded")].AR100 > rows[("occlusion_level", "0 fully visible")].AR100


def test_report_files(dataset, tmp_path):
    rep = evaluate(echo_model(dataset, shift_px=2.0, drop_every=2), dataset, progress=False)
    rep.write(tmp_path / "out", gallery=2)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert set(COCO_STATS) <= set(report["coco"])
    dets = json.loads((tmp_path / "out" / "detections.json").read_text())
    coco, _ = truth_of(dataset)
    assert {d["image_id"] for d in dets} <= {im["id"] for im in coco["images"]}
    assert (tmp_path / "out" / "pr_curves.png").stat().st_size > 1000
    assert len(list((tmp_path / "out" / "gallery").glob("*.png"))) == 2
    html = (tmp_path / "out" / "report.html").read_text()
    assert "AP by truth attribute" in html and "gallery/" in html
    assert not list((tmp_path / "out").rglob(".*.tmp"))


def test_cli_writes_report(dataset, tmp_path):
    coco, _ = truth_of(dataset)
    # An NMS-free graph that returns the first image's truth (in 640 x 640 letterboxed input pixels) for every image.
    first = [a for a in coco["annotations"] if a["image_id"] == coco["images"][0]["id"]]
    rows = np.zeros((10, 6), np.float32)
    scale, pad_y = 640 / 160, (640 - 120 * 640 / 160) / 2
    for k, a in enumerate(first):
        x, y, w, h = a["bbox"]
        rows[k] = [x * scale, y * scale + pad_y, (x + w) * scale, (y + h) * scale + pad_y, 0.9 - 0.1 * k, a["category_id"] - 1]
    model = constant_model(tmp_path / "m.onnx", {"output0": rows}, input_hw=(640, 640))
    code = cli_main(["evaluate", str(model), str(dataset), "--out", str(tmp_path / "r"), "--no-progress", "--gallery", "1"])
    assert code == 0
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert report["adapter"] == "end2end" and report["n_images"] == 8
    dets = json.loads((tmp_path / "r" / "detections.json").read_text())
    assert {d["image_id"] for d in dets} == {im["id"] for im in coco["images"]}
    np.testing.assert_allclose([report["coco"][k] for k in COCO_STATS], pycoco_stats(coco, dets), atol=1e-12)
    assert 0 < report["coco"]["AP"] < 1  # right on the first image only
    assert (tmp_path / "r" / "report.md").read_text().startswith("# Detector evaluation")
    # Bad input: a clear message and a non-zero exit.
    assert cli_main(["evaluate", str(tmp_path / "none.onnx"), str(dataset), "--out", str(tmp_path / "x"), "--no-progress"]) == 1


def test_committed_model_detects_rendered_vehicles(tmp_path):
    assert ASSET.is_file(), f"the committed detector is missing: {ASSET}"
    assert ASSET.stat().st_size < 5e6
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_tiny_detector", ASSET.parents[3] / "scripts" / "train_tiny_detector.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.write_dataset(tmp_path, {"test": 8}, seed=12345)
    rep = evaluate(ASSET, tmp_path, progress=False)
    coco = json.loads((tmp_path / "annotations" / "instances_test.json").read_text())
    np.testing.assert_allclose([rep.coco[k] for k in COCO_STATS], pycoco_stats(coco, rep.detections), atol=1e-12)
    assert rep.coco["AP50"] > 0.2  # a real detector, not noise


def test_bad_input_messages(dataset, tmp_path):
    with pytest.raises(FileNotFoundError, match="instances_val.json: no COCO file for split 'val'"):
        evaluate(echo_model(dataset), dataset, split="val", progress=False)
    with pytest.raises(ValueError, match="'tram' is not a dataset category"):
        evaluate(echo_model(dataset), dataset, adapter="yolov8", class_map={0: "tram"}, progress=False)
    with pytest.raises(ValueError, match="key 'annotations' must be a list"):
        EvalSplit.from_coco({"images": [], "categories": []}, tmp_path)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(ValueError, match="bad.onnx: onnxruntime could not load"):
        evaluate(bad, dataset, progress=False)


def test_import_does_not_pull_the_video_pipeline():
    code = (
        "import sys, truebox.generator.evaluation as e\n"
        "heavy = [m for m in ('cv2', 'av', 'onnxruntime', 'torch', 'matplotlib') if m in sys.modules]\n"
        "heavy += [m for m in sys.modules if m.startswith(('truebox.generator.extract', 'truebox.generator.synth'))]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
