"""The end-to-end demo behind `make demo`: the main job on the embedded default capture.

    .venv/bin/python scripts/demo.py --out out/demo

1. render the synthetic ``mcity`` capture (the paper's experiment, exact truth)
2. ``truebox extract`` -> tracks.parquet + the drone overlay video
3. ``truebox report``  -> Fig. 5/6 analogs, trajectories, GPS comparison, summary
4. ``truebox calibrate`` -> homography, camera pose, Fig. 8 analog; roadside overlay video
5. ``truebox generate`` -> Parquet shards, COCO, manifest; ``truebox validate``
6. ``truebox evaluate`` the committed tiny ONNX detector on the dataset
and prints where each result is, with the extraction's errors against the truth.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from truebox.generator.cli import main as truebox


def _step(title: str) -> float:
    print(f"\n== {title}", flush=True)
    return time.perf_counter()


def _run(argv: list[str]) -> None:
    code = truebox(argv)
    if code:
        sys.exit(f"demo: `truebox {' '.join(argv)}` failed with exit code {code}")


def _accuracy(capture: Path, tracks_path: Path) -> str:
    """Position and yaw errors of the extracted tracks against the truth, matched by nearest centre."""
    truth = pq.read_table(capture / "truth.parquet").to_pydict()
    est = pq.read_table(tracks_path).to_pydict()
    by_frame: dict[int, list[int]] = {}
    for i, f in enumerate(truth["frame"]):
        if truth["visible"][i]:
            by_frame.setdefault(f, []).append(i)
    d_pos, d_yaw, found, total = [], [], 0, sum(len(v) for v in by_frame.values())
    est_by_frame: dict[int, list[int]] = {}
    for j, f in enumerate(est["frame"]):
        est_by_frame.setdefault(f, []).append(j)
    for f, rows in by_frame.items():
        cand = est_by_frame.get(f, [])
        for i in rows:
            if not cand:
                continue
            dist = [np.hypot(est["x_m"][j] - truth["x_m"][i], est["y_m"][j] - truth["y_m"][i]) for j in cand]
            k = int(np.argmin(dist))
            if dist[k] < 1.0:
                found += 1
                d_pos.append(dist[k])
                dy = np.angle(np.exp(1j * (est["yaw_rad"][cand[k]] - truth["yaw_rad"][i])))
                d_yaw.append(dy)
    if not d_pos:
        return "no extracted box matched the truth"
    return (
        f"{found}/{total} visible vehicle-frames found; position RMSE {np.sqrt(np.mean(np.square(d_pos))):.3f} m, "
        f"yaw RMSE {np.degrees(np.sqrt(np.mean(np.square(d_yaw)))):.2f} deg"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/demo"))
    ap.add_argument("--size", default="1280x720", help="drone frame size (the scene keeps its ground extent)")
    ap.add_argument("--start", type=float, default=3.0, help="scenario time the capture starts at (the truck's approach)")
    ap.add_argument("--seconds", type=float, default=7.0, help="capture length: the approach, the slow-down and the left turn")
    ap.add_argument("--fps", type=float, default=30.0, help="drone frame rate")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    out = args.out
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    capture, extract, calib, dataset, evaluation = (out / n for n in ("capture", "extract", "calibration", "dataset", "evaluation"))
    timings = {}

    t = _step("1/6 synthetic mcity capture (truck turning left, standing car, parked vehicles, hover, cloud shadow)")
    synth = ["synth", "mcity", "--out", str(capture), "--seed", str(args.seed), "--size", args.size, "--fps", str(args.fps)]
    synth += ["--start", str(args.start), "--seconds", str(args.seconds)]
    _run(synth)
    spec = capture / "capture.json"
    timings["synth"] = time.perf_counter() - t

    t = _step("2/6 extract: stabilise, detect, fit true oriented boxes, track, kinematics")
    _run(["extract", str(spec), "--out", str(extract), "--overlay", "--no-progress"])
    timings["extract"] = time.perf_counter() - t
    print("accuracy against the truth:", _accuracy(capture, extract / "tracks.parquet"))

    t = _step("3/6 report: kinematics figures, GPS comparison, summary")
    _run(["report", str(extract)])
    timings["report"] = time.perf_counter() - t

    t = _step("4/6 calibrate the roadside camera and draw the labels on its video")
    _run(["calibrate", str(spec), "--out", str(calib), "--overlay", str(extract / "tracks.parquet")])
    timings["calibrate"] = time.perf_counter() - t

    t = _step("5/6 generate the dataset and validate it")
    _run(["generate", str(spec), "--out", str(dataset), "--split-rule", "single:test", "--no-progress"])
    _run(["validate", str(dataset)])
    timings["generate"] = time.perf_counter() - t

    t = _step("6/6 evaluate the committed tiny detector on the dataset")
    from truebox.generator.evaluation import DEFAULT_MODEL

    _run(["evaluate", str(DEFAULT_MODEL), str(dataset), "--split", "test", "--out", str(evaluation), "--no-progress"])
    timings["evaluate"] = time.perf_counter() - t
    coco = json.loads((evaluation / "report.json").read_text())["coco"]

    print("\n== results")
    rows = [
        ("capture (video, plate, truth)", capture),
        ("drone overlay video", extract / "overlay.mp4"),
        ("tracks", extract / "tracks.parquet"),
        ("figures and summary", extract / "report"),
        ("calibration (Fig. 8 analog)", calib),
        ("roadside overlay video", calib / "overlay.mp4"),
        ("dataset (shards, COCO, manifest)", dataset),
        ("evaluation report", evaluation / "report.md"),
    ]
    for label, path in rows:
        print(f"  {label:34s} {path}")
    print(f"  tiny detector on the demo frames: AP {coco['AP']:.3f}, AP50 {coco['AP50']:.3f}")
    print("  stage times: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()))


if __name__ == "__main__":
    main()
