"""Benchmark of the extraction front half (decode, stabilise, detect) on synthetic captures.

Prints, in one run:
  * registration RMS (plate px) against the true frame -> plate homography, over a
    grid on the frame's road area, per capture;
  * detection recall over fully visible vehicle-frames and precision over blobs, per
    capture (synthetic scenarios and replay captures of every VCI-DUT clip). A blob
    is false unless it is matched to a vehicle (box IoU >= 0.3) or is (part of) one:
    half of it lies on a vehicle's box or it covers half of what the frame shows of
    one. ``fp_iou`` counts the older, looser rule (no box IoU above 0.05 with any
    vehicle) for comparison;
  * throughput of decode only vs decode + stabilise + detect on the same H.264 file,
    and their ratio.

Captures are rendered with ``truebox.generator.synth.render_capture`` into --work
(kept and reused between runs).

    .venv/bin/python scripts/bench_extract.py --work /tmp/bench --size 3840x2160 --seconds 1
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def _box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 4) x (m, 4) xyxy -> (n, m) IoU."""
    if a.size == 0 or b.size == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def _greedy(iou: np.ndarray, thr: float) -> list[tuple[int, int]]:
    pairs = []
    if iou.size == 0:
        return pairs
    order = np.dstack(np.unravel_index(np.argsort(-iou, axis=None), iou.shape))[0]
    used_a, used_b = set(), set()
    for i, j in order:
        if iou[i, j] < thr:
            break
        if i in used_a or j in used_b:
            continue
        used_a.add(i)
        used_b.add(j)
        pairs.append((int(i), int(j)))
    return pairs


def _coverage_box(valid: np.ndarray) -> np.ndarray:
    """``[u0, v0, u1, v1]`` bounding box of the plate pixels a frame covers."""
    vs, us = np.nonzero(valid)
    if us.size == 0:
        return np.zeros(4)
    return np.array([us.min(), vs.min(), us.max() + 1, vs.max() + 1], float)


def _clip(boxes: np.ndarray, to: np.ndarray) -> np.ndarray:
    out = boxes.copy()
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], to[0], to[2])
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], to[1], to[3])
    return out


def _explained(blob: np.ndarray, truth: np.ndarray, cover: np.ndarray) -> bool:
    """Whether a blob box is (part of) one of the truth vehicles (see evaluate_capture)."""
    if truth.size == 0:
        return False
    b = _clip(blob[None, :], cover)[0]
    t = _clip(truth, cover)
    iw = np.clip(np.minimum(t[:, 2], b[2]) - np.maximum(t[:, 0], b[0]), 0, None)
    ih = np.clip(np.minimum(t[:, 3], b[3]) - np.maximum(t[:, 1], b[1]), 0, None)
    inter = iw * ih
    area_b = max((b[2] - b[0]) * (b[3] - b[1]), 1e-9)
    area_t = np.maximum((t[:, 2] - t[:, 0]) * (t[:, 3] - t[:, 1]), 1e-9)
    return bool(np.any((inter >= 0.5 * area_b) | (inter >= 0.5 * area_t)))


