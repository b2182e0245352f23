"""Kinematics and GPS comparison against synthetic truth, every smoother side by side.

Default input: the exact synthetic truth pose (``generator.synth`` scenes
``mcity`` and ``random``, sampled as the capture would be, with dropped frames)
plus extraction-like noise (seeded), NOT extracted tracks. ``--from-extract``
renders small captures and runs ``generator.extract.pipeline.run_extract`` on
them instead (slow on CPU). ``--captures`` scores every smoother on the tracks
extracted from capture folders (as ``bench_accuracy.py`` renders them), then the
RTS smoother per scenario with the truth's own speed noise, and the targets on the
mcity and random captures (a replay capture's truth speed keeps the recorded
trajectory's noise).

Ratios are against the paper's 21-frame centred moving average, measured in
the same run. Targets: speed RMSE <= 0.05 m/s, yaw-rate RMSE <= 0.01 rad/s,
lateral velocity at R RMSE <= 0.05 m/s; standing vehicle speed std <= 0.03 m/s,
yaw-rate std <= 0.003 rad/s; GPS offset within one sample, drift and noise
within 10 %.

    .venv/bin/python scripts/bench_kinematics.py [--seeds 2] [--from-extract] [--captures DIR ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa

from truebox.generator.gps import compare_gps, simulate_gps_log
from truebox.generator.gps.io import GpsTrack
from truebox.generator.kinematics import add_kinematics
from truebox.generator.spec import KinematicsSpec
from truebox.schemas import tracks as T

SMOOTHERS = {
    "moving_average 21 fr (paper)": KinematicsSpec(smoother="moving_average", window=21),
    "causal_moving_average 21 fr": KinematicsSpec(smoother="causal_moving_average", window=21),
    "savgol 0.5 s p2": KinematicsSpec(smoother="savgol", window_s=0.5, polyorder=2),
    "savgol 1.0 s p2": KinematicsSpec(smoother="savgol", window_s=1.0, polyorder=2),
    "rts": KinematicsSpec(smoother="rts"),
}
BASELINE = "moving_average 21 fr (paper)"


def truth_tables(scenario: str, seed: int, dropped: float) -> tuple[pa.Table, dict[str, float], object]:
    """Exact truth rows of a synthetic scene, as the capture samples them (no rendering)."""
    from truebox.generator.synth.scenarios import build_scene, scenario_config
    from truebox.generator.synth.truth import truth_table, vehicle_rows

    rng = np.random.default_rng(seed)
    cfg = scenario_config(scenario)
    scene = build_scene(cfg, rng)
    n = int(round(cfg.seconds * cfg.fps))
    t = np.arange(n) / cfg.fps
    keep = rng.random(n) >= dropped
    keep[0] = keep[-1] = True
    frames, t = np.flatnonzero(keep), t[keep]
    refs = dict(cfg.reference_points)
    parts = [
        r for v in scene.vehicles
        if (r := vehicle_rows(v, frames, t, scene.H_plate_from_ground, cfg.size, refs, cfg.standstill_speed_mps)) is not None
    ]  # fmt: skip
    return truth_table(parts, list(refs)), refs, scene


def noisy(table: pa.Table, rng: np.random.Generator, pos_sigma: float, yaw_sigma: float) -> pa.Table:
    n = table.num_rows
    cols = {
        T.FRAME: table[T.FRAME], T.TIME_S: table[T.TIME_S], T.TRACK_ID: table[T.TRACK_ID], T.CLASS: table[T.CLASS],
        T.X_M: table[T.X_M].to_numpy() + rng.normal(0, pos_sigma, n),
        T.Y_M: table[T.Y_M].to_numpy() + rng.normal(0, pos_sigma, n),
        T.YAW_RAD: table[T.YAW_RAD].to_numpy() + rng.normal(0, yaw_sigma, n),
    }  # fmt: skip
    return pa.table(cols)


def _rows_by_key(table: pa.Table) -> dict[tuple[int, int], int]:
    ids, fr = table[T.TRACK_ID].to_numpy(), table[T.FRAME].to_numpy()
    return {(int(a), int(b)): i for i, (a, b) in enumerate(zip(ids, fr))}


def errors(est: pa.Table, truth: pa.Table, margin_s: float) -> dict[str, np.ndarray]:
    """Per-row errors of the estimate against the truth, matched on (track_id, frame).

    Rows within ``margin_s`` of a track's ends and rows where the truth is
    at standstill (heading) are left out; the all-rows figures come from
    ``margin_s = 0``.
    """
    key = _rows_by_key(truth)
    ids, fr = est[T.TRACK_ID].to_numpy(), est[T.FRAME].to_numpy()
    idx = np.array([key.get((int(a), int(b)), -1) for a, b in zip(ids, fr)])
    ok = idx >= 0
    t = est[T.TIME_S].to_numpy()
    interior = np.zeros(t.size, bool)
    for tid in np.unique(ids):
        sel = ids == tid
        lo, hi = t[sel].min(), t[sel].max()
        interior[sel] = (t[sel] >= lo + margin_s) & (t[sel] <= hi - margin_s)
    ok &= interior
    e, tr = est.filter(pa.array(ok)), truth.take(pa.array(idx[ok]))

    def col(tab, name):
        return tab[name].to_numpy(zero_copy_only=False).astype(float)

    out = {
        "speed": col(e, T.SPEED_MPS) - col(tr, T.SPEED_MPS),
        "yaw_rate": col(e, T.YAW_RATE_RADPS) - col(tr, T.YAW_RATE_RADPS),
        "a_lon": col(e, T.A_LON_MPS2) - col(tr, T.A_LON_MPS2),
    }
    if "R_v_lat_mps" in e.column_names:
        out["v_lat_R"] = col(e, "R_v_lat_mps") - col(tr, "R_v_lat_mps")
    front = next((p for p in ("T", "F") if f"{p}_heading_rad" in e.column_names), None)
    if front:
        d = col(e, f"{front}_heading_rad") - col(tr, f"{front}_heading_rad")
        out["heading_front"] = np.rad2deg(np.mod(d + np.pi, 2 * np.pi) - np.pi)
    return out


def rmse(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def bench_tracks(args, rng: np.random.Generator) -> dict:
    results: dict = {}
    for scenario in ("mcity", "random"):
        for seed in range(args.seeds):
            truth, refs, _ = truth_tables(scenario, seed, args.dropped)
            inp = noisy(truth, rng, args.pos_noise, args.yaw_noise)
            for name, spec in SMOOTHERS.items():
                t0 = time.perf_counter()
                est = add_kinematics(inp, spec, refs)
                dt = time.perf_counter() - t0
                for margin, tag in ((0.5, "interior"), (0.0, "all")):
                    errs = errors(est, truth, margin)
                    r = results.setdefault((scenario, name, tag), {"errs": {}, "time": 0.0, "rows": 0})
                    for k, v in errs.items():
                        r["errs"].setdefault(k, []).append(v)
                    if tag == "interior":
                        r["time"] += dt
                        r["rows"] += est.num_rows
    return results


def print_tracks(results: dict, args) -> bool:
    ok_all = True
    print(f"\n== Kinematics vs synthetic truth: input = truth pose + N(0, {args.pos_noise} m) position, "
          f"N(0, {args.yaw_noise} rad) yaw, {args.dropped:.0%} dropped frames; {args.seeds} seed(s) per scenario ==")  # fmt: skip
    for tag in ("interior", "all"):
        print(f"\n-- rows: {tag}" + (" (0.5 s trimmed at each track end)" if tag == "interior" else " (track ends included)"))
        hdr = f"{'scenario':8s} {'smoother':30s} {'speed':>8s} {'yawrate':>8s} {'vlat_R':>8s} {'head_F':>7s} {'a_lon':>7s}   {'ratio to paper MA (speed/yawrate/vlat_R)':>40s} {'us/row':>7s}"
        print(hdr)
        print(f"{'':8s} {'':30s} {'m/s':>8s} {'rad/s':>8s} {'m/s':>8s} {'deg':>7s} {'m/s2':>7s}")
        for scenario in ("mcity", "random"):
            base = {k: rmse(np.concatenate(v)) for k, v in results[(scenario, BASELINE, tag)]["errs"].items()}
            for name in SMOOTHERS:
                r = results[(scenario, name, tag)]
                m = {k: rmse(np.concatenate(v)) for k, v in r["errs"].items()}
                ratio = "/".join(f"{m[k] / base[k]:.2f}" for k in ("speed", "yaw_rate", "v_lat_R"))
                us = 1e6 * results[(scenario, name, "interior")]["time"] / max(results[(scenario, name, "interior")]["rows"], 1)
                meets = m["speed"] <= 0.05 and m["yaw_rate"] <= 0.01 and m["v_lat_R"] <= 0.05
                flag = "meets targets" if meets else ""
                print(f"{scenario:8s} {name:30s} {m['speed']:8.4f} {m['yaw_rate']:8.4f} {m['v_lat_R']:8.4f} "
                      f"{m.get('heading_front', float('nan')):7.3f} {m['a_lon']:7.3f}   {ratio:>40s} {us:7.1f}  {flag}")  # fmt: skip
                if tag == "interior" and name == "rts":
                    ok_all &= meets
    return ok_all


def bench_standing(args, rng: np.random.Generator) -> bool:
    print(f"\n== Standing vehicle: 30 s at 60 fps, truth constant, noise N(0, {args.pos_noise} m), N(0, {args.yaw_noise} rad) ==")
    print("   paper: speed-component std within 0.09 m/s, yaw-rate std 0.01 rad/s; targets 0.03 m/s, 0.003 rad/s")
    t = np.arange(0, 30, 1 / 60)
    n = t.size
    table = pa.table({
        T.FRAME: np.arange(n), T.TIME_S: t, T.TRACK_ID: np.zeros(n, np.int64), T.CLASS: ["car"] * n,
        T.X_M: 4.0 + rng.normal(0, args.pos_noise, n), T.Y_M: -3.0 + rng.normal(0, args.pos_noise, n),
        T.YAW_RAD: 0.7 + rng.normal(0, args.yaw_noise, n),
    })  # fmt: skip
    print(f"{'smoother':30s} {'vx std':>8s} {'vy std':>8s} {'speed mean':>10s} {'speed std':>9s} {'yawrate mean':>12s} {'yawrate std':>11s}  ratio std (speed/yawrate)")
    base = None
    ok = True
    for name, spec in SMOOTHERS.items():
        est = add_kinematics(table, spec, {})
        vx, vy = est[T.VX_MPS].to_numpy(), est[T.VY_MPS].to_numpy()
        sp, w = est[T.SPEED_MPS].to_numpy(), est[T.YAW_RATE_RADPS].to_numpy()
        stats = (np.std(vx), np.std(vy), np.mean(sp), np.std(sp), np.mean(w), np.std(w))
        if base is None:
            base = stats
        meets = stats[3] <= 0.03 and stats[5] <= 0.003
        print(f"{name:30s} {stats[0]:8.4f} {stats[1]:8.4f} {stats[2]:10.4f} {stats[3]:9.4f} {stats[4]:12.2e} {stats[5]:11.4f}  "
              f"{stats[3] / base[3]:.2f}/{stats[5] / base[5]:.2f}  {'meets targets' if meets else ''}")  # fmt: skip
        if name == "rts":
            ok &= meets
    return ok


def bench_gps(args, rng: np.random.Generator) -> bool:
    """Offset, drift and noise recovery on two kinds of synthetic log."""
    from truebox.generator.synth.gps import GpsNoise, simulate_gps

    print("\n== GPS comparison on synthetic logs (drone side: truth pose + the same noise, rts smoother) ==")
    print(f"{'log':34s} {'seed':>4s} {'offset true':>11s} {'est':>8s} {'err (samples)':>13s} {'drift rms':>9s} {'drift err':>9s} {'(m)':>6s} {'noise true':>10s} {'est':>7s} {'noise err':>9s}")
    ok = True
    spec = KinematicsSpec(smoother="rts")
    for kind in ("synth RTK-like (0.03 m, walk drift)", "paper-like (0.3 m, slow 2-4 m drift)"):
        for seed in range(args.seeds + 1):
            truth, refs, scene = truth_tables("mcity", seed, args.dropped)
            est = add_kinematics(noisy(truth, rng, args.pos_noise, args.yaw_noise), spec, refs)
            v = next(x for x in scene.vehicles if x.track_id == scene.gps_track_id)
            point = scene.gps_point
            origin = scene.origin_lat_lon
            if kind.startswith("synth"):
                clock = float(rng.uniform(-0.2, 0.2))
                noise = GpsNoise(offset_m=tuple(rng.normal(0, 0.15, 2)), clock_offset_s=clock)
                log = simulate_gps(rng, v, refs[point], scene.config.seconds, origin, noise)
                track = GpsTrack(
                    time_s=log.time_s, lat_deg=log.lat, lon_deg=log.lon, alt_m=np.zeros(log.time_s.size),
                    speed_mps=log.speed_mps, heading_rad=np.deg2rad(90 - log.heading_deg), fix_quality=log.fix,
                )  # fmt: skip
                true_offset, drift_true, gps_t = -clock, log.drift_m, log.time_s
                xy_meas = None
            else:
                sel = truth.filter(pa.compute.equal(truth[T.TRACK_ID], v.track_id))
                tt = sel[T.TIME_S].to_numpy()
                xy = np.stack([sel[f"{point}_x_m"].to_numpy(), sel[f"{point}_y_m"].to_numpy()], axis=1)
                sim = simulate_gps_log(tt, xy, origin=origin, rng=rng, offset_s=float(rng.uniform(-5, 5)), noise_m=0.3, drift_m=2.0, drift_period_s=40.0)
                track, true_offset, drift_true, gps_t = sim.track, sim.offset_s, sim.drift_m, sim.track.time_s
                xy_meas = sim.noise_m
            c = compare_gps(est, track, point, origin=origin)
            idx = np.searchsorted(gps_t, c.time_s - c.offset_s - 1e-6)
            d_true = drift_true[idx]
            drift_rms = float(np.sqrt(np.mean(np.sum(d_true**2, axis=1))))
            drift_abs = float(np.sqrt(np.mean(np.sum((c.drift_m - d_true) ** 2, axis=1))))
            drift_err = drift_abs / drift_rms
            noise_true = (0.03 if xy_meas is None else float(np.std(xy_meas[idx])))
            noise_est = c.summary()["noise_std_m"]
            noise_err = abs(noise_est - noise_true) / noise_true
            step = float(np.median(np.diff(gps_t)))
            off_err = abs(c.offset_s - true_offset) / step
            good = off_err <= 1.0 and drift_err <= 0.1 and noise_err <= 0.1
            ok &= good
            print(f"{kind:34s} {seed:4d} {true_offset:+11.3f} {c.offset_s:+8.3f} {off_err:13.3f} {drift_rms:9.3f} {drift_err:9.1%} {drift_abs:6.3f} "
                  f"{noise_true:10.3f} {noise_est:7.3f} {noise_err:9.1%}  {'ok' if good else 'MISSED'}")  # fmt: skip
    return ok


def bench_from_extract(args, rng: np.random.Generator) -> None:
    import pyarrow.parquet as pq

    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec
    from truebox.generator.synth.capture import render_capture

    print("\n== On extracted tracks (render_capture -> run_extract), matched to truth by nearest C ==")
    work = Path(args.extract_dir) if args.extract_dir else Path(tempfile.mkdtemp(prefix="bench_kin_"))
    for scenario in args.extract_scenarios.split(","):
        cap_dir = work / scenario
        cap = cap_dir / "capture.json"
        tracks_path = cap_dir / "out" / "tracks.parquet"
        if not (cap.is_file() and tracks_path.is_file()):  # reuse a capture made by an earlier run
            cap = render_capture(scenario, cap_dir, seed=0, seconds=args.extract_seconds, gsd=args.extract_gsd, roadside=False, gps=False)
            tracks_path = run_extract(load_spec(cap), cap_dir / "out", progress=False)
        spec = load_spec(cap)
        ext = pq.read_table(tracks_path)
        truth = pq.read_table(cap_dir / "truth.parquet")
        refs = dict(spec.vehicles.reference_points)
        ext_pose = _relabel(ext.select([T.FRAME, T.TIME_S, T.TRACK_ID, T.CLASS, T.X_M, T.Y_M, T.YAW_RAD]), truth)
        print(f"-- {scenario} ({cap_dir}): {ext.num_rows} extracted rows, {truth.num_rows} truth rows")
        print(f"{'smoother':30s} {'speed':>8s} {'yawrate':>8s} {'vlat_R':>8s} {'rows':>6s}")
        for name, kspec in SMOOTHERS.items():
            est = add_kinematics(ext_pose, kspec, refs)
            e = errors(est, truth, 0.5)
            print(f"{name:30s} {rmse(e['speed']):8.4f} {rmse(e['yaw_rate']):8.4f} {rmse(e.get('v_lat_R', np.array([]))):8.4f} {np.isfinite(e['speed']).sum():6d}")


def bench_captures(args) -> None:
    """Every smoother on the tracks extracted from capture folders (as ``bench_accuracy.py`` renders them).

    Each capture is extracted once into ``CAPTURE/extract_kinematics`` (kept for
    later runs: delete it to extract again after the extraction changed); per smoother the mean and the worst over the captures of each
    error's RMSE (interior rows) are printed, the worst capture named.
    """
    import pyarrow.parquet as pq

    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec

    caps = [Path(c) for c in args.captures]
    print(f"\n== On tracks extracted from {len(caps)} capture folder(s), matched to truth by nearest C; RMSE per capture ==")
    per: dict[str, list[tuple[str, float, float, float]]] = {name: [] for name in SMOOTHERS}
    truth_noise: list[float] = []
    for cap_dir in caps:
        cap = cap_dir / "capture.json"
        if not cap.is_file():
            raise SystemExit(f"bench_kinematics: {cap} not found (expected a capture folder with capture.json and truth.parquet)")
        tracks_path = cap_dir / "extract_kinematics" / "tracks.parquet"
        spec = load_spec(cap)
        if not tracks_path.is_file():
            run_extract(spec, tracks_path.parent, progress=False)
        ext = pq.read_table(tracks_path)
        truth = pq.read_table(spec.truth)
        truth_noise.append(_truth_speed_noise(truth))
        refs = dict(spec.vehicles.reference_points)
        ext_pose = _relabel(ext.select([T.FRAME, T.TIME_S, T.TRACK_ID, T.CLASS, T.X_M, T.Y_M, T.YAW_RAD]), truth)
        for name, kspec in SMOOTHERS.items():
            e = errors(add_kinematics(ext_pose, kspec, refs), truth, 0.5)
            per[name].append((cap_dir.name, rmse(e["speed"]), rmse(e["yaw_rate"]), rmse(e.get("v_lat_R", np.array([])))))
    print(f"{'smoother':30s} {'speed mean':>10s} {'worst':>8s} {'yawrate mean':>12s} {'worst':>8s} {'vlat_R mean':>11s}  worst yaw rate on")
    for name, rows in per.items():
        sp, yr, vl = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
        w = int(np.nanargmax(yr))
        print(f"{name:30s} {np.nanmean(sp):10.4f} {np.nanmax(sp):8.4f} {np.nanmean(yr):12.4f} {np.nanmax(yr):8.4f} {np.nanmean(vl):11.4f}  {rows[w][0]}")
    # per scenario (the capture folder's name up to its first '-'): the targets are set on the synthetic mcity
    # and random scenarios; a replay capture's truth follows a recorded trajectory, whose speed keeps that
    # recording's own frame-to-frame noise (printed: its RMS about a 1 s Savitzky-Golay fit)
    groups: dict[str, list[int]] = {}
    for i, cap_dir in enumerate(caps):
        groups.setdefault(cap_dir.name.split("-")[0], []).append(i)
    print(f"\n{'rts, per scenario':30s} {'captures':>8s} {'speed mean':>10s} {'worst':>8s} {'yawrate mean':>12s} {'worst':>8s} {'vlat_R mean':>11s} {'truth speed noise':>18s}")
    for g, idx in groups.items():
        rows = [per["rts"][i] for i in idx]
        sp, yr, vl = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
        noise = np.nanmean([truth_noise[i] for i in idx])
        print(f"{g:30s} {len(idx):8d} {np.nanmean(sp):10.4f} {np.nanmax(sp):8.4f} {np.nanmean(yr):12.4f} {np.nanmax(yr):8.4f} {np.nanmean(vl):11.4f} {noise:18.4f}")
    scope = [i for g in ("mcity", "random") for i in groups.get(g, [])]
    if scope:
        sp, yr, vl = (np.array([per["rts"][i][k] for i in scope]) for k in (1, 2, 3))
        met = [("speed", np.nanmax(sp), 0.05), ("yaw rate", np.nanmax(yr), 0.01), ("vlat_R", np.nanmax(vl), 0.05)]
        print("targets on the mcity and random captures (worst capture): " + ", ".join(
            f"{k} {v:.4f} {'<=' if v <= lim else '>'} {lim} {'met' if v <= lim else 'MISSED'}" for k, v, lim in met))


def _truth_speed_noise(truth: pa.Table) -> float:
    """RMS of the truth's speed about a 1 s (31-sample, quadratic) Savitzky-Golay fit, per track, interior samples."""
    from scipy.signal import savgol_filter

    tid = truth.column(T.TRACK_ID).to_numpy()
    t = truth.column(T.TIME_S).to_numpy()
    sp = truth.column(T.SPEED_MPS).to_numpy()
    res = []
    for k in np.unique(tid):
        o = np.argsort(t[tid == k])
        s = sp[tid == k][o]
        if s.size < 61:
            continue
        res.append((s - savgol_filter(s, 31, 2))[15:-15])
    return float(np.sqrt(np.mean(np.concatenate(res) ** 2))) if res else float("nan")


