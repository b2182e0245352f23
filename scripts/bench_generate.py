"""Benchmark the dataset writer; prints ratios against baselines measured in the same run.

1. Shard writing vs bare JPEG encoding of the same frames: ``cv2.imencode`` of N
   frames (baseline) against encode + frames table + Parquet shard (the part
   writer), and against the whole ``generate`` job on those frames (parts,
   assembly into shards, COCO images from the same bytes, COCO file, manifest).
   Target: throughput ratio >= 0.9.
2. ``generate`` of K captures with 1 worker against W workers (local backend).
   Target: close to W. Each worker process pays the imports once (numpy, pyarrow
   and the pandas it pulls in, OpenCV), which short jobs do not amortise.

    python scripts/bench_generate.py [--frames 100] [--size 1280x720] [--captures 4] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from truebox.generator.emit import shards as S
from truebox.generator.emit.job import LabelledCapture, LabelledFrame, encode_jpeg, generate, image_name
from truebox.schemas import frames as F
from truebox.schemas import tracks as T

SETTINGS = {"frames": 100, "size": (1280, 720), "objects": 8, "repeats": 3}
_FRAMES: dict[int, list] = {}  # seed -> pre-rendered frames, so the timed job does not pay for drawing them


def scene_frames(seed: int, n: int, size: tuple[int, int]):
    """``n`` (H, W, 3) uint8 frames: a blurred-noise road texture panning, with drawn boxes."""
    import cv2

    rng = np.random.default_rng(seed)
    w, h = size
    tex = rng.integers(0, 255, (h, w + n * 4, 3), dtype=np.uint8)
    tex = cv2.GaussianBlur(tex, (0, 0), 3)
    for k in range(n):
        img = np.ascontiguousarray(tex[:, k * 4 : k * 4 + w])
        for j in range(SETTINGS["objects"]):
            x = int((j * 150 + k * 6) % (w - 120))
            cv2.rectangle(img, (x, 300 + 20 * j), (x + 110, 360 + 20 * j), (30 + 20 * j, 60, 200), -1)
        yield img


def frame_labels(rng: np.random.Generator, t: float, m: int) -> SimpleNamespace:
    d = {k: rng.random(m) for k in F.OBJECT_COLUMNS}
    d.update(
        time_s=t, drone_time_s=t, track_id=np.arange(m), class_name=np.array(["car"] * m, dtype=object),
        bbox_xyxy=rng.random((m, 4)) * 500, quad_px=rng.random((m, 4, 2)) * 500, cuboid_px=rng.random((m, 8, 2)) * 500,
        occlusion_level=np.zeros(m, np.int8), center_cam_m=rng.random((m, 3)), size_lwh_m=rng.random((m, 3)),
    )  # fmt: skip
    return SimpleNamespace(**d)


def camera(size) -> S.Camera:
    K = np.array([[1000.0, 0, size[0] / 2], [0, 1000.0, size[1] / 2], [0, 0, 1]])
    return S.Camera(K, np.zeros(5), np.eye(3), np.array([0.0, 0.0, 10.0]), size)


def bench_labeller(spec, cache_dir, source) -> LabelledCapture:
    """Labeller for ``generate``: the scene above, ``SETTINGS`` frames, random labels."""
    rng = np.random.default_rng(spec.seed or 0)
    n, size, m = SETTINGS["frames"], SETTINGS["size"], SETTINGS["objects"]
    frames = (
        LabelledFrame(index=k, time_s=k / 30, drone_time_s=k / 30, image=img, labels=frame_labels(rng, k / 30, m))
        for k, img in enumerate(_FRAMES.get(spec.seed or 0) or scene_frames(spec.seed or 0, n, size))
    )
    rows = [{T.FRAME: k, T.TIME_S: k / 30, T.TRACK_ID: j, T.CLASS: "car"} for k in range(n) for j in range(m)]
    import pyarrow as pa

    tracks = pa.Table.from_pylist(rows, schema=T.tracks_schema(with_drone_view=False))
    return LabelledCapture(spec.name, camera(size), tracks, (), frames)


def write_specs(folder: Path, k: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "d.mp4").write_bytes(b"")
    out = []
    for i in range(k):
        p = folder / f"bench{i}.json"
        p.write_text('{"name": "bench%d", "seed": %d, "drone": {"video": "d.mp4", "background": "median"}, "ground": {"px_per_m": 10}}' % (i, i))
        out.append(p)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=SETTINGS["frames"])
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--captures", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quality", type=int, default=90)
    args = ap.parse_args()
    SETTINGS["frames"] = args.frames
    SETTINGS["size"] = tuple(int(v) for v in args.size.split("x"))
    labeller = f"{Path(__file__).stem}:bench_labeller"
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # spawn workers import the labeller by name
    import cv2

    cv2.setNumThreads(1)
    n, size = args.frames, SETTINGS["size"]
    frames = list(scene_frames(0, n, size))
    rng = np.random.default_rng(0)
    labels = [frame_labels(rng, k / 30, SETTINGS["objects"]) for k in range(n)]
    cam = camera(size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # warm-up, untimed: one-time imports (pyarrow pulls in pandas on its first array) and codec set-up
        with S.ShardWriter(tmp / "warm.parquet", F.frames_schema()) as w:
            w.write(S.frames_table(
                capture_id="b", frame=[0], time_s=[0.0], drone_time_s=[0.0], jpeg=[encode_jpeg(frames[0], args.quality)],
                image_names=["w.jpg"], camera=cam, labels=labels[:1],
            ))  # fmt: skip
        # 1a / 1b / 1c interleaved, best of SETTINGS["repeats"]: the machine is shared, the minimum is the
        # least disturbed run of each
        specs = write_specs(tmp / "specs", args.captures)
        _FRAMES[0] = frames
        wall = {"encode": [], "shard": [], "job": []}
        cpu = {"encode": [], "shard": [], "job": []}

        def timed(name, fn):
            w0, c0 = time.perf_counter(), time.process_time()
            out = fn()
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
            return out

        def shard_path():
            with S.ShardWriter(tmp / "s.parquet", F.frames_schema()) as w:
                for a in range(0, n, 100):
                    batch = [encode_jpeg(f, args.quality) for f in frames[a : a + 100]]
                    idx = list(range(a, min(n, a + 100)))
                    w.write(S.frames_table(
                        capture_id="b", frame=idx, time_s=[k / 30 for k in idx], drone_time_s=[k / 30 for k in idx],
                        jpeg=batch, image_names=[image_name("b", k) for k in idx], camera=cam, labels=labels[a : a + 100],
                    ))  # fmt: skip

        for rep in range(SETTINGS["repeats"]):
            jpegs = timed("encode", lambda: [encode_jpeg(f, args.quality) for f in frames])
            timed("shard", shard_path)
            timed("job", lambda: generate(specs[:1], tmp / f"one{rep}", labeller=labeller, split_rule="single:train", jpeg_quality=args.quality))
        t_encode, t_shard, t_job1 = (min(wall[k]) for k in ("encode", "shard", "job"))
        c_encode, c_shard, c_job1 = (min(cpu[k]) for k in ("encode", "shard", "job"))
        _FRAMES.clear()
        mb = sum(len(j) for j in jpegs) / 2**20
        print(f"frames: {n} x {size[0]}x{size[1]}, JPEG q{args.quality}, {mb / n * 1024:.0f} KiB/frame")
        print(f"bare JPEG encoding         {n / t_encode:8.1f} frames/s  (baseline; best of {SETTINGS['repeats']}, wall and process CPU time)")
        print(f"encode + frames shard      {n / t_shard:8.1f} frames/s  ratio {t_encode / t_shard:.3f} wall, {c_encode / c_shard:.3f} CPU  (target >= 0.9)")
        print(f"generate, 1 capture        {n / t_job1:8.1f} frames/s  ratio {t_encode / t_job1:.3f} wall, {c_encode / c_job1:.3f} CPU  (the whole job: parts, assembly, COCO images + file)")
        # 2. workers; "cores busy" (CPU s / wall s of the 1-worker run) shows how much of a core this
        # process got: on a shared machine, that share, not the worker count, bounds the speed-up
        import resource

        def cpu_all() -> float:
            me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
            return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

        c0, t0 = cpu_all(), time.perf_counter()
        generate(specs, tmp / "w1", labeller=labeller, split_rule="single:train", jpeg_quality=args.quality, workers=1)
        t_w1, c_w1 = time.perf_counter() - t0, cpu_all() - c0
        t0 = time.perf_counter()
        generate(specs, tmp / "wN", labeller=labeller, split_rule="single:train", jpeg_quality=args.quality, workers=args.workers)
        t_wn = time.perf_counter() - t0
        # the forkserver started by the first pool stays up: a second job shows the speed-up once the
        # one-time start-up (server imports) is paid
        t0 = time.perf_counter()
        generate(specs, tmp / "wN2", labeller=labeller, split_rule="single:train", jpeg_quality=args.quality, workers=args.workers)
        t_wn2 = time.perf_counter() - t0
        same = all(
            (tmp / "w1" / p.relative_to(tmp / "wN")).read_bytes() == p.read_bytes()
            for p in (tmp / "wN").rglob("*") if p.is_file() and ".cache" not in p.parts
        )  # fmt: skip
        print(f"generate {args.captures} captures, 1 worker  {t_w1:7.2f} s  (baseline; {c_w1:.2f} CPU s, i.e. {c_w1 / t_w1:.2f} cores busy)")
        print(f"generate {args.captures} captures, {args.workers} workers {t_wn:7.2f} s  speed-up {t_w1 / t_wn:.2f}x  (ideal {args.workers}x, incl. worker start-up); same bytes: {same}")
        print(f"  again, warm worker server    {t_wn2:7.2f} s  speed-up {t_w1 / t_wn2:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