def evaluate_capture(spec_path: Path, iou_thr: float = 0.3, max_frames: int | None = None) -> dict:
    """Registration error and detection recall / precision of one synthetic capture."""
    import pyarrow.parquet as pq

    from truebox.generator.extract.front import iter_detections
    from truebox.generator.geometry import apply_homography
    from truebox.generator.spec import load_spec

    spec = load_spec(spec_path)
    root = spec_path.parent
    frames_t = pq.read_table(root / "truth_frames.parquet").to_pydict()
    H_true = {f: np.asarray(h).reshape(3, 3) for f, h in zip(frames_t["frame"], frames_t["H_plate_from_frame"])}
    truth = pq.read_table(root / "truth.parquet", columns=["frame", "track_id", "corners_px", "visible"]).to_pydict()
    by_frame: dict[int, list[tuple[np.ndarray, bool]]] = {}
    for f, c, vis in zip(truth["frame"], truth["corners_px"], truth["visible"]):
        by_frame.setdefault(int(f), []).append((np.asarray(c).reshape(4, 2), bool(vis)))
    reg_err, n_bad = [], 0
    tp = fn = fp = fp_old = 0
    n_frames = 0
    t0 = time.perf_counter()
    grid = None
    for d in iter_detections(spec, progress=False):
        n_frames += 1
        if grid is None:
            h, w = d.frame.image.shape[:2]
            gu, gv = np.meshgrid(np.linspace(0.05 * w, 0.95 * w, 24), np.linspace(0.05 * h, 0.95 * h, 14))
            grid = np.stack([gu.ravel(), gv.ravel()], 1)
        if not d.registration.ok:
            n_bad += 1
            continue
        Ht = H_true[d.frame.index]
        e = apply_homography(d.registration.H_plate_from_frame, grid) - apply_homography(Ht, grid)
        reg_err.append(float(np.sqrt(np.mean(np.sum(e**2, axis=1)))))
        vehicles = by_frame.get(d.frame.index, [])
        boxes_t = np.array([[c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()] for c, _ in vehicles]).reshape(-1, 4)
        vis = np.array([v for _, v in vehicles], bool)
        # fully visible also means inside the part of the plate this frame covers
        if vehicles:
            vm = d.valid_mask
            for k, (c, _) in enumerate(vehicles):
                iu = np.clip(np.round(c[:, 0]).astype(int), 0, vm.shape[1] - 1)
                iv = np.clip(np.round(c[:, 1]).astype(int), 0, vm.shape[0] - 1)
                vis[k] &= bool(vm[iv, iu].all())
        pairs = _greedy(_box_iou(boxes_t, d.blobs.boxes_xyxy), iou_thr)
        matched_t = {i for i, _ in pairs}
        matched_b = {j for _, j in pairs}
        tp += sum(1 for i in matched_t if vis[i])
        fn += int(vis.sum()) - sum(1 for i in matched_t if vis[i])
        # A blob is a false one unless it is matched or it is (part of) a vehicle: at
        # least half of the blob lies on a vehicle's box, or it covers at least half of
        # what the frame shows of one (a truncated vehicle with its shadow). Boxes are
        # clipped to the frame's coverage first. A detached shadow or an edge piece of
        # lighting counts as false, however near a vehicle it is.
        cover = _coverage_box(d.valid_mask) if len(d.blobs) else None
        iou_any = _box_iou(d.blobs.boxes_xyxy, boxes_t)
        for j in range(len(d.blobs)):
            if j in matched_b:
                continue
            if not _explained(d.blobs.boxes_xyxy[j], boxes_t, cover):
                fp += 1
            if not (iou_any[j] > 0.05).any():
                fp_old += 1
        if max_frames and n_frames >= max_frames:
            break
    wall = time.perf_counter() - t0
    n_blobs = tp + fp
    return {
        "frames": n_frames,
        "unregistered": n_bad,
        "reg_rms_px": float(np.sqrt(np.mean(np.square(reg_err)))) if reg_err else float("nan"),
        "reg_worst_px": float(np.max(reg_err)) if reg_err else float("nan"),
        "recall": tp / max(1, tp + fn),
        "precision": (n_blobs - fp) / max(1, n_blobs),
        "tp": tp,
        "fn": fn,
        "fp": fp,
        "fp_iou005": fp_old,
        "fps": n_frames / wall,
    }


def _decode_fps(video: Path, fps: float | None, max_frames: int, planes: bool) -> float:
    from truebox.generator.extract.frames import FrameSource

    t0 = time.perf_counter()
    n = 0
    for _ in FrameSource(video, fps=fps, planes=planes):
        n += 1
        if n >= max_frames:
            break
    return n / (time.perf_counter() - t0)


def _front_fps(spec, max_frames: int) -> float:
    from truebox.generator.extract.front import iter_detections

    stream = iter_detections(spec, progress=False)
    first = next(stream)  # set-up (plate features, first full registration) is not throughput
    del first
    t0 = time.perf_counter()
    n = 0
    for _ in stream:
        n += 1
        if n >= max_frames - 1:
            break
    stream.close()
    return n / (time.perf_counter() - t0)


