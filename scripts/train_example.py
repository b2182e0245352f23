"""A short, real training loop on truebox shards: torchvision's Faster R-CNN (MobileNetV3, 320) on CPU.

Shows the loader in use: ``FrameStream`` sharded over DataLoader workers (and DDP
ranks, when torch.distributed is initialised), seeded shuffling with ``set_epoch``,
transforms v2 that move boxes, quads and cuboids with the image, ``SanitizeObjects``
and ``collate_frames``. Prints the losses; they fall over a few dozen iterations.

    .venv/bin/python scripts/train_example.py --data DIR --iters 20
    .venv/bin/python scripts/train_example.py --demo-frames 64   # writes a small dataset first
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader


def _write_demo(folder: Path, frames: int, seed: int) -> None:
    spec = importlib.util.spec_from_file_location("bench_loaders", Path(__file__).with_name("bench_loaders.py"))
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.write_dataset(folder, frames, 360, 640, seed)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="dataset folder written by `truebox generate`")
    ap.add_argument("--demo-frames", type=int, default=0, help="without --data: write this many demo frames first")
    ap.add_argument("--split", default="train")
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--lr", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.data is None and args.demo_frames <= 0:
        ap.error("give --data DIR or --demo-frames N")

    import torchvision
    from torchvision.transforms import v2

    from truebox.loaders import FrameStream, ObjectFilter, RandomHorizontalFlip, SanitizeObjects, collate_frames
    from truebox.schemas import coco as C

    torch.manual_seed(args.seed)
    tmp = None
    root = args.data
    if root is None:
        tmp = tempfile.TemporaryDirectory(prefix="truebox-train-")
        root = Path(tmp.name)
        _write_demo(root, args.demo_frames, args.seed)

    transforms = v2.Compose([
        RandomHorizontalFlip(p=0.5),
        v2.Resize(320, max_size=640),  # what the model would do anyway, done in the workers
        SanitizeObjects(min_size=2.0),
        v2.ToDtype(torch.float32, scale=True),
    ])  # fmt: skip
    data = FrameStream(
        root, args.split, transforms=transforms, seed=args.seed, buffer_size=64,
        object_filter=ObjectFilter(min_visible_fraction=0.1, min_box_px=4.0),
    )  # fmt: skip
    loader = DataLoader(data, batch_size=args.batch, num_workers=args.workers, collate_fn=collate_frames, persistent_workers=args.workers > 0)
    num_classes = max(c["id"] for c in C.CATEGORIES) + 1  # + background
    model = torchvision.models.detection.fasterrcnn_mobilenet_v3_large_320_fpn(
        weights=None, weights_backbone=None, num_classes=num_classes
    )
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=args.lr, momentum=0.9, weight_decay=1e-4)
    print(f"{len(data)} frames in {root}, {args.workers} workers, batch {args.batch}, {num_classes} classes")

    losses, it, epoch, t0 = [], 0, 0, time.perf_counter()
    while it < args.iters:
        data.set_epoch(epoch)
        for images, targets in loader:
            images = list(images)
            model_targets = [{"boxes": t["boxes"].as_subclass(torch.Tensor), "labels": t["labels"]} for t in targets]
            parts = model(images, model_targets)
            loss = sum(parts.values())
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss))
            it += 1
            if it % 5 == 0 or it == 1:
                detail = " ".join(f"{k.replace('loss_', '')}={float(v):.3f}" for k, v in parts.items())
                print(f"iter {it:4d} epoch {epoch} loss {float(loss):.3f} ({detail}) {time.perf_counter() - t0:.0f}s", flush=True)
            if it >= args.iters:
                break
        epoch += 1
    k = max(1, min(5, len(losses) // 4))
    first, last = sum(losses[:k]) / k, sum(losses[-k:]) / k
    print(f"mean loss of the first {k} iterations {first:.3f}, of the last {k} {last:.3f} ({last / first:.2f}x)")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
