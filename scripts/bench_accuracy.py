"""Accuracy and speed of `truebox extract` against synthetic truth, with the paper's full search as a baseline.

Renders captures with ``truebox.generator.synth`` (cached under --cache), runs
``run_extract`` on each, matches the extracted rows to ``truth.parquet`` frame by
frame and prints, side by side:

- recall / precision over fully visible vehicle-frames, id switches, yaw flips;
- RMSE of the centre C (m) and of yaw (deg), length / width error (m);
- standing vehicles: std of position (m) and yaw (rad);
- the angle between the cast-shadow direction extract found (``extract.json``) and
  the renderer's sun (NaN where no two tracks' shadows agreed): the shadow cut relies on it;
- speed: extract throughput / decode-only throughput of the same file (same run),
  and where the time goes: the CPU cores each kept busy and CPU ms per frame (all
  threads), and the fitter's own time per frame;
  fitter time per vehicle-frame vs the paper's search (rotated template NCC,
  ``cv2.matchTemplate(TM_CCOEFF_NORMED)``, 360 degrees in 1 degree steps inside the
  detection box, template cut at the true pose: the baseline's best case), on a
  sample of vehicle-frames, with both methods' errors on that sample. The ratio is
  printed three times: in wall time (the fitter's inside the run, where it waits for a
  core and for the interpreter lock while decoding and detection run beside it on the
  same cores; the search's in a pass of its own), in CPU time (each one's own thread:
  both run on one thread, OpenCV's masked matchTemplate and the fitter's small-window
  calls alike), and in wall time alone: the fitter's calls of the first
  ``--replay-frames`` frames (their inputs kept during the run) made again on a new
  fitter with nothing else running, as the search is timed (each call's inputs are let
  go after it, as in the run, so the replay reuses memory rather than touching new);
  the replay must give the run's boxes, and says so. The kept inputs stay in memory
  during the run (each frame's decoded image, valid mask and blobs).

Usage:
    python scripts/bench_accuracy.py [--scenarios mcity random replay] [--size 1920 1080]
        [--seconds 4] [--fps 30] [--baseline-samples 40] [--replay-frames 90] [--cache /tmp/truebox-bench]
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
from scipy.optimize import linear_sum_assignment

from truebox.generator.extract import front
from truebox.generator.extract.fit import OrientedBoxFitter
from truebox.generator.extract.frames import FrameSource
from truebox.generator.extract.pipeline import run_extract
from truebox.generator.spec import load_spec


def render(scenario: str, cache: Path, size, seconds: float, fps: float, seed: int) -> Path:
    from truebox.generator.synth import render_capture

    name = scenario.replace(":", "_")
    out = cache / f"{name}-{size[0]}x{size[1]}-{seconds:g}s-{fps:g}fps-s{seed}"
    spec = out / "capture.json"
    if spec.is_file():
        return spec
    kw = dict(seed=seed, seconds=seconds, fps=fps, roadside=False, gps=False, preset="veryfast")
    if not scenario.startswith("replay"):
        kw["size"] = tuple(size)
    if scenario == "mcity":
        kw["start_s"] = 4.0
    return render_capture(scenario, out, **kw)


def decode_fps(video: Path) -> tuple[float, float]:
    """Decode-only frames per second of ``video``, and the CPU cores the decoder kept busy meanwhile."""
    t0, c0 = time.perf_counter(), time.process_time()
    n = sum(1 for _ in FrameSource(video))
    wall = time.perf_counter() - t0
    return n / wall, (time.process_time() - c0) / wall


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def shadow_error_deg(extract_info: dict, truth_path: Path) -> float:
    """Angle between the shadow direction extract found and the renderer's (NaN where either is missing)."""
    raw = (pq.read_schema(truth_path).metadata or {}).get(b"truebox.synth.shadow_offset_per_m")
    found = (extract_info.get("shadow") or {}).get("azimuth_deg")
    if raw is None or found is None:
        return float("nan")
    e, n = json.loads(raw)
    return float(abs(np.degrees(_wrap(np.deg2rad(found) - np.arctan2(n, e)))))


