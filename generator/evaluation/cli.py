"""``truebox evaluate MODEL.onnx DATASET_DIR --out DIR``: score an ONNX detector on a dataset split."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="ONNX detector (.onnx)")
    parser.add_argument("dataset", help="dataset folder written by `truebox generate` (annotations/, images/)")
    parser.add_argument("--split", default="test", help="split to score (default: test)")
    parser.add_argument("--adapter", default="auto", help="output convention: auto, yolov8, yolov8-obb, end2end, torchvision")
    parser.add_argument("--batch-size", type=int, default=8, help="images per inference call (default: 8)")
    parser.add_argument("--class-map", default=None, help='JSON object model class -> category id or name, e.g. \'{"0": "car"}\'')
    parser.add_argument("--cpu", action="store_true", help="use the CPU provider even when CUDA is available")
    parser.add_argument("--gallery", type=int, default=6, help="worst frames drawn in the report (default: 6)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--out", required=True, help="folder for report.json, detections.json, report.md/.html, figures")


def run(args: argparse.Namespace) -> int:
    from truebox.generator.evaluation.adapters import ADAPTERS
    from truebox.generator.evaluation.api import evaluate

    if args.adapter != "auto" and args.adapter not in ADAPTERS:
        print(f"truebox evaluate: unknown adapter {args.adapter!r} (expected auto or one of: {', '.join(ADAPTERS)})", file=sys.stderr)
        return 2
    class_map = None
    if args.class_map:
        try:
            class_map = {int(k): v for k, v in json.loads(args.class_map).items()}
        except (json.JSONDecodeError, AttributeError, ValueError) as e:
            print(f"truebox evaluate: --class-map must be a JSON object of class index -> category ({e})", file=sys.stderr)
            return 2
    try:
        report = evaluate(
            args.model, args.dataset, args.adapter, split=args.split, batch_size=args.batch_size,
            class_map=class_map, providers=["CPUExecutionProvider"] if args.cpu else None,
            progress=not args.no_progress,
        )  # fmt: skip
    except (FileNotFoundError, ValueError) as e:
        print(f"truebox evaluate: {e}", file=sys.stderr)
        return 1
    out = report.write(args.out, gallery=args.gallery)
    c = report.coco
    print(
        f"{report.split}: {report.n_images} images, adapter {report.adapter}: AP {c['AP']:.4f}  AP50 {c['AP50']:.4f}  "
        f"AP75 {c['AP75']:.4f}  AR100 {c['AR100']:.4f}" + (f"  quad AP {report.quad['AP']:.4f}" if report.quad else "")
    )
    print(f"wrote {out / 'report.json'}, {out / 'detections.json'}, {out / 'report.html'}")
    return 0