def _relabel(ext: pa.Table, truth: pa.Table) -> pa.Table:
    """Give each extracted track the id of the truth track nearest to it on average (same frames)."""
    tkey = {}
    tid, tfr = truth[T.TRACK_ID].to_numpy(), truth[T.FRAME].to_numpy()
    tx, ty = truth[T.X_M].to_numpy(), truth[T.Y_M].to_numpy()
    for i in range(truth.num_rows):
        tkey.setdefault(int(tfr[i]), []).append((int(tid[i]), tx[i], ty[i]))
    eid, efr = ext[T.TRACK_ID].to_numpy(), ext[T.FRAME].to_numpy()
    ex, ey = ext[T.X_M].to_numpy(), ext[T.Y_M].to_numpy()
    votes: dict[int, dict[int, list[float]]] = {}
    for i in range(ext.num_rows):
        cands = tkey.get(int(efr[i]), [])
        if not cands:
            continue
        d = [(np.hypot(ex[i] - x, ey[i] - y), k) for k, x, y in cands]
        dist, k = min(d)
        if dist < 2.0:
            votes.setdefault(int(eid[i]), {}).setdefault(k, []).append(dist)
    mapping = {e: max(v, key=lambda k: len(v[k])) for e, v in votes.items()}
    new = np.array([mapping.get(int(e), -1 - int(e)) for e in eid])
    return ext.set_column(ext.schema.get_field_index(T.TRACK_ID), T.TRACK_ID, pa.array(new, pa.int64()))