def match(est, tru, gate_m: float = 1.5):
    """Per frame Hungarian matching of estimated to true centres; returns (truth row, est row) index pairs."""
    pairs = []
    e_by = {f: g for f, g in est.groupby("frame").groups.items()}
    for f, t_idx in tru.groupby("frame").groups.items():
        e_idx = e_by.get(f)
        if e_idx is None or len(e_idx) == 0:
            continue
        tp = tru.loc[t_idx, ["x_m", "y_m"]].to_numpy()
        ep = est.loc[e_idx, ["x_m", "y_m"]].to_numpy()
        d = np.linalg.norm(tp[:, None] - ep[None], axis=2)
        r, c = linear_sum_assignment(d)
        for i, j in zip(r, c):
            if d[i, j] <= gate_m:
                pairs.append((t_idx[i], e_idx[j]))
    return pairs


def score(est, tru) -> dict:
    vis = tru[tru["visible"]]
    est_vis = est[est["visible"]]
    pairs = match(est, tru)
    pt = np.array([p[0] for p in pairs], dtype=int)
    pe = np.array([p[1] for p in pairs], dtype=int)
    visible_pairs = [(a, b) for a, b in pairs if tru.at[a, "visible"]]
    recall = len(visible_pairs) / max(len(vis), 1)
    matched_est = {b for _, b in pairs}
    precision = sum(1 for b in est_vis.index if b in matched_est) / max(len(est_vis), 1)
    # id switches: changes of the matched estimated id along each true track
    switches = 0
    if len(pairs):
        m = tru.loc[pt, ["track_id", "frame"]].assign(eid=est.loc[pe, "track_id"].to_numpy()).sort_values(["track_id", "frame"])
        for _, g in m.groupby("track_id"):
            switches += int((g["eid"].to_numpy()[1:] != g["eid"].to_numpy()[:-1]).sum())
    vt = np.array([a for a, _ in visible_pairs], dtype=int)
    ve = np.array([b for _, b in visible_pairs], dtype=int)
    if vt.size:
        dxy = est.loc[ve, ["x_m", "y_m"]].to_numpy() - tru.loc[vt, ["x_m", "y_m"]].to_numpy()
        dyaw = _wrap(est.loc[ve, "yaw_rad"].to_numpy() - tru.loc[vt, "yaw_rad"].to_numpy())
        flips = int((np.abs(dyaw) > np.pi / 2).sum())
        ok = np.abs(dyaw) <= np.pi / 2
        pos_rmse = float(np.sqrt(np.mean((dxy**2).sum(1))))
        yaw_rmse = float(np.rad2deg(np.sqrt(np.mean(dyaw[ok] ** 2)))) if ok.any() else float("nan")
        dl = est.loc[ve, "length_m"].to_numpy() - tru.loc[vt, "length_m"].to_numpy()
        dw = est.loc[ve, "width_m"].to_numpy() - tru.loc[vt, "width_m"].to_numpy()
        tid = tru.loc[vt, "track_id"].to_numpy()
        len_err = max(float(np.abs(np.median(dl[tid == k]))) for k in np.unique(tid))
        wid_err = max(float(np.abs(np.median(dw[tid == k]))) for k in np.unique(tid))
    else:
        flips, pos_rmse, yaw_rmse, len_err, wid_err = 0, float("nan"), float("nan"), float("nan"), float("nan")
    # standing: truth speed below 0.02 m/s for at least 1 s
    stand_pos, stand_yaw = [], []
    for k, g in tru.iloc[vt].groupby("track_id") if vt.size else []:
        still = g[g["speed_mps"].abs() < 0.02]
        if len(still) < 10:
            continue
        rows = [b for a, b in visible_pairs if a in set(still.index)]
        if len(rows) < 10:
            continue
        e = est.loc[rows]
        stand_pos.append(float(np.hypot(e["x_m"].std(), e["y_m"].std())))
        stand_yaw.append(float(np.std(np.unwrap(e["yaw_rad"].to_numpy()))))
    return {
        "recall": recall, "precision": precision, "id_switches": switches, "yaw_flips": flips,
        "pos_rmse_m": pos_rmse, "yaw_rmse_deg": yaw_rmse, "length_err_m": len_err, "width_err_m": wid_err,
        "standing_pos_std_m": max(stand_pos) if stand_pos else float("nan"),
        "standing_yaw_std_rad": max(stand_yaw) if stand_yaw else float("nan"),
        "visible_vehicle_frames": int(len(vis)),
    }  # fmt: skip


# -- the paper's search, as the baseline ------------------------------------------


