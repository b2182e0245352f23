"""Benchmark of synthetic capture rendering.

Baseline, measured in the same run: encoding the capture's own static plate
with the same H.264 settings (the floor any renderer that writes this video
pays). Printed: CPU seconds per drone frame for the full capture (render +
encode + truth + roadside) and for the baseline, and their ratio.

    .venv/bin/python scripts/bench_synth.py                 # 960x540, 3 s, with roadside
    .venv/bin/python scripts/bench_synth.py --size 3840x2160 --seconds 0.5 --no-roadside
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="mcity")
    ap.add_argument("--size", default="960x540")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--preset", default="medium")
    ap.add_argument("--roadside", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV/x264 threads (1: CPU time is the cost on one core)")
    args = ap.parse_args()
    from truebox.generator.synth import render_capture
    from truebox.generator.synth.video import VideoSink

    w, h = (int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up: imports and first-use costs are not the renderer's
        render_capture(args.scenario, Path(tmp) / "warm", seconds=0.1, size=(128, 72), fps=10.0, roadside=args.roadside, preset="ultrafast", threads=1)
        out = Path(tmp) / "cap"
        c0, t0 = time.process_time(), time.perf_counter()
        render_capture(args.scenario, out, seed=args.seed, seconds=args.seconds, size=(w, h), fps=args.fps,
                       roadside=args.roadside, preset=args.preset, threads=args.threads)  # fmt: skip
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        n = int(round(args.seconds * args.fps))
        plate = cv2.imread(str(out / "background.png"))
        c1 = time.process_time()
        with VideoSink(Path(tmp) / "baseline.mp4", (plate.shape[1], plate.shape[0]), args.fps, preset=args.preset, threads=args.threads) as sink:
            for i in range(n):
                sink.write(plate, i)
        base = time.process_time() - c1
    print(f"scenario {args.scenario} {w}x{h} {args.seconds:g} s at {args.fps:g} fps ({n} frames), roadside={args.roadside}, x264 {args.preset}, threads={args.threads}")
    print(f"full capture:   {cpu:7.2f} s CPU, {wall:7.2f} s wall, {1000 * cpu / n:8.1f} ms CPU per drone frame, {n / cpu:6.2f} frames per CPU-second")
    print(f"baseline encode:{base:7.2f} s CPU, {1000 * base / n:8.1f} ms CPU per frame (static plate, same encoder)")
    print(f"ratio full / baseline: {cpu / base:.2f}x; CPU time / capture length: {cpu / args.seconds:.2f}x")


if __name__ == "__main__":
    main()
