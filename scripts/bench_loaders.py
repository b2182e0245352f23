"""Throughput of the truebox loaders against bare JPEG decoding and torchvision's CocoDetection.

Same frames, same DataLoader worker count and batch size for every method, one run.
Each method runs ``--repeats`` times, interleaved (so a burst of load elsewhere on the
machine hits every method alike); frames/s is the median pass, and the ratios are the
medians of the per-pass ratios against the baseline of the same pass. CPU ms/frame
(main process + workers, from ``getrusage``) is printed beside it: it is far less
sensitive to other load than wall time.

Full resolution:

- ``bare_decode``: ``torchvision.io.decode_jpeg`` over the JPEG bytes held in memory,
  batched by ``collate_frames`` (the floor of any loader that hands out decoded, batched frames);
- ``FrameDataset`` (sequential; shuffled one row group at a time, and the same with one
  stream of row groups per worker), ``FrameStream`` (shuffled, buffer 256) over the Parquet
  shards, ``collate_frames``;
- ``CocoDetection`` wrapped by ``wrap_dataset_for_transforms_v2`` (+ ``PILToTensor``, so it
  hands out the same uint8 CHW tensors) over the COCO export of the same frames, with the
  collate of torchvision's detection references (``tuple(zip(*batch))``) and with ``collate_frames``.

Reduced resolution (``--downscale`` s, output ``H/s x W/s``): ``FrameStream(downscale=s)``
(libjpeg's scaled IDCT, labels scaled) against ``CocoDetection_v2`` + ``v2.Resize`` to the
same size (on the PIL image before ``PILToTensor``, and on the tensor after: the faster
is the baseline), and ``FrameStream`` at full resolution + the same ``v2.Resize``.

Labels only: ``FrameDataset(images=False)`` against CocoDetection's annotation path
(``_load_image`` opens the file for its size only, no pixels decoded; the v2 wrapper builds
``boxes``/``labels``).

``--profile`` first prints where the time goes per frame (CPU time in one process, one thread):
Parquet read, row-group conversion, target building, decode, collate and the IPC of a
batch between a worker and the main process (worker side: pickling, moving storages to
shared memory; main side: unpickling, mapping, freeing), for ours and CocoDetection,
and the decode share of each.

Without ``--data`` the dataset is written first with the emitter's own writers
(``generator.emit``: frames table, ``ShardWriter``, ``CocoWriter``) from frames tiled out of
the real VCI-DUT background plates, with random vehicles painted in.

    .venv/bin/python scripts/bench_loaders.py --frames 400 --workers 2 --profile
    .venv/bin/python scripts/bench_loaders.py --data DIR --split train
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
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
    """The JPEG bytes in memory; ``__getitem__`` only decodes (and applies ``transforms`` to the image)."""

    def __init__(self, jpegs: list[torch.Tensor], transforms=None):
        self.jpegs = jpegs
        self.transforms = transforms

    def __len__(self) -> int:
        return len(self.jpegs)

    def __getitem__(self, i: int):
        from torchvision.io import decode_jpeg

        image = decode_jpeg(self.jpegs[i])
        return (self.transforms(image) if self.transforms is not None else image), {}


class CocoAnnotations(Dataset):
    """CocoDetection + v2 wrapper with no pixels: each image is opened for its size only
    (``PIL.Image.open`` reads the header), the wrapper builds ``boxes``/``labels``, the image is dropped
    (a PIL image sent to the main process would be decoded to pickle it)."""

    def __init__(self, root: Path, split: str):
        import os

        from PIL import Image
        from torchvision.datasets import CocoDetection, wrap_dataset_for_transforms_v2

        from truebox.schemas import coco as C

        class HeaderOnly(CocoDetection):
            def _load_image(self, id: int):
                return Image.open(os.path.join(self.root, self.coco.loadImgs(id)[0]["file_name"]))

        self.wrapped = wrap_dataset_for_transforms_v2(HeaderOnly(root / C.images_dir(split), root / C.annotations_path(split)))

    def __len__(self) -> int:
        return len(self.wrapped)

    def __getitem__(self, i: int):
        image, target = self.wrapped[i]
        image.close()
        return None, target


def _zip_collate(batch):
    # the collate of torchvision's detection references
    return tuple(zip(*batch))


def _cpu_s() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _one_pass(make_loader) -> tuple[float, float, int]:
    """(frames/s, CPU ms/frame over the main process and the workers, frames) of one epoch."""
    loader = make_loader()
    c0, t0 = _cpu_s(), time.perf_counter()
    count = 0
    it = iter(loader)
    for _, targets in it:
        count += len(targets)
    del it  # joins the workers, so their CPU time is counted
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    return count / wall, cpu / max(count, 1) * 1e3, count


def run_table(title: str, methods: dict, baselines: dict[str, str], n: int, repeats: int) -> dict:
    """Interleaved passes of every method; prints median frames/s, CPU ms/frame and the median per-pass ratios."""
    rates = {k: [] for k in methods}
    cpu = {k: [] for k in methods}
    for _ in range(repeats):
        for name, make in methods.items():
            r, c, count = _one_pass(make)
            if count != n:
                raise RuntimeError(f"{name}: yielded {count} frames, expected {n}")
            rates[name].append(r)
            cpu[name].append(c)
    print(f"\n== {title}")
    cols = list(baselines.values())
    print(f"{'method':44s} {'frames/s':>9s} {'best':>7s} {'CPU ms/fr':>9s} " + " ".join(f"{'x ' + b:>14s}" for b in baselines))
    out = {}
    for name in methods:
        ratios = {b: statistics.median(x / y for x, y in zip(rates[name], rates[b])) for b in cols}
        cpu_ratios = {b: statistics.median(y / x for x, y in zip(cpu[name], cpu[b])) for b in cols}
        med = statistics.median(rates[name])
        print(
            f"{name:44s} {med:9.1f} {max(rates[name]):7.1f} {statistics.median(cpu[name]):9.2f} "
            + " ".join(f"{ratios[b]:7.2f} ({cpu_ratios[b]:4.2f})" for b in cols)
        )
        out[name] = {"frames_per_s": rates[name], "cpu_ms_per_frame": cpu[name], "ratios": ratios, "cpu_ratios": cpu_ratios}
    names = ", x ".join(f"{k} = {v}" for k, v in baselines.items())
    print(f"   x {names}: median per-pass throughput ratio (in brackets: CPU-time ratio, baseline / method)")
    return out


def _ms_per(fn, items, reps: int = 1) -> float:
    """CPU ms of this process per item (best of ``reps``): far steadier than wall time on a shared machine."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.process_time()
        for x in items:
            fn(x)
        best = min(best, time.process_time() - t0)
    return best / len(items) * 1e3