def throughput(spec_path: Path, max_frames: int, repeats: int = 1) -> list[tuple[float, float, float]]:
    """Frames per second of decode only, of decode to BGR and of decode + stabilise + detect, same file, same run.

    Decode only is the decoder's own planes with no colour conversion (what the
    front half reads), the strictest baseline; decoding to BGR is printed beside it.
    Both use the decoder's default threads. Each round times the front half between
    two decode-only runs and takes their mean as its baseline, so that a load from
    other processes that rises or falls during the round weighs on both sides alike;
    ``repeats`` rounds are taken.
    """
    from truebox.generator.spec import load_spec

    spec = load_spec(spec_path)
    rounds = []
    for _ in range(max(1, repeats)):
        dec_bgr = _decode_fps(spec.drone.video, spec.fps, max_frames, planes=False)
        before = _decode_fps(spec.drone.video, spec.fps, max_frames, planes=True)
        full = _front_fps(spec, max_frames)
        after = _decode_fps(spec.drone.video, spec.fps, max_frames, planes=True)
        rounds.append(((before + after) / 2.0, dec_bgr, full))
    return rounds


def stage_cpu(spec_path: Path, max_frames: int) -> dict[str, float]:
    """CPU milliseconds a frame (all threads of the process) of each front-half stage, frames decoded beforehand.

    Stages as the stream runs them (OpenCV single-threaded): ``decode`` (planes, the
    decoder's default threads, opening the file included), ``stabilise`` and
    ``warp+detect`` (the detector warps the frame onto its grid, whole or the boxes of
    its tile path); the first frame's set-up is left out of the last two.
    ``tile_frames`` is the share of frames the tile path took (the others were
    warped whole: lighting estimates, busy frames, close calls).
    """
    import resource

    import cv2

    from truebox.generator.extract import front
    from truebox.generator.extract.frames import FrameSource
    from truebox.generator.spec import load_spec

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    spec = load_spec(spec_path)
    c0 = cpu()
    frames = []
    for f in FrameSource(spec.drone.video, fps=spec.fps, planes=True):
        frames.append(f)
        if len(frames) >= max_frames:
            break
    out = {"decode": (cpu() - c0) / len(frames), "stabilise": 0.0, "warp+detect": 0.0}
    background = front.BackgroundModel.from_plate(front.load_plate(spec.drone.background))
    stab = front.Stabilizer(background.image, roi=spec.drone.roi)
    det = front.MotionDetector(background, spec.ground.ground_map(), spec.vehicles.classes, roi=spec.drone.roi)
    grow = int(np.ceil(0.5 / det.plate_m_per_px))
    moving = None
    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    whole = 0
    full = front._WorkWarp.full

    def counted(self):
        nonlocal whole
        whole += 1
        return full(self)

    front._WorkWarp.full = counted
    try:
        for i, f in enumerate(frames):
            a = cpu()
            reg = stab.estimate(f, moving)
            b = cpu()
            blobs = det.detect(front._WorkWarp(f, reg, det), f.index, f.time_s)
            c = cpu()
            moving = front._moving_mask(blobs, det, grow)
            if i:
                out["stabilise"] += b - a
                out["warp+detect"] += c - b
    finally:
        cv2.setNumThreads(old)
        front._WorkWarp.full = full
    n = max(1, len(frames) - 1)
    res = {k: 1e3 * (v if k == "decode" else v / n) for k, v in out.items()}
    res["tile_frames"] = 1.0 - whole / float(len(frames))
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True, help="folder for rendered captures (reused)")
    ap.add_argument("--size", default="3840x2160", help="synthetic frame size WxH")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--fps", type=float, default=None, help="drone fps of the synthetic captures (default: preset)")
    ap.add_argument("--scenarios", default="mcity,random")
    ap.add_argument("--replay", default="all", help="'all', 'none' or comma-separated VCI-DUT clips")
    ap.add_argument("--replay-seconds", type=float, default=2.0)
    ap.add_argument("--speed-frames", type=int, default=120)
    ap.add_argument("--speed-repeats", type=int, default=3, help="rounds of decode-only / front-half timing, taken in turn")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from truebox.generator.synth import render_capture, realdata_root

    size = tuple(int(x) for x in args.size.lower().split("x"))
    args.work.mkdir(parents=True, exist_ok=True)
    runs: list[tuple[str, Path]] = []
    for name in [s for s in args.scenarios.split(",") if s]:
        out = args.work / f"{name}-{size[0]}x{size[1]}-{args.seconds:g}s-seed{args.seed}"
        spec = out / "capture.json"
        if not spec.exists():
            print(f"rendering {name} {size[0]}x{size[1]} {args.seconds:g} s ...", file=sys.stderr, flush=True)
            spec = render_capture(name, out, seed=args.seed, size=size, seconds=args.seconds, fps=args.fps, roadside=False, gps=False)
        runs.append((name, spec))
    if args.replay != "none":
        root = realdata_root()
        clips = sorted(p.name.split("_background")[0] for p in (root / "backgrounds").glob("*_background_GSOC.png"))
        if args.replay != "all":
            clips = [c for c in clips if c in args.replay.split(",")]
        for clip in clips:
            out = args.work / f"replay-{clip}-{args.replay_seconds:g}s-seed{args.seed}"
            spec = out / "capture.json"
            if not spec.exists():
                print(f"rendering replay:{clip} {args.replay_seconds:g} s ...", file=sys.stderr, flush=True)
                spec = render_capture(f"replay:{clip}", out, seed=args.seed, seconds=args.replay_seconds, roadside=False, gps=False)
            runs.append((f"replay:{clip}", spec))

    print(f"{'capture':34s} {'frames':>6s} {'unreg':>5s} {'reg_rms_px':>10s} {'reg_worst':>9s} {'recall':>8s} {'precision':>9s} {'tp':>6s} {'fn':>5s} {'fp':>5s} {'fp_iou':>6s} {'fps':>6s}")
    all_tp = all_fn = all_fp = 0
    for name, spec in runs:
        r = evaluate_capture(Path(spec))
        all_tp, all_fn, all_fp = all_tp + r["tp"], all_fn + r["fn"], all_fp + r["fp"]
        print(
            f"{name:34s} {r['frames']:6d} {r['unregistered']:5d} {r['reg_rms_px']:10.4f} {r['reg_worst_px']:9.4f} "
            f"{r['recall']:8.4f} {r['precision']:9.4f} {r['tp']:6d} {r['fn']:5d} {r['fp']:5d} {r['fp_iou005']:6d} {r['fps']:6.1f}",
            flush=True,
        )
    print(f"{'ALL':34s} {'':6s} {'':5s} {'':10s} {'':9s} {all_tp / max(1, all_tp + all_fn):8.4f} {all_tp / max(1, all_tp + all_fp):9.4f}")
    print("targets: reg_rms_px <= 0.1, recall >= 0.995, precision >= 0.995")
    if runs:
        name, spec = runs[0]
        cpu = stage_cpu(Path(spec), min(args.speed_frames, 40))
        tiles = cpu.pop("tile_frames")
        print(f"CPU ms a frame on {name}: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()) + f" (tile path on {100 * tiles:.0f} % of frames)")
        rounds = throughput(Path(spec), args.speed_frames, args.speed_repeats)
        for dec, dec_bgr, full in rounds:
            print(
                f"throughput on {name} ({size[0]}x{size[1]} H.264): decode only {dec:.1f} fps (to BGR {dec_bgr:.1f} fps), "
                f"decode+stabilise+detect {full:.1f} fps, ratio {full / dec:.3f} ({full / dec_bgr:.3f} of the BGR decode)"
            )
        ratios = sorted(full / dec for dec, _, full in rounds)
        best = max(r[2] for r in rounds) / max(r[0] for r in rounds)
        print(f"ratio over {len(rounds)} rounds: median {float(np.median(ratios)):.3f}, best front half / best decode {best:.3f} (target >= 0.9)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