def _rotated(template: np.ndarray, deg: float) -> tuple[np.ndarray, np.ndarray]:
    h, w = template.shape
    d = int(np.ceil(np.hypot(h, w))) | 1
    M = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), deg, 1.0)
    M[:, 2] += [(d - w) / 2, (d - h) / 2]
    rot = cv2.warpAffine(template.astype(np.float32), M, (d, d), flags=cv2.INTER_LINEAR, borderValue=0)
    mask = cv2.warpAffine(np.ones(template.shape, np.float32), M, (d, d), flags=cv2.INTER_NEAREST, borderValue=0)
    return rot, mask


def paper_search(gray: np.ndarray, box_xyxy, template: np.ndarray, step_deg: float = 1.0):
    """Full 360 degree search of the rotated template inside the detection box; returns (centre px, plate angle)."""
    best = (-2.0, None, None)
    u0, v0, u1, v1 = (int(x) for x in box_xyxy)
    for k in range(int(round(360 / step_deg))):
        deg = k * step_deg
        rot, mask = _rotated(template, deg)
        d = rot.shape[0]
        pad = d // 2 + 2
        x0, y0 = max(u0 - pad, 0), max(v0 - pad, 0)
        x1, y1 = min(u1 + pad, gray.shape[1]), min(v1 + pad, gray.shape[0])
        region = gray[y0:y1, x0:x1].astype(np.float32)
        if region.shape[0] < d or region.shape[1] < d:
            continue
        res = cv2.matchTemplate(region, rot, cv2.TM_CCOEFF_NORMED, mask=mask)
        res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        _, mx, _, loc = cv2.minMaxLoc(res)
        if mx > best[0]:
            best = (mx, np.array([x0 + loc[0] + (d - 1) / 2, y0 + loc[1] + (d - 1) / 2]), -np.deg2rad(deg))
    return best[1], best[2]