def _ipc_ms(make_batch, count: int, frames_per_batch: int) -> tuple[float, float]:
    """(worker-side, main-side) CPU ms/frame of sending batches through a multiprocessing queue, as DataLoader does.

    A forked child builds batch ``k`` with ``make_batch(k)`` (untimed: a batch made before the
    fork would pay copy-on-write faults in the child that a worker never pays), then puts it on a
    ``SimpleQueue`` when asked (its put pickles: storages not yet in shared memory are moved
    there), timing its put; the parent times its get (unpickling, receiving the shared-memory
    file descriptors, mapping) and freeing the batch. CPU time, so waiting is not counted.
    """
    import multiprocessing as mp

    import torch.multiprocessing  # noqa: F401  (registers the tensor reductions on the ForkingPickler)

    ctx = mp.get_context("fork")
    ready, go, q, times = ctx.SimpleQueue(), ctx.SimpleQueue(), ctx.SimpleQueue(), ctx.SimpleQueue()

    def child():
        spent = []
        for k in range(count):
            b = make_batch(k)
            ready.put(k)
            go.get()
            t0 = time.process_time()
            q.put(b)
            spent.append(time.process_time() - t0)
            del b
        go.get()  # stay alive until the parent has taken the last batch's file descriptors
        times.put(spent)

    proc = ctx.Process(target=child)
    proc.start()
    round_trip = []
    for _ in range(count):
        ready.get()
        t0 = time.process_time()
        go.put(None)
        b = q.get()
        del b
        round_trip.append(time.process_time() - t0)
    go.put(None)
    spent = times.get()
    proc.join()
    worker = sum(spent) / count / frames_per_batch * 1e3
    main = sum(round_trip) / count / frames_per_batch * 1e3
    return worker, main


