"""Throughput of the truebox loaders against bare JPEG decoding and torchvision's CocoDetection.

Same frames, same DataLoader worker count and batch size for every method, one run
(``collate_frames`` stacks images into shared memory and sends targets in one piece):

- ``bare_decode``: ``torchvision.io.decode_jpeg`` over the JPEG bytes held in memory (the floor
  of any loader that hands out decoded frames);
- ``FrameDataset`` (sequential, and shuffled one row group at a time), ``FrameStream``
  (shuffled, buffer 256) and the labels-only mode, over the Parquet shards;
- ``CocoDetection`` wrapped by ``wrap_dataset_for_transforms_v2`` (+ ``PILToTensor``, so it
  hands out the same uint8 CHW tensors) over the COCO export of the same frames, with the
  collate of torchvision's detection references (``tuple(zip(*batch))``) and, for
  reference, with ``collate_frames``.

Without ``--data`` the dataset is written first with the emitter's own writers
(``generator.emit``: frames table, ``ShardWriter``, ``CocoWriter``) from frames tiled out of
the real VCI-DUT background plates, with random vehicles painted in. Each method runs ``--repeats``
times, interleaved; the best pass counts. Prints frames/s and the ratios.

    .venv/bin/python scripts/bench_loaders.py --frames 400 --workers 2
    .venv/bin/python scripts/bench_loaders.py --data DIR --split train
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

PLATES = Path("/work/shared/realdata/vci-dut/backgrounds")


def _tile_frame(plates: list[torch.Tensor], rng: np.random.Generator, height: int, width: int) -> torch.Tensor:
    """A ``(3, H, W)`` frame tiled from 2 x 2 random crops of real plates (real texture, real JPEG cost)."""
    from torchvision.transforms.v2 import functional as TF

    th, tw = height // 2, width // 2
    rows = []
    for _ in range(2):
        tiles = []
        for _ in range(2):
            p = plates[int(rng.integers(len(plates)))]
            scale = max(th / p.shape[1], tw / p.shape[2]) * rng.uniform(1.0, 1.6)
            p = TF.resize(p, [int(np.ceil(p.shape[1] * scale)), int(np.ceil(p.shape[2] * scale))], antialias=True)
            y, x = int(rng.integers(0, p.shape[1] - th + 1)), int(rng.integers(0, p.shape[2] - tw + 1))
            tiles.append(p[:, y : y + th, x : x + tw])
        rows.append(torch.cat(tiles, dim=2))
    return torch.cat(rows, dim=1).contiguous()


def _draw_vehicles(frame: torch.Tensor, labels: SimpleNamespace, rng: np.random.Generator) -> torch.Tensor:
    """Paint every vehicle as a box of one body colour with a darker roof band (so a detector has something to learn)."""
    out = frame.clone()
    for x0, y0, x1, y1 in np.asarray(labels.bbox_xyxy):
        x0, y0, x1, y1 = int(x0), int(y0), int(np.ceil(x1)), int(np.ceil(y1))
        colour = torch.from_numpy(rng.integers(30, 256, 3).astype(np.uint8))[:, None, None]
        out[:, y0:y1, x0:x1] = colour
        roof = slice(y0 + (y1 - y0) // 6, y0 + (y1 - y0) // 2)
        out[:, roof, x0 + (x1 - x0) // 5 : x1 - (x1 - x0) // 5] = colour // 3
    return out


def _labels(rng: np.random.Generator, n: int, width: int, height: int, time_s: float) -> SimpleNamespace:
    """A FrameLabels-like object with ``n`` random, plausible vehicles."""
    from truebox.schemas import frames as F

    w = rng.uniform(40, 240, n)
    h = w * rng.uniform(0.5, 0.9, n)
    x0 = rng.uniform(0, width - w)
    y0 = rng.uniform(height * 0.3, height - h)
    x1, y1 = x0 + w, y0 + h
    quad = np.stack([np.c_[x0, y1], np.c_[x1, y1], np.c_[x1 - 0.1 * w, y1 - 0.3 * h], np.c_[x0 + 0.1 * w, y1 - 0.3 * h]], axis=1)
    top = quad - np.array([0, 1])[None, None] * (0.6 * h)[:, None, None]
    lab = {
        F.OBJ_TRACK_ID: rng.integers(0, 500, n),
        "class_name": rng.choice(["car", "truck", "bus", "van"], n),
        F.OBJ_BBOX_XYXY: np.c_[x0, y0, x1, y1],
        F.OBJ_QUAD_PX: quad,
        F.OBJ_CUBOID_PX: np.concatenate([quad, top], axis=1),
        F.OBJ_TRUNCATION: rng.uniform(0, 0.3, n),
        F.OBJ_VISIBLE_FRACTION: rng.uniform(0.2, 1, n),
        F.OBJ_OCCLUSION_LEVEL: rng.integers(0, 3, n),
        F.OBJ_CENTER_CAM_M: np.c_[rng.normal(0, 5, n), rng.uniform(0.5, 2, n), rng.uniform(8, 60, n)],
        F.OBJ_SIZE_LWH_M: np.c_[rng.uniform(3.5, 12, n), rng.uniform(1.6, 2.6, n), rng.uniform(1.4, 3.5, n)],
        F.OBJ_YAW_CAM_RAD: rng.uniform(-np.pi, np.pi, n),
        F.OBJ_DISTANCE_M: rng.uniform(8, 60, n),
    }
    for name in F.KINEMATIC_COLUMNS:
        lab[name] = rng.normal(0, 3, n)
    return SimpleNamespace(time_s=time_s, **lab)


def write_dataset(out: Path, frames: int, height: int, width: int, seed: int) -> None:
    """Frames shards, COCO file and COCO images, written with the emitter's writers."""
    from torchvision.io import decode_image, encode_jpeg

    from truebox.generator.emit.coco import CocoWriter
    from truebox.generator.emit.shards import Camera, ShardWriter, frames_table, shard_name
    from truebox.schemas import coco as C
    from truebox.schemas import frames as F

    rng = np.random.default_rng(seed)
    plates = [decode_image(str(p))[:3] for p in sorted(PLATES.glob("*.png"))[:6]]
    cam = Camera(
        K=np.array([[1000.0, 0, width / 2], [0, 1000, height / 2], [0, 0, 1]]), distortion=np.zeros(5),
        R=np.eye(3), t=np.zeros(3), image_size=(width, height),
    )  # fmt: skip
    split, per_shard = "train", 200
    n_shards = -(-frames // per_shard)
    coco = CocoWriter(split)
    images_dir = out / C.images_dir(split)
    images_dir.mkdir(parents=True, exist_ok=True)
    for s in range(n_shards):
        idx = list(range(s * per_shard, min(frames, (s + 1) * per_shard)))
        jpeg, labels = [], []
        for i in idx:
            lab = _labels(rng, int(rng.integers(1, 12)), width, height, i / 30.0)
            frame = _draw_vehicles(_tile_frame(plates, rng, height, width), lab, rng)
            jpeg.append(encode_jpeg(frame, quality=90).numpy().tobytes())
            labels.append(lab)
        names = [f"bench_{i:06d}.jpg" for i in idx]
        table = frames_table(
            capture_id="bench", frame=idx, time_s=[i / 30.0 for i in idx], drone_time_s=[i / 30.0 for i in idx],
            jpeg=jpeg, image_names=names, camera=cam, labels=labels,
        )  # fmt: skip
        with ShardWriter(out / "data" / shard_name(split, s, n_shards), F.frames_schema()) as w:
            w.write(table)
        coco.add(table)
        for name, data in zip(names, jpeg):
            (images_dir / name).write_bytes(data)
    (out / "annotations").mkdir(exist_ok=True)
    coco.write(out / C.annotations_path(split))


class BareDecode(Dataset):
    """The JPEG bytes in memory; ``__getitem__`` only decodes."""

    def __init__(self, jpegs: list[torch.Tensor]):
        self.jpegs = jpegs

    def __len__(self) -> int:
        return len(self.jpegs)

    def __getitem__(self, i: int):
        from torchvision.io import decode_jpeg

        return decode_jpeg(self.jpegs[i]), {}


def _zip_collate(batch):
    # the collate of torchvision's detection references
    return tuple(zip(*batch))


def _throughput(make_loader, repeats: int) -> tuple[float, int]:
    best, count = 0.0, 0
    for _ in range(repeats):
        loader = make_loader()
        t0 = time.perf_counter()
        count = 0
        for images, targets in loader:
            count += len(targets)
        best = max(best, count / (time.perf_counter() - t0))
    return best, count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="an existing dataset folder (else one is written to a temp folder)")
    ap.add_argument("--split", default="train")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--size", type=int, nargs=2, default=(1280, 720), metavar=("W", "H"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()

    import torchvision
    from torchvision.datasets import CocoDetection, wrap_dataset_for_transforms_v2
    from torchvision.transforms import v2

    from truebox.loaders import FrameDataset, FrameStream, RowGroupShuffleSampler, collate_frames
    from truebox.schemas import coco as C

    torch.set_num_threads(1)
    tmp = None
    root = args.data
    if root is None:
        tmp = tempfile.TemporaryDirectory(prefix="truebox-bench-")
        root = Path(tmp.name)
        t0 = time.perf_counter()
        write_dataset(root, args.frames, args.size[1], args.size[0], args.seed)
        print(f"wrote {args.frames} frames {args.size[0]}x{args.size[1]} with the emitter in {time.perf_counter() - t0:.1f} s")

    labels_ds = FrameDataset(root, args.split, images=False)
    n = len(labels_ds)
    jpegs = [FrameDataset(root, args.split, decode=False)[i][0].clone() for i in range(n)]
    mb = sum(j.numel() for j in jpegs) / 1e6
    print(f"{n} frames, {mb:.1f} MB of JPEG, {args.workers} workers, batch {args.batch}, torch {torch.__version__}, torchvision {torchvision.__version__}")

    W, B = args.workers, args.batch
    kw = dict(batch_size=B, num_workers=W, persistent_workers=False)
    coco_ds = CocoDetection(root / C.images_dir(args.split), root / C.annotations_path(args.split), transforms=v2.PILToTensor())
    coco_ds = wrap_dataset_for_transforms_v2(coco_ds)
    frames_ds = FrameDataset(root, args.split)
    methods = {
        "bare_decode": lambda: DataLoader(BareDecode(jpegs), collate_fn=collate_frames, **kw),
        "FrameDataset_sequential": lambda: DataLoader(frames_ds, collate_fn=collate_frames, **kw),
        "FrameDataset_rowgroup_shuffle": lambda: DataLoader(frames_ds, sampler=RowGroupShuffleSampler(frames_ds, seed=1), collate_fn=collate_frames, **kw),
        "FrameStream_shuffle": lambda: DataLoader(FrameStream(root, args.split, seed=1, buffer_size=256), collate_fn=collate_frames, **kw),
        "CocoDetection_v2": lambda: DataLoader(coco_ds, collate_fn=_zip_collate, **kw),
        "CocoDetection_v2+collate_frames": lambda: DataLoader(coco_ds, collate_fn=collate_frames, **kw),
        "labels_only": lambda: DataLoader(labels_ds, collate_fn=collate_frames, **kw),
    }
    rates = {k: 0.0 for k in methods}
    for _ in range(args.repeats):  # interleaved, so a burst of load elsewhere hits every method alike
        for name, make in methods.items():
            r, count = _throughput(make, 1)
            if count != n:
                raise RuntimeError(f"{name}: yielded {count} frames, expected {n}")
            rates[name] = max(rates[name], r)
    base, coco = rates["bare_decode"], rates["CocoDetection_v2"]
    print(f"{'method':32s} {'frames/s':>9s} {'x bare':>7s} {'x coco':>7s}")
    for name, r in rates.items():
        print(f"{name:32s} {r:9.1f} {r / base:7.2f} {r / coco:7.2f}")
    print(f"target: >= 0.90 x bare_decode and >= 2.00 x CocoDetection_v2 (FrameStream_shuffle: {rates['FrameStream_shuffle'] / base:.2f}, {rates['FrameStream_shuffle'] / coco:.2f})")
    if args.json:
        args.json.write_text(json.dumps({"frames": n, "workers": W, "batch": B, "frames_per_s": rates}, indent=2))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