def baseline(spec, tru, n_samples: int, rng: np.random.Generator) -> dict:
    """The paper's search on sampled fully visible vehicle-frames, against truth (plate pixels -> ground)."""
    gm = spec.ground.ground_map()
    vis = tru[tru["visible"]]
    if vis.empty:
        return {}
    ids = vis["track_id"].unique()
    templates, first_frame = {}, {}
    for k in ids:
        first_frame[k] = int(vis[vis["track_id"] == k]["frame"].min())
    sample = vis.sample(n=min(n_samples, len(vis)), random_state=int(rng.integers(1 << 31)))
    wanted = set(sample["frame"]) | set(first_frame.values())
    errs_pos, errs_yaw, secs, cpu, n = [], [], 0.0, 0.0, 0
    for det in front.iter_detections(spec, progress=False):
        f = int(det.frame.index)
        if f not in wanted or not det.registration.ok:
            continue
        gray = cv2.cvtColor(det.plate_image, cv2.COLOR_BGR2GRAY)
        rows = tru[(tru["frame"] == f) & tru["visible"]]
        for _, r in rows.iterrows():
            k = r["track_id"]
            if f == first_frame[k] and k not in templates:
                L = r["length_m"] / float(gm.metres_per_pixel(np.array([[r["center_u_px"], r["center_v_px"]]]))[0])
                W = r["width_m"] / float(gm.metres_per_pixel(np.array([[r["center_u_px"], r["center_v_px"]]]))[0])
                c = np.array([r["center_u_px"], r["center_v_px"]])
                corners = np.array(r["corners_px"]).reshape(4, 2)
                fwd = (corners[0] + corners[1]) / 2 - (corners[2] + corners[3]) / 2
                a = np.arctan2(fwd[1], fwd[0])
                w, h = int(np.ceil(L)) | 1, int(np.ceil(W)) | 1
                R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
                A = np.hstack([R, (c - R @ [(w - 1) / 2, (h - 1) / 2])[:, None]])
                templates[k] = cv2.warpAffine(gray, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        for _, r in sample[sample["frame"] == f].iterrows():
            k = r["track_id"]
            if k not in templates or not len(det.blobs):
                continue
            c_true = np.array([r["center_u_px"], r["center_v_px"]])
            bi = int(np.argmin(np.linalg.norm(det.blobs.centroid_px - c_true, axis=1)))
            t0, c0 = time.perf_counter(), time.thread_time()
            c, a = paper_search(gray, det.blobs.boxes_xyxy[bi], templates[k])
            secs += time.perf_counter() - t0
            cpu += time.thread_time() - c0
            n += 1
            if c is None:
                continue
            g = gm.to_ground(c[None])[0]
            ahead = gm.to_ground((c + [np.cos(a), np.sin(a)])[None])[0]
            yaw = np.arctan2(*(ahead - g)[::-1])
            errs_pos.append(np.hypot(*(g - [r["x_m"], r["y_m"]])))
            errs_yaw.append(np.rad2deg(abs(_wrap(yaw - r["yaw_rad"]))))
    if not n:
        return {}
    ep, ey = np.array(errs_pos), np.array(errs_yaw)
    return {
        "samples": n,
        "seconds_per_vehicle_frame": secs / n,
        "cpu_seconds_per_vehicle_frame": cpu / n,
        "pos_rmse_m": float(np.sqrt(np.mean(ep**2))),
        "yaw_rmse_deg": float(np.sqrt(np.mean(np.minimum(ey, 180 - ey) ** 2))),
        "yaw_flips": int((ey > 90).sum()),
    }


class _TimedFitter(OrientedBoxFitter):
    """The fitter, timing every call (wall time, and the CPU time of its thread) and counting the boxes it returns.

    The wall time includes waiting for a core (and for Python's interpreter lock)
    while the decoding, registration and detection threads run beside the fitter;
    the thread's CPU time is the fitter's own work. The calls of the first
    ``record`` frames are kept (the frame's lazy plate image as it stood at the
    call) so that :func:`replay_alone` can time the same work with nothing else
    running, as the paper's search is timed.
    """

    seconds = 0.0
    cpu_seconds = 0.0
    boxes = 0
    record = 0
    kept = 0  # fit calls kept so far
    calls: list = []
    init: tuple = ((), {})
    recorded = [0.0, 0.0, 0]  # wall s, CPU s, boxes of the recorded fit calls, in the run

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _TimedFitter.init = (args, kwargs)

    def fit(self, *args, **kwargs):
        keep = _TimedFitter.kept < _TimedFitter.record
        if keep:
            # a lazy plate image caches what it resampled: keep it as the run's call found it
            image = args[0] if isinstance(args[0], np.ndarray) else copy.copy(args[0])
            call = ["fit", (image,) + tuple(args[1:]), dict(kwargs), None]
        t0, c0 = time.perf_counter(), time.thread_time()
        out = super().fit(*args, **kwargs)
        dt, dc = time.perf_counter() - t0, time.thread_time() - c0
        _TimedFitter.seconds += dt
        _TimedFitter.cpu_seconds += dc
        _TimedFitter.boxes += len(out)
        if keep:
            call[3] = out.center_px.copy()
            _TimedFitter.calls.append(call)
            _TimedFitter.kept += 1
            r = _TimedFitter.recorded
            r[0], r[1], r[2] = r[0] + dt, r[1] + dc, r[2] + len(out)
        return out

    def rotate_template(self, track_id: int) -> None:
        if _TimedFitter.kept < _TimedFitter.record:  # a kept fit call follows
            _TimedFitter.calls.append(["rotate_template", (track_id,), {}, None])
        super().rotate_template(track_id)

    @classmethod
    def reset(cls, record: int) -> None:
        cls.seconds, cls.cpu_seconds, cls.boxes = 0.0, 0.0, 0
        cls.record, cls.kept, cls.calls, cls.recorded = record, 0, [], [0.0, 0.0, 0]


def replay_alone() -> dict:
    """The recorded fit calls again, on a new fitter with nothing else running: wall seconds per box.

    The same inputs in the same order give the same boxes (checked: ``same_boxes``).
    """
    calls, (args, kwargs) = _TimedFitter.calls, _TimedFitter.init
    if not calls:
        return {}
    n_fit = _TimedFitter.kept
    fitter = OrientedBoxFitter(*args, **kwargs)
    secs, cpu, boxes, same = 0.0, 0.0, 0, True
    for i, (name, a, kw, centres) in enumerate(calls):
        if name != "fit":
            getattr(fitter, name)(*a, **kw)
            continue
        t0, c0 = time.perf_counter(), time.thread_time()
        out = fitter.fit(*a, **kw)
        secs += time.perf_counter() - t0
        cpu += time.thread_time() - c0
        boxes += len(out)
        same = same and out.center_px.shape == centres.shape and bool(np.allclose(out.center_px, centres, atol=1e-6))
        calls[i] = None  # let the frame and what the call resampled go, as the run does (memory reused, not new)
    run_wall, run_cpu, run_boxes = _TimedFitter.recorded
    _TimedFitter.calls = []
    n = max(boxes, 1)
    return {"frames": n_fit, "s_per_box": secs / n, "cpu_s_per_box": cpu / n,
            "run_s_per_box": run_wall / max(run_boxes, 1), "run_cpu_s_per_box": run_cpu / max(run_boxes, 1), "same_boxes": same}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["mcity", "random", "replay"])
    ap.add_argument("--size", nargs=2, type=int, default=[1920, 1080])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seed", type=int, nargs="+", default=[5], help="one capture per scenario and seed; with several, a summary over all follows")
    ap.add_argument("--baseline-samples", type=int, default=30)
    ap.add_argument("--replay-frames", type=int, default=90, help="frames whose fitter calls are timed again alone (0: none)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/truebox-bench"))
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    import truebox.generator.extract.pipeline as pipeline

    pipeline.OrientedBoxFitter = _TimedFitter  # time the fitter inside the real run
    rng = np.random.default_rng(args.seed[0])
    results = {}
    for sc, seed in [(sc, seed) for seed in args.seed for sc in args.scenarios]:
        spec_path = render(sc, args.cache, args.size, args.seconds, args.fps, seed)
        spec = load_spec(spec_path)
        dec, dec_cores = decode_fps(spec.drone.video)
        _TimedFitter.reset(args.replay_frames)
        out = spec_path.parent / "extract"
        t0, c0 = time.perf_counter(), time.process_time()
        tracks = run_extract(spec, out, progress=False)
        secs = time.perf_counter() - t0
        cpu = time.process_time() - c0
        info = json.loads((out / "extract.json").read_text())
        n_frames = info["counts"]["frames"]
        est = pq.read_table(tracks).to_pandas()
        tru = pq.read_table(spec.truth).to_pandas()
        res = score(est, tru)
        res["shadow_dir_err_deg"] = shadow_error_deg(info, spec.truth)
        res["extract_fps"] = n_frames / secs
        res["decode_fps"] = dec
        res["extract_over_decode"] = res["extract_fps"] / dec
        res["decode_cores"] = dec_cores
        res["extract_cores"] = cpu / secs
        res["decode_cpu_ms_per_frame"] = 1e3 * dec_cores / dec
        res["extract_cpu_ms_per_frame"] = 1e3 * cpu / max(n_frames, 1)
        res["fitter_ms_per_frame"] = 1e3 * _TimedFitter.seconds / max(n_frames, 1)
        res["fitter_s_per_box"] = _TimedFitter.seconds / max(_TimedFitter.boxes, 1)
        res["fitter_cpu_s_per_box"] = _TimedFitter.cpu_seconds / max(_TimedFitter.boxes, 1)
        res["alone"] = replay_alone()
        res["baseline"] = baseline(spec, tru, args.baseline_samples, rng)
        if res["baseline"] and res["alone"]:
            res["fitter_alone_speedup_vs_paper"] = res["baseline"]["seconds_per_vehicle_frame"] / max(res["alone"]["s_per_box"], 1e-12)
        if res["baseline"]:
            res["fitter_speedup_vs_paper"] = res["baseline"]["seconds_per_vehicle_frame"] / max(res["fitter_s_per_box"], 1e-12)
            res["fitter_cpu_speedup_vs_paper"] = res["baseline"]["cpu_seconds_per_vehicle_frame"] / max(res["fitter_cpu_s_per_box"], 1e-12)
        results[f"{sc}-s{seed}" if len(args.seed) > 1 else sc] = res
        print_result(sc, spec_path, res)
    if len(results) > 1:
        print_summary(results)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def print_result(sc: str, spec_path: Path, r: dict) -> None:
    b = r.get("baseline") or {}
    print(f"\n== {sc}  ({spec_path.parent.name}, {r['visible_vehicle_frames']} visible vehicle-frames)")
    print(f"{'':28s}{'truebox':>12s}{'paper search':>14s}{'target':>10s}   (paper search: template cut at the true box, its best case)")

    def row(name, ours, theirs="", target=""):
        fmt = lambda v: f"{v:12.4f}" if isinstance(v, float) else f"{v!s:>12s}"  # noqa: E731
        print(f"{name:28s}{fmt(ours)}{(fmt(theirs) if theirs != '' else ''):>14s}{target:>10s}")

    row("recall", r["recall"], target=">=0.995")
    row("precision", r["precision"], target=">=0.995")
    row("id switches", r["id_switches"], target="0")
    row("yaw flips", r["yaw_flips"], b.get("yaw_flips", ""), "0")
    row("position RMSE (m)", r["pos_rmse_m"], b.get("pos_rmse_m", ""), "<=0.04")
    row("yaw RMSE (deg)", r["yaw_rmse_deg"], b.get("yaw_rmse_deg", ""), "<=0.3")
    row("length error (m)", r["length_err_m"], target="<=0.1")
    row("width error (m)", r["width_err_m"], target="<=0.1")
    row("standing pos std (m)", r["standing_pos_std_m"], target="<=0.01")
    row("standing yaw std (rad)", r["standing_yaw_std_rad"], target="<=0.001")
    # the sun the shadow cut relies on (nan: no two tracks' shadows agreed)
    row("shadow direction err (deg)", r["shadow_dir_err_deg"])
    row("extract fps", r["extract_fps"])
    row("decode-only fps", r["decode_fps"])
    row("extract / decode", r["extract_over_decode"], target=">=0.8")
    # where the time goes: CPU cores in use and CPU per frame (all threads), decode-only and the whole extract
    row("decode-only cores busy", r["decode_cores"])
    row("extract cores busy", r["extract_cores"])
    row("decode-only CPU ms / frame", r["decode_cpu_ms_per_frame"])
    row("extract CPU ms / frame", r["extract_cpu_ms_per_frame"])
    row("fitter ms / frame (wall)", r["fitter_ms_per_frame"])
    row("fitter ms / vehicle-frame", 1e3 * r["fitter_s_per_box"], 1e3 * b["seconds_per_vehicle_frame"] if b else "")
    row("fitter CPU ms / veh-frame", 1e3 * r["fitter_cpu_s_per_box"], 1e3 * b["cpu_seconds_per_vehicle_frame"] if b else "")
    if "fitter_speedup_vs_paper" in r:
        # wall: the fitter inside the run, waiting for a core beside the decoding and detection threads,
        # against the paper's search timed in a pass of its own; CPU: each one's own work (one thread each)
        row("fitter speed-up vs paper", r["fitter_speedup_vs_paper"], target=">=50")
        row("  the same in CPU time", r["fitter_cpu_speedup_vs_paper"], target=">=50")
    a = r.get("alone") or {}
    if a:
        # the first frames' fitter calls replayed with nothing else running, timed in wall time like the paper's search
        row("fitter alone ms / veh-frame", 1e3 * a["s_per_box"], 1e3 * b["seconds_per_vehicle_frame"] if b else "")
        row(f"  in the run, same {a['frames']} frames", 1e3 * a["run_s_per_box"])
        row("  alone: same boxes as the run", "yes" if a["same_boxes"] else "NO")
    if "fitter_alone_speedup_vs_paper" in r:
        row("fitter alone speed-up", r["fitter_alone_speedup_vs_paper"], target=">=50")