def _shared(batch):
    images, targets = batch
    images.share_memory_()
    return images, targets


def profile(root: Path, split: str, batch: int) -> dict:
    """Per-frame cost of each stage of our loader and of CocoDetection_v2, in one process."""
    from torchvision.datasets import CocoDetection, wrap_dataset_for_transforms_v2
    from torchvision.io import decode_jpeg
    from torchvision.transforms import v2

    from truebox.loaders import FrameDataset, collate_frames
    from truebox.loaders.frames import FrameBlock
    from truebox.schemas import coco as C

    ds = FrameDataset(root, split)
    n = len(ds)
    G = ds.index.num_row_groups
    ms = {}
    ms["parquet read (row group, per frame)"] = _ms_per(lambda g: ds.reader.read(g, ds.columns), range(G)) * G / n
    tables = [ds.reader.read(g, ds.columns) for g in range(G)]
    ms["row group -> numpy block (per frame)"] = _ms_per(lambda g: FrameBlock.from_table(tables[g], "x", None, ds.image_dir), range(G)) * G / n
    blocks = [FrameBlock.from_table(tables[g], "x", None, ds.image_dir) for g in range(G)]
    rows = [(b, r) for b in blocks for r in range(b.num_rows)]
    # once: a row asked for again takes the slower path that rebuilds it from the block arrays
    ms["target building"] = _ms_per(lambda br: br[0].target(br[1]), rows)
    ms["decode (decode_jpeg)"] = _ms_per(lambda br: br[0].image(br[1]), rows, 2)
    samples = [(b.image(r), b.target(r)) for b, r in rows]
    chunks = [samples[i : i + batch] for i in range(0, n - batch + 1, batch)]
    ms["collate_frames (stack + TargetList)"] = _ms_per(collate_frames, chunks, 2) / batch
    # in a worker, collate_frames stacks the images straight into shared memory
    ms["IPC worker side"], ms["IPC main side"] = _ipc_ms(
        lambda k: _shared(collate_frames([(b.image(r), b.target(r)) for b, r in rows[k * batch : (k + 1) * batch]])), len(chunks), batch
    )
    enc = [b.encoded(r).clone() for b, r in rows]
    t_list = _ms_per(lambda k: decode_jpeg(enc[k : k + batch]), range(0, n - batch + 1, batch), 2) / batch
    ours = ms

    bare_ds = BareDecode(enc)
    bm = {"decode (decode_jpeg)": _ms_per(bare_ds.__getitem__, range(n), 2)}
    bare_chunks = [[bare_ds[i] for i in range(k, k + batch)] for k in range(0, n - batch + 1, batch)]
    bm["collate_frames (stack)"] = _ms_per(collate_frames, bare_chunks, 2) / batch
    bm["IPC worker side"], bm["IPC main side"] = _ipc_ms(lambda k: _shared(collate_frames(bare_chunks[k])), len(bare_chunks), batch)

    coco = CocoDetection(root / C.images_dir(split), root / C.annotations_path(split))
    wrapped = wrap_dataset_for_transforms_v2(coco)
    to_tensor = v2.PILToTensor()
    ids = list(range(n))
    cm = {}
    cm["annotations (pycocotools loadAnns)"] = _ms_per(lambda i: coco._load_target(coco.ids[i]), ids, 3)
    cm["open + decode (PIL, convert RGB)"] = _ms_per(lambda i: coco._load_image(coco.ids[i]), ids, 2)
    images = [coco._load_image(coco.ids[i]) for i in ids[: min(n, 64)]]
    cm["PILToTensor"] = _ms_per(to_tensor, images, 2)
    tgts = [coco._load_target(coco.ids[i]) for i in ids]
    cm["v2 wrapper (boxes, labels)"] = _ms_per(lambda i: wrapped._wrapper(i, (images[i % len(images)], tgts[i])), ids, 3)
    csamples = [(to_tensor(images[i % len(images)]), wrapped._wrapper(i, (images[i % len(images)], tgts[i]))[1]) for i in ids]
    cchunks = [csamples[i : i + batch] for i in range(0, n - batch + 1, batch)]
    cm["collate (tuple(zip(*batch)))"] = _ms_per(_zip_collate, cchunks, 3) / batch
    def coco_batch(k):
        picked = [(i, images[i % len(images)]) for i in range(k * batch, (k + 1) * batch)]
        return _zip_collate([(to_tensor(im), wrapped._wrapper(i, (im, tgts[i]))[1]) for i, im in picked])

    cm["IPC worker side"], cm["IPC main side"] = _ipc_ms(coco_batch, len(cchunks), batch)

    print(f"\n== where the time goes, CPU ms per frame (IPC: two processes), one process, one thread ({n} frames, batch {batch})")
    for title, table, decode_keys in (
        ("bare_decode (bytes in memory)", bm, ("decode (decode_jpeg)",)),
        ("truebox FrameDataset", ours, ("decode (decode_jpeg)",)),
        ("CocoDetection_v2", cm, ("open + decode (PIL, convert RGB)", "PILToTensor")),
    ):
        total = sum(table.values())
        print(f"-- {title}")
        for k, v in table.items():
            print(f"   {k:42s} {v:7.3f}  {100 * v / total:5.1f} %")
        share = sum(table[k] for k in decode_keys) / total
        print(f"   {'total':42s} {total:7.3f}   decode share {100 * share:.1f} %")
    print(f"   (decode_jpeg on a list of {batch}: {t_list:.3f} ms/frame vs {ours['decode (decode_jpeg)']:.3f} one at a time: no gain on CPU)")
    print(f"   ours - bare: {sum(ours.values()) - sum(bm.values()):.3f} ms/frame; coco / ours: {sum(cm.values()) / sum(ours.values()):.2f}")
    return {"bare_ms": bm, "ours_ms": ours, "coco_ms": cm, "decode_jpeg_list_ms": t_list}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="an existing dataset folder (else one is written to a temp folder)")
    ap.add_argument("--split", default="train")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--size", type=int, nargs=2, default=(1280, 720), metavar=("W", "H"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--downscale", type=int, default=2, help="the reduced-resolution comparison's scale (1: skip it)")
    ap.add_argument("--profile", action="store_true", help="print the per-stage breakdown first")
    ap.add_argument("--tables", default="full,reduced,labels", help="which comparisons to run (comma-separated: full, reduced, labels)")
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
    encoded = FrameDataset(root, args.split, decode=False)
    jpegs = [encoded[i][0] for i in range(n)]
    height, width = labels_ds[0][1]["boxes"].canvas_size
    mb = sum(j.numel() for j in jpegs) / 1e6
    W, B = args.workers, args.batch
    print(
        f"{n} frames {width}x{height}, {mb:.1f} MB of JPEG, {W} DataLoader workers, batch {B}, "
        f"{args.repeats} interleaved passes, torch {torch.__version__}, torchvision {torchvision.__version__}"
    )
    print(
        f"every method: the same {n} JPEGs (in the Parquet shards, and as the COCO export's files), "
        f"DataLoader(batch_size={B}, num_workers={W}, pin_memory=False, persistent_workers=False), "
        "1 torch thread per process, a pass = one epoch including worker start-up"
    )
    figures: dict = {"frames": n, "workers": W, "batch": B, "size": [width, height]}
    if args.profile:
        figures["profile"] = profile(root, args.split, B)

    kw = dict(batch_size=B, num_workers=W, persistent_workers=False)

    def coco(transforms):
        ds = CocoDetection(root / C.images_dir(args.split), root / C.annotations_path(args.split), transforms=transforms)
        return wrap_dataset_for_transforms_v2(ds)

    tables = set(args.tables.split(","))
    unknown = tables - {"full", "reduced", "labels"}
    if unknown:
        raise SystemExit(f"--tables: unknown {sorted(unknown)} (expected full, reduced, labels)")
    coco_full = coco(v2.PILToTensor())
    frames_ds = FrameDataset(root, args.split)
    full = {
        "bare_decode": lambda: DataLoader(BareDecode(jpegs), collate_fn=collate_frames, **kw),
        "FrameDataset_sequential": lambda: DataLoader(frames_ds, collate_fn=collate_frames, **kw),
        "FrameDataset_rowgroup_shuffle": lambda: DataLoader(frames_ds, sampler=RowGroupShuffleSampler(frames_ds, seed=1), collate_fn=collate_frames, **kw),
        "FrameDataset_rowgroup_shuffle_per_worker": lambda: DataLoader(
            frames_ds, sampler=RowGroupShuffleSampler(frames_ds, seed=1, num_workers=W, batch_size=B), collate_fn=collate_frames, **kw
        ),
        "FrameStream_shuffle": lambda: DataLoader(FrameStream(root, args.split, seed=1, buffer_size=256), collate_fn=collate_frames, **kw),
        "CocoDetection_v2": lambda: DataLoader(coco_full, collate_fn=_zip_collate, **kw),
        "CocoDetection_v2+collate_frames": lambda: DataLoader(coco_full, collate_fn=collate_frames, **kw),
    }
    if "full" in tables:
        figures["full"] = run_table(
            f"full resolution {width}x{height}, uint8 CHW images + targets, {W} workers, batch {B}",
            full, {"bare": "bare_decode", "coco": "CocoDetection_v2"}, n, args.repeats,
        )  # fmt: skip
        ours = figures["full"]["FrameStream_shuffle"]
        print(
            f"target: >= 0.90 x bare_decode and >= 2.00 x CocoDetection_v2; FrameStream_shuffle: "
            f"{ours['ratios']['bare_decode']:.2f} x bare, {ours['ratios']['CocoDetection_v2']:.2f} x coco "
            f"(CPU time: {ours['cpu_ratios']['bare_decode']:.2f} x bare, {ours['cpu_ratios']['CocoDetection_v2']:.2f} x coco)"
        )

    s = args.downscale
    if s != 1 and "reduced" in tables:
        size = (-(-height // s), -(-width // s))
        resize = v2.Resize(size, antialias=True)
        coco_pil = coco(v2.Compose([resize, v2.PILToTensor()]))
        coco_tensor = coco(v2.Compose([v2.PILToTensor(), resize]))
        reduced = {
            f"FrameStream_shuffle(downscale={s})": lambda: DataLoader(FrameStream(root, args.split, seed=1, downscale=s), collate_fn=collate_frames, **kw),
            "FrameStream_shuffle + v2.Resize": lambda: DataLoader(FrameStream(root, args.split, seed=1, transforms=resize), collate_fn=collate_frames, **kw),
            "bare_decode + v2.Resize": lambda: DataLoader(BareDecode(jpegs, resize), collate_fn=collate_frames, **kw),
            "CocoDetection_v2 + v2.Resize on PIL": lambda: DataLoader(coco_pil, collate_fn=_zip_collate, **kw),
            "CocoDetection_v2 + v2.Resize on tensor": lambda: DataLoader(coco_tensor, collate_fn=_zip_collate, **kw),
        }
        res = run_table(
            f"reduced resolution: {size[1]}x{size[0]} (1/{s}) uint8 images + targets scaled to them, {W} workers, batch {B}",
            reduced, {"pil": "CocoDetection_v2 + v2.Resize on PIL", "tensor": "CocoDetection_v2 + v2.Resize on tensor"}, n, args.repeats,
        )  # fmt: skip
        figures["reduced"] = res
        r = res[f"FrameStream_shuffle(downscale={s})"]["ratios"]
        print(f"FrameStream(downscale={s}) vs the faster CocoDetection_v2 + v2.Resize: {min(r.values()):.2f} x")

    labels = {} if "labels" not in tables else {
        "labels_only (FrameDataset images=False)": lambda: DataLoader(labels_ds, collate_fn=collate_frames, **kw),
        "CocoDetection_v2 annotations (no decode)": lambda: DataLoader(CocoAnnotations(root, args.split), collate_fn=_zip_collate, **kw),
    }
    if labels:
        figures["labels"] = run_table(
            f"labels only: ours = every target field, coco = image_id/boxes/labels; {W} workers, batch {B}",
            labels, {"coco": "CocoDetection_v2 annotations (no decode)"}, n, args.repeats,
        )  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