def realdata_tracks(root: Path, clip: str) -> tuple[pa.Table, float]:
    """Raw VCI-DUT vehicle boxes of one clip as a tracks table (ground frame north-up, yaw from the corners)."""
    import csv

    ratio = float((root / "ratios" / f"{clip}_ratio_pixel2meter.txt").read_text().split()[0])
    rows = list(csv.DictReader((root / "trajectories" / f"{clip}_traj_veh.csv").open()))
    fps = 24000 / 1001
    cols = {k: np.array([float(r[k]) for r in rows]) for k in ("id", "x_c", "y_c", "x_fl", "y_fl", "x_fr", "y_fr", "x_rr", "y_rr", "x_rl", "y_rl", "frame")}
    fx, fy = (cols["x_fl"] + cols["x_fr"]) / 2, (cols["y_fl"] + cols["y_fr"]) / 2
    rx, ry = (cols["x_rl"] + cols["x_rr"]) / 2, (cols["y_rl"] + cols["y_rr"]) / 2
    yaw = np.arctan2(-(fy - ry), fx - rx)  # image y points down; ground Y = -y
    table = pa.table({
        T.FRAME: cols["frame"].astype(np.int64), T.TIME_S: cols["frame"] / fps, T.TRACK_ID: cols["id"].astype(np.int64),
        T.CLASS: ["car"] * len(rows), T.X_M: cols["x_c"] / ratio, T.Y_M: -cols["y_c"] / ratio, T.YAW_RAD: yaw,
    })  # fmt: skip
    # A few tracks repeat a frame; keep the first row of each (track, frame).
    key = cols["id"] * 1e7 + cols["frame"]
    _, first = np.unique(key, return_index=True)
    return table.take(pa.array(np.sort(first))), ratio