def print_summary(results: dict) -> None:
    """One line per capture and the mean / worst over all of them."""
    keys = [("recall", "recall", min), ("precision", "precision", min), ("pos_rmse_m", "C RMSE m", max),
            ("yaw_rmse_deg", "yaw RMSE deg", max), ("length_err_m", "length err m", max), ("width_err_m", "width err m", max),
            ("id_switches", "id sw", max), ("yaw_flips", "flips", max), ("shadow_dir_err_deg", "shadow deg", np.nanmax),
            ("fitter_speedup_vs_paper", "x paper", np.nanmin), ("fitter_cpu_speedup_vs_paper", "x paper CPU", np.nanmin),
            ("fitter_alone_speedup_vs_paper", "x paper alone", np.nanmin)]  # fmt: skip
    nan = float("nan")
    print(f"\n== summary over {len(results)} captures")
    print(f"{'capture':16s}" + "".join(f"{name:>14s}" for _, name, _ in keys))
    for cap, r in results.items():
        print(f"{cap:16s}" + "".join(f"{r.get(k, nan):14.3f}" if isinstance(r.get(k, nan), float) else f"{r[k]:14d}" for k, _, _ in keys))
    for label, agg in (("mean", np.nanmean), ("worst", None)):
        vals = []
        for k, _, worst in keys:
            col = np.array([float(r.get(k, nan)) for r in results.values()])
            vals.append(agg(col) if agg is not None else worst(col))
        print(f"{label:16s}" + "".join(f"{v:14.3f}" for v in vals))


if __name__ == "__main__":
    raise SystemExit(main())
