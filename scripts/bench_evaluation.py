"""Benchmark the evaluation hook against pycocotools and faster-coco-eval.

Prints, for one synthetic split (default 5000 images x 8 vehicles, noisy
detections with misses, duplicates, wrong classes and crowds):

- the twelve COCO numbers' largest difference to pycocotools (ours and
  faster-coco-eval's);
- the wall time of each evaluator from the same in-memory COCO dicts to the
  summary numbers, and the ratios to faster-coco-eval's and pycocotools' times;
- the time of quad AP (polygon IoU) on the same detections as rotated quads;
- the committed tiny detector's throughput (onnxruntime, batch of 8).

    .venv/bin/python scripts/bench_evaluation.py [--images 5000] [--objects 8]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import time
from pathlib import Path

import numpy as np

from truebox.generator.evaluation.metrics import COCO_STATS, Evaluator, Instances, evaluate_coco, instances_from_coco, instances_from_results

ASSET = Path(__file__).resolve().parents[1] / "generator" / "evaluation" / "assets" / "tiny_detector.onnx"


def synthetic_split(rng: np.random.Generator, n_images: int, per_image: int, n_cats: int = 3):
    images = [{"id": i + 1, "file_name": f"{i:06d}.jpg", "width": 1280, "height": 720} for i in range(n_images)]
    anns, res = [], []
    for im in images:
        n = per_image
        wh = rng.uniform(8, 300, (n, 2))
        xy = rng.uniform(0, 1000, (n, 2))
        cats = rng.integers(1, n_cats + 1, n)
        crowd = rng.random(n) < 0.01
        for k in range(n):
            b = [float(xy[k, 0]), float(xy[k, 1]), float(wh[k, 0]), float(wh[k, 1])]
            anns.append({"id": len(anns) + 1, "image_id": im["id"], "category_id": int(cats[k]), "bbox": b,
                         "area": b[2] * b[3], "iscrowd": int(crowd[k])})  # fmt: skip
            if rng.random() < 0.85:
                jit = rng.normal(0, 0.08, 4) * [wh[k, 0], wh[k, 1], wh[k, 0], wh[k, 1]]
                c = int(cats[k]) if rng.random() < 0.93 else int(rng.integers(1, n_cats + 1))
                res.append({"image_id": im["id"], "category_id": c, "bbox": [b[0] + jit[0], b[1] + jit[1], b[2] + jit[2], b[3] + jit[3]],
                            "score": float(np.round(rng.random(), 3))})  # fmt: skip
        for _ in range(int(rng.integers(0, 3))):
            res.append({"image_id": im["id"], "category_id": int(rng.integers(1, n_cats + 1)),
                        "bbox": [float(v) for v in rng.uniform(0, 600, 4)], "score": float(np.round(rng.random() * 0.5, 3))})  # fmt: skip
    coco = {"images": images, "annotations": anns, "categories": [{"id": c, "name": f"c{c}"} for c in range(1, n_cats + 1)]}
    return coco, res


def run_pycocotools(coco, res):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO()
        gt.dataset = coco
        gt.createIndex()
        e = COCOeval(gt, gt.loadRes(res), "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    return np.asarray(e.stats[:12])


def run_faster(coco, res, core_time=None):
    from faster_coco_eval import COCO, COCOeval_faster

    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(coco)
        e = COCOeval_faster(gt, gt.loadRes(res), "bbox")
        t = time.perf_counter()
        e.evaluate()
        e.accumulate()
        e.summarize()
        if core_time is not None:
            core_time.append(time.perf_counter() - t)
    return np.asarray(e.stats[:12])


def core_times(coco, res, repeats):
    """Matching + accumulation only: faster-coco-eval after its index and loadRes, ours after parsing."""
    fc = []
    for _ in range(repeats):
        run_faster(copy.deepcopy(coco), copy.deepcopy(res), fc)
    truth, dets = instances_from_coco(coco), instances_from_results(res)
    ids, cats = [im["id"] for im in coco["images"]], [c["id"] for c in coco["categories"]]
    ours = []
    for _ in range(repeats):
        t = time.perf_counter()
        Evaluator(truth, dets, ids, cats).evaluate()
        ours.append(time.perf_counter() - t)
    return min(fc), min(ours)


def run_ours(coco, res):
    r = evaluate_coco(coco, res)
    return np.array([r.stats[k] for k in COCO_STATS])


def timed(fn, coco, res, repeats):
    best, out = float("inf"), None
    for _ in range(repeats):
        c, r = copy.deepcopy(coco), copy.deepcopy(res)  # pycocotools changes its inputs
        t = time.perf_counter()
        out = fn(c, r)
        best = min(best, time.perf_counter() - t)
    return best, out


def rotated(boxes_xywh: np.ndarray, angle: np.ndarray) -> np.ndarray:
    x, y, w, h = boxes_xywh.T
    c, s = np.cos(angle), np.sin(angle)
    ax = np.stack([c, s], -1) * (w / 2)[:, None]
    ay = np.stack([-s, c], -1) * (h / 2)[:, None]
    ctr = np.c_[x + w / 2, y + h / 2][:, None]
    return ctr + np.stack([ax - ay, ax + ay, -ax + ay, -ax - ay], 1)


def bench_model(batch: int, iters: int) -> None:
    if not ASSET.is_file():
        print(f"model: {ASSET} not found, skipped")
        return
    import onnxruntime as ort

    sess = ort.InferenceSession(str(ASSET), providers=["CPUExecutionProvider"])
    shape = sess.get_inputs()[0].shape
    x = np.random.default_rng(0).random((batch, 3, shape[2], shape[3]), dtype=np.float32)
    name = sess.get_inputs()[0].name
    sess.run(None, {name: x})
    t = time.perf_counter()
    for _ in range(iters):
        sess.run(None, {name: x})
    dt = time.perf_counter() - t
    print(f"model: {ASSET.name} ({ASSET.stat().st_size / 1e3:.0f} kB), input {shape[2]}x{shape[3]}, batch {batch}, "
          f"CPU: {batch * iters / dt:.1f} images/s ({dt / iters * 1e3:.1f} ms per batch)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=int, default=5000)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2, help="best of this many runs per evaluator")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    coco, res = synthetic_split(np.random.default_rng(args.seed), args.images, args.objects)
    print(f"split: {len(coco['images'])} images, {len(coco['annotations'])} truth boxes, {len(res)} detections")
    t_py, s_py = timed(run_pycocotools, coco, res, 1)
    t_fc, s_fc = timed(run_faster, coco, res, args.repeats)
    t_us, s_us = timed(run_ours, coco, res, args.repeats)
    print(f"max |stat - pycocotools|: truebox {np.abs(s_us - s_py).max():.3e}, faster-coco-eval {np.abs(s_fc - s_py).max():.3e}")
    print("stats:", {k: round(float(v), 6) for k, v in zip(COCO_STATS, s_us)})
    print(f"time  pycocotools {t_py:.3f} s   faster-coco-eval {t_fc:.3f} s   truebox {t_us:.3f} s")
    print(f"ratio truebox / faster-coco-eval = {t_us / t_fc:.3f}   truebox / pycocotools = {t_us / t_py:.3f}")
    c_fc, c_us = core_times(coco, res, args.repeats)
    print(f"matching + accumulation only (no parsing / indexing): faster-coco-eval {c_fc:.3f} s   truebox {c_us:.3f} s   "
          f"ratio {c_us / c_fc:.3f}")  # fmt: skip

    truth = instances_from_coco(coco)
    dets = instances_from_results(res)
    rng = np.random.default_rng(args.seed + 1)
    ang_t = rng.uniform(-np.pi, np.pi, len(truth))
    tq = Instances.create(truth.image_id, truth.category_id, rotated(truth.geometry, ang_t), iscrowd=truth.iscrowd)
    dq = Instances.create(dets.image_id, dets.category_id, rotated(dets.geometry, rng.uniform(-np.pi, np.pi, len(dets))), score=dets.score)
    t = time.perf_counter()
    ev = Evaluator(tq, dq, [im["id"] for im in coco["images"]], [c["id"] for c in coco["categories"]])
    t_pairs = time.perf_counter() - t
    q = ev.evaluate()
    t_quad = time.perf_counter() - t
    print(f"quad AP (polygon IoU, rotated quads): {t_quad:.3f} s ({t_pairs:.3f} s of it polygon IoU of "
          f"{ev.n_pairs} pairs); AP {q.stats['AP']:.4f}; box-evaluation ratio {t_quad / t_us:.2f}")  # fmt: skip
    bench_model(batch=8, iters=20)


if __name__ == "__main__":
    main()