def bench_realdata(args) -> None:
    """Real VCI-DUT boxes: measurement noise, standing vehicles, and a report of one clip."""
    from truebox.generator.kinematics import estimate_noise_std
    from truebox.generator.report.summary import is_standing, track_arrays

    root = Path(args.realdata)
    clips = sorted(p.name[: -len("_traj_veh.csv")] for p in (root / "trajectories").glob("*_traj_veh.csv"))
    print(f"\n== Real VCI-DUT boxes ({len(clips)} clips, 23.98 fps; no truth: noise floor and standing vehicles) ==")
    pos, yaw = [], []
    standing: dict[str, list] = {name: [] for name in SMOOTHERS}
    for clip in clips:
        table, _ = realdata_tracks(root, clip)
        for tid, tr in track_arrays(table).items():
            if tr[T.TIME_S].size < 48:
                continue
            pos.append(estimate_noise_std(tr[T.TIME_S], tr[T.X_M]))
            yaw.append(estimate_noise_std(tr[T.TIME_S], np.unwrap(tr[T.YAW_RAD])))
        est = {name: add_kinematics(table, spec, {}) for name, spec in SMOOTHERS.items()}
        base = track_arrays(est[BASELINE])
        for tid, tr in base.items():
            if tr[T.TIME_S][-1] - tr[T.TIME_S][0] < 5.0 or not is_standing(tr, 0.3, 0.5):
                continue
            for name, tab in est.items():
                e = track_arrays(tab)[tid]
                standing[name].append((np.std(e[T.SPEED_MPS]), np.std(e[T.YAW_RATE_RADPS])))
    print(f"box noise (third differences, median over {len(pos)} tracks): position {np.nanmedian(pos):.4f} m, yaw {np.nanmedian(yaw):.4f} rad")
    n_st = len(standing[BASELINE])
    print(f"standing vehicles (>= 5 s, within 0.5 m): {n_st}")
    if n_st:
        print(f"{'smoother':30s} {'speed std (median)':>18s} {'yaw-rate std (median)':>21s}")
        for name, vals in standing.items():
            v = np.array(vals)
            print(f"{name:30s} {np.median(v[:, 0]):18.4f} {np.median(v[:, 1]):21.4f}")
    if args.report_dir:
        from truebox.generator.groundmap import GroundMap
        from truebox.generator.report import ReportInputs, build_report

        clip = clips[0]
        table, ratio = realdata_tracks(root, clip)
        import cv2

        bg = cv2.imread(str(root / "backgrounds" / f"{clip}_background_GSOC.png"))[:, :, ::-1].copy()
        gm = GroundMap.from_scale(ratio)
        out = Path(args.report_dir) / clip
        build_report(table, out, ReportInputs(reference_points={}, kinematics=KinematicsSpec(smoother="rts"), background=bg,
                                              to_plate=gm.to_plate, title=f"VCI-DUT {clip}"), max_tracks=6)  # fmt: skip
        print(f"report of {clip} (rts) written to {out}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--pos-noise", type=float, default=0.03, help="position noise std, m (extraction-like: 0.02-0.04)")
    p.add_argument("--yaw-noise", type=float, default=0.004, help="yaw noise std, rad (extraction-like: 0.003-0.005)")
    p.add_argument("--dropped", type=float, default=0.02, help="fraction of dropped frames")
    p.add_argument("--seed", type=int, default=12345, help="seed of the noise")
    p.add_argument("--from-extract", action="store_true", help="also run on tracks extracted from rendered captures")
    p.add_argument("--extract-seconds", type=float, default=3.0)
    p.add_argument("--extract-gsd", type=float, default=0.08)
    p.add_argument("--extract-dir", default="", help="keep (and reuse) the rendered captures here")
    p.add_argument("--extract-scenarios", default="mcity,random")
    p.add_argument("--captures", nargs="*", default=[], help="also score on tracks extracted from these capture folders "
                   "(capture.json + truth.parquet, e.g. /tmp/truebox-bench/* as bench_accuracy.py renders them)")
    p.add_argument("--realdata", default="/work/shared/realdata/vci-dut", help="VCI-DUT folder ('' to skip)")
    p.add_argument("--report-dir", default="", help="also write a report of the first real clip here")
    args = p.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    ok = print_tracks(bench_tracks(args, rng), args)
    ok &= bench_standing(args, rng)
    ok &= bench_gps(args, rng)
    if args.realdata and Path(args.realdata).is_dir():
        bench_realdata(args)
    if args.from_extract:
        bench_from_extract(args, rng)
    if args.captures:
        bench_captures(args)
    print(f"\nrts meets every kinematics target and GPS recovery is within bounds: {'yes' if ok else 'no'}   ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
