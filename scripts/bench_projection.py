"""Roadside projection accuracy: robust calibration vs the paper's plain DLT, and label time interpolation.

Synthetic cameras with a known pose (1280x720, real-lens-like distortion), 13 plate <-> roadside
correspondences with 1 px noise (0.5 px on the plate) and one mis-clicked by 30 px. Errors are
corner RMSEs in raw pixels against the true camera projecting the true vehicle poses, for:

  paper       plain DLT by SVD on all points (eqs. 13-15, no normalisation), pose by decomposition
  norm-DLT    Hartley-normalised DLT on all points, pose by decomposition
  +RANSAC     normalised DLT with RANSAC (mis-click rejected), pose by decomposition
  full        +RANSAC, Levenberg-Marquardt refinement and PnP pose refinement (the default)
  true cam    the true camera: the floor that track error alone leaves

A second table compares, on distortion-free cameras of varied focal length, pitch and
height, the full calibration given K against the same with K unknown (focal length
estimated, principal point assumed at the image centre) and against a guessed nominal K;
a third repeats it with the true principal point 25 px off centre.

Tracks: "true" uses the exact poses; "extracted" adds extraction-like noise to them
(position 0.04 m, yaw 0.4 deg, length/width 0.05 m, per track and frame) unless real
extracted tracks are given with --capture (a synthetic capture folder with truth).

Usage:
    python scripts/bench_projection.py [--seeds 10] [--capture DIR/capture.json [--tracks tracks.parquet]]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from truebox.generator.geometry import apply_homography, box_corners
from truebox.generator.roadside.calibration import RoadsideCalibration, calibrate, calibrate_points
from truebox.generator.roadside.homography import fit_homography_plain
from truebox.generator.roadside.labels import FrameGeometry, TrackStates, label_frames, label_states
from truebox.generator.roadside.lens import LensModel
from truebox.generator.roadside.pose import pose_from_homography
from truebox.generator.spec import VehicleClass
from truebox.schemas import tracks as T

SIZE = (1280, 720)
CLASSES = {"car": VehicleClass(height_m=1.5), "truck": VehicleClass(max_length_m=20.0, height_m=3.5)}
KIN = (T.SPEED_MPS, T.V_LON_MPS, T.V_LAT_MPS, T.YAW_RATE_RADPS, T.SLIP_RAD, T.A_LON_MPS2, T.A_LAT_MPS2)


# -- a synthetic camera and scene --------------------------------------------------------


def make_camera(rng: np.random.Generator, focal_px=(950.0, 1050.0), pitch_deg=(10.0, 25.0), height_m=(5.0, 12.0), distorted=True):
    """A roadside camera: ``(K, dist, R, t)``; principal point a few pixels off centre."""
    f = rng.uniform(*focal_px)
    K = np.array([[f, 0, 640 + rng.uniform(-8, 8)], [0, f, 360 + rng.uniform(-6, 6)], [0, 0, 1.0]])
    dist = np.array([rng.uniform(-0.32, -0.24), rng.uniform(0.06, 0.11), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), rng.uniform(-0.02, 0.0)])
    if not distorted:
        dist[:] = 0.0
    height, pitch, yaw = rng.uniform(*height_m), np.radians(rng.uniform(*pitch_deg)), rng.uniform(-np.pi, np.pi)
    centre = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), height])
    z = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)])
    x = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    R = np.stack([x, np.cross(z, x), z])
    return K, dist, R, -R @ centre


def make_plate(rng: np.random.Generator) -> np.ndarray:
    """``H_ground_from_plate``: a near-nadir plate, 5 cm per pixel, random rotation, slight tilt."""
    s, th = 1 / 0.05, rng.uniform(-np.pi, np.pi)
    A = np.array([[s * np.cos(th), s * np.sin(th), 2000.0], [s * np.sin(th), -s * np.cos(th), 1500.0], [rng.normal(0, 2e-5), rng.normal(0, 2e-5), 1.0]])
    return np.linalg.inv(A)


def visible_ground(lens: LensModel, R, t, margin=25.0, max_range=60.0):
    g = np.stack(np.meshgrid(np.linspace(-80, 80, 161), np.linspace(-80, 80, 161)), -1).reshape(-1, 2)
    cam = np.column_stack([g, np.zeros(len(g))]) @ R.T + t
    raw = lens.project(cam)
    centre = -R.T @ t
    ok = (cam[:, 2] > 1) & np.all((raw > margin) & (raw < np.array(SIZE) - margin), axis=1) & (np.hypot(*(g - centre[:2]).T) < max_range)
    return g[ok], raw[ok]


def make_correspondences(rng, lens, R, t, H_ground_from_plate, n=13):
    g, raw = visible_ground(lens, R, t)
    chosen = [int(rng.integers(len(g)))]
    for _ in range(n - 1):  # farthest-point sampling in the roadside image, like a careful hand pick
        dmin = np.min(np.linalg.norm(raw[:, None] - raw[chosen][None], axis=-1), axis=1)
        chosen.append(int(np.argmax(dmin + rng.uniform(0, 5, len(g)))))
    g = g[chosen] + rng.uniform(-0.5, 0.5, (n, 2))
    plate = apply_homography(np.linalg.inv(H_ground_from_plate), g) + rng.normal(0, 0.5, (n, 2))
    road = lens.project(np.column_stack([g, np.zeros(n)]) @ R.T + t) + rng.normal(0, 1.0, (n, 2))
    bad = int(rng.integers(n))
    ang = rng.uniform(0, 2 * np.pi)
    road[bad] += 30.0 * np.array([np.cos(ang), np.sin(ang)])
    return np.column_stack([plate, np.clip(road, 0, np.array(SIZE) - 1.0)])


def make_vehicles(rng, lens, R, t, n=30) -> TrackStates:
    g, _ = visible_ground(lens, R, t, margin=0.0)
    idx = rng.choice(len(g), n, replace=False)
    truck = rng.random(n) < 0.25
    z = np.zeros(n)
    return TrackStates(
        track_id=np.arange(n, dtype=np.int64), class_name=np.where(truck, "truck", "car").astype(object),
        length_m=np.where(truck, rng.uniform(8, 12, n), rng.uniform(4, 5, n)), width_m=np.where(truck, 2.5, rng.uniform(1.7, 1.9, n)),
        x_m=g[idx, 0] + rng.uniform(-0.5, 0.5, n), y_m=g[idx, 1] + rng.uniform(-0.5, 0.5, n), yaw_rad=rng.uniform(-np.pi, np.pi, n),
        kinematics={c: z for c in KIN},
    )  # fmt: skip


def extraction_noise(rng, s: TrackStates) -> TrackStates:
    n = len(s)
    return replace(
        s, x_m=s.x_m + rng.normal(0, 0.04, n), y_m=s.y_m + rng.normal(0, 0.04, n),
        yaw_rad=s.yaw_rad + np.radians(rng.normal(0, 0.4, n)),
        length_m=s.length_m + rng.normal(0, 0.05, n), width_m=s.width_m + rng.normal(0, 0.05, n),
    )  # fmt: skip


# -- the methods ----------------------------------------------------------------------------


def calibration_variants(corr, H_ground_from_plate, lens):
    out = {}
    plain = calibrate_points(corr, H_ground_from_plate, lens, SIZE, ransac=False, refine=False, pnp=False)
    ideal = lens.undistort_pixels(corr[:, 2:])
    H = fit_homography_plain(corr[:, :2], ideal)
    ground = apply_homography(H_ground_from_plate, corr[:, :2])
    R, t = pose_from_homography(H @ np.linalg.inv(H_ground_from_plate), lens.K, ground)
    out["paper"] = replace(plain, H_road_from_plate=H, R=R, t=t)
    out["norm-DLT"] = plain
    out["+RANSAC"] = calibrate_points(corr, H_ground_from_plate, lens, SIZE, refine=False, pnp=False)
    out["full"] = calibrate_points(corr, H_ground_from_plate, lens, SIZE)
    return out


def corner_errors(ref, est, key):
    """Per-corner pixel errors between two FrameLabels for common tracks, corners inside the image."""
    common, ia, ib = np.intersect1d(ref.track_id, est.track_id, return_indices=True)
    a = getattr(ref, key)[ia].astype(np.float64)
    b = getattr(est, key)[ib].astype(np.float64)
    inside = np.all((a >= 0) & (a <= np.array(SIZE)), axis=-1)
    return np.linalg.norm(a - b, axis=-1)[inside]


def paper_footprint(calib: RoadsideCalibration, states: TrackStates, ref) -> np.ndarray:
    """The paper's Fig. 9 route: plate-box corners through H (then the lens, to compare in raw pixels)."""
    foot = box_corners(np.stack([states.x_m, states.y_m], -1), states.yaw_rad, states.length_m, states.width_m)
    plate = apply_homography(np.linalg.inv(calib.H_ground_from_plate), foot)
    raw = calib.lens.distort_pixels(apply_homography(calib.H_road_from_plate, plate))
    _, ia, ib = np.intersect1d(ref.track_id, states.track_id, return_indices=True)
    a = ref.quad_px[ia].astype(np.float64)
    inside = np.all((a >= 0) & (a <= np.array(SIZE)), axis=-1)
    return np.linalg.norm(a - raw[ib], axis=-1)[inside]


def rmse(x) -> float:
    if isinstance(x, list):
        x = np.concatenate(x) if x else np.zeros(0)
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def bench_calibration(seeds: int) -> None:
    names = ("paper", "norm-DLT", "+RANSAC", "full", "true cam")
    err = {(m, tr, k): [] for m in names for tr in ("true", "extracted") for k in ("quad_px", "cuboid_px")}
    paper_h = {"true": [], "extracted": []}
    caught = 0
    t0 = time.perf_counter()
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        K, dist, R, t = make_camera(rng)
        lens = LensModel(K, dist)
        Hg = make_plate(rng)
        corr = make_correspondences(rng, lens, R, t, Hg)
        truth = make_vehicles(rng, lens, R, t)
        noisy = extraction_noise(rng, truth)
        true_cal = replace(calibrate_points(corr, Hg, lens, SIZE), R=R, t=t)
        ref = label_states(truth, FrameGeometry(true_cal), 0.0, 0.0, CLASSES)
        variants = {**calibration_variants(corr, Hg, lens), "true cam": true_cal}
        caught += int((~variants["full"].inliers).sum() == 1)
        for m, cal in variants.items():
            geom = FrameGeometry(cal)
            for tr, states in (("true", truth), ("extracted", noisy)):
                lab = label_states(states, geom, 0.0, 0.0, CLASSES)
                for k in ("quad_px", "cuboid_px"):
                    err[(m, tr, k)].append(corner_errors(ref, lab, k))
                if m == "paper":
                    paper_h[tr].append(paper_footprint(cal, states, ref))
    dt = time.perf_counter() - t0
    print(f"\n== calibration + labels: {seeds} synthetic cameras x 30 vehicles, 13 points, 1 px noise, one 30 px mis-click ({dt:.1f} s)")
    print(f"mis-click rejected (exactly one outlier) in {caught}/{seeds} cameras")
    print(f"{'method':10s} {'tracks':10s} {'footprint RMSE px':>18s} {'cuboid RMSE px':>15s} {'cuboid ratio vs paper':>22s}")
    for tr in ("true", "extracted"):
        base = rmse(err[("paper", tr, "cuboid_px")])
        print(f"{'paper (H)':10s} {tr:10s} {rmse(paper_h[tr]):18.3f} {'-':>15s} {'':>22s}")
        for m in names:
            q, c = rmse(err[(m, tr, "quad_px")]), rmse(err[(m, tr, "cuboid_px")])
            print(f"{m:10s} {tr:10s} {q:18.3f} {c:15.3f} {c / base:22.3f}")
    print("true cam: the true camera (the floor: track error alone); targets (full, vs the true camera): footprint <= 1.0 px, cuboid <= 1.5 px")


# -- focal length unknown ---------------------------------------------------------------------


def bench_unknown_focal(seeds: int, pp_offset_px: float | None = None) -> None:
    """Distortion-free cameras with f 700-1600 px, pitch 8-35 deg, height 4-15 m: K given vs K estimated.

    ``pp_offset_px``: put the true principal point this far from the image centre (in a
    random direction) instead of within 8 px of it, to show what the centred assumption costs.
    """
    names = ("K known", "K unknown", "nominal f", "true cam")
    err = {(m, tr, k): [] for m in names for tr in ("true", "extracted") for k in ("quad_px", "cuboid_px")}
    f_err, within_2sigma, refused = [], 0, 0
    t0 = time.perf_counter()
    for seed in range(seeds):
        rng = np.random.default_rng(2000 + seed)
        K, dist, R, t = make_camera(rng, focal_px=(700.0, 1600.0), pitch_deg=(8.0, 35.0), height_m=(4.0, 15.0), distorted=False)
        if pp_offset_px is not None:
            a = rng.uniform(-np.pi, np.pi)
            K[:2, 2] = [(SIZE[0] - 1) / 2 + pp_offset_px * np.cos(a), (SIZE[1] - 1) / 2 + pp_offset_px * np.sin(a)]
        lens = LensModel(K, dist)
        Hg = make_plate(rng)
        corr = make_correspondences(rng, lens, R, t, Hg)
        truth = make_vehicles(rng, lens, R, t)
        noisy = extraction_noise(rng, truth)
        known = calibrate_points(corr, Hg, lens, SIZE)
        ref = label_states(truth, FrameGeometry(replace(known, R=R, t=t)), 0.0, 0.0, CLASSES)
        try:
            unknown = calibrate_points(corr, Hg, None, SIZE)
        except ValueError as exc:
            refused += 1
            print(f"seed {seed}: K-unknown calibration refused: {exc}")
            continue
        e = unknown.K[0, 0] / K[0, 0] - 1.0
        f_err.append(e)
        within_2sigma += int(abs(unknown.K[0, 0] - K[0, 0]) <= 2 * unknown.focal_sigma_px)
        nominal = calibrate_points(corr, Hg, LensModel(np.array([[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]]), dist), SIZE)
        for m, cal in zip(names, (known, unknown, nominal, replace(known, R=R, t=t))):
            geom = FrameGeometry(cal)
            for tr, states in (("true", truth), ("extracted", noisy)):
                lab = label_states(states, geom, 0.0, 0.0, CLASSES)
                for k in ("quad_px", "cuboid_px"):
                    err[(m, tr, k)].append(corner_errors(ref, lab, k))
    dt = time.perf_counter() - t0
    fe = 100 * np.abs(f_err)
    pp = "up to 8 px off centre" if pp_offset_px is None else f"{pp_offset_px:g} px off centre"
    print(f"\n== focal length unknown: {seeds} distortion-free cameras (f 700-1600 px, pitch 8-35 deg, height 4-15 m, "
          f"principal point {pp}), 13 points, 1 px noise, one 30 px mis-click ({dt:.1f} s)")  # fmt: skip
    print(f"K-unknown f error: mean |e| {fe.mean():.2f}%, max |e| {fe.max():.2f}%; true f within 2 sigma in {within_2sigma}/{len(f_err)}; "
          f"refused {refused}/{seeds}")  # fmt: skip
    print(f"{'method':10s} {'tracks':10s} {'footprint RMSE px':>18s} {'cuboid RMSE px':>15s} {'cuboid ratio vs K known':>24s}")
    for tr in ("true", "extracted"):
        base = rmse(err[("K known", tr, "cuboid_px")])
        for m in names:
            q, c = rmse(err[(m, tr, "quad_px")]), rmse(err[(m, tr, "cuboid_px")])
            print(f"{m:10s} {tr:10s} {q:18.3f} {c:15.3f} {c / base:24.3f}")
    print("nominal f: K given as f = 1000 px at the image centre (a guess instead of the estimate)")


# -- time interpolation ---------------------------------------------------------------------


def bench_interpolation() -> None:
    rng = np.random.default_rng(7)
    K, dist, R, t = make_camera(rng)
    lens = LensModel(K, dist)
    centre = -R.T @ t
    fwd = R[2, :2] / np.linalg.norm(R[2, :2])
    calib = replace(calibrate_points(make_correspondences(rng, lens, R, t, make_plate(rng)), make_plate(rng), lens, SIZE), R=R, t=t)
    offset = 0.0123  # roadside time = drone time + offset: roadside frames fall between drone frames
    calib = replace(calib, time_offset_s=offset)
    rows = {"straight 15 m/s": 0.0, "turn 15 m/s, R = 25 m": 15.0 / 25.0}
    print("\n== label time interpolation: 60 fps drone truth -> 30 fps roadside frames (offset 12.3 ms), true camera")
    print(f"{'motion':24s} {'method':14s} {'mean px':>8s} {'p95 px':>8s} {'max px':>8s} {'ratio (max)':>12s}")
    for name, yaw_rate in rows.items():
        # Drive across the view, 12 m in front of the camera, perpendicular to the optical axis.
        start = centre[:2] + 14.0 * fwd - 20.0 * np.array([fwd[1], -fwd[0]])
        heading0 = np.arctan2(-fwd[0], fwd[1])
        td = np.arange(0, 2.7, 1 / 60.0)

        def pose(tt):
            yaw = heading0 + yaw_rate * tt
            if yaw_rate == 0:
                xy = start + 15.0 * tt[:, None] * np.array([np.cos(heading0), np.sin(heading0)])
            else:
                r = 15.0 / yaw_rate
                xy = start + r * np.stack([np.sin(yaw) - np.sin(heading0), -np.cos(yaw) + np.cos(heading0)], -1)
            return xy, yaw

        xy, yaw = pose(td)
        import pyarrow as pa

        def table(tt, xy, yaw):
            n = len(tt)
            cols = {T.FRAME: np.arange(n), T.TIME_S: tt, T.TRACK_ID: np.zeros(n, np.int64), T.CLASS: ["car"] * n,
                    T.LENGTH_M: np.full(n, 4.6), T.WIDTH_M: np.full(n, 1.8), T.X_M: xy[:, 0], T.Y_M: xy[:, 1],
                    T.YAW_RAD: np.arctan2(np.sin(yaw), np.cos(yaw)), T.SPEED_MPS: np.full(n, 15.0)}  # fmt: skip
            return pa.table(cols)

        road_t = np.arange(0.05, 2.6, 1 / 30.0)
        exact_t = road_t - offset
        exact = label_frames(table(exact_t, *pose(exact_t)), calib, road_t, {"car": CLASSES["car"]}, max_gap_s=1.0)
        interp = label_frames(table(td, xy, yaw), calib, road_t, {"car": CLASSES["car"]})
        nearest_idx = np.clip(np.round(exact_t * 60.0).astype(int), 0, len(td) - 1)
        near_tab = table(exact_t, xy[nearest_idx], yaw[nearest_idx])
        nearest = label_frames(near_tab, calib, road_t, {"car": CLASSES["car"]}, max_gap_s=1.0)
        res = {}
        for meth, labs in (("nearest-frame", nearest), ("interpolated", interp)):
            e = np.concatenate([corner_errors(a, b, "cuboid_px") for a, b in zip(exact, labs)])
            res[meth] = e
        for meth in ("nearest-frame", "interpolated"):
            e = res[meth]
            print(f"{name:24s} {meth:14s} {e.mean():8.3f} {np.percentile(e, 95):8.3f} {e.max():8.3f} {e.max() / res['nearest-frame'].max():12.4f}")
    print("target: interpolated within 0.5 px of the true pose")


# -- a rendered synthetic capture --------------------------------------------------------


def bench_capture(capture: Path, tracks_path: Path | None, seed: int = 0) -> None:
    import pyarrow.parquet as pq

    from truebox.generator.spec import load_spec

    spec = load_spec(capture)
    truth = json.loads((spec.roadside.truth or capture.parent / "roadside_truth.json").read_text())
    t0 = time.perf_counter()
    est = calibrate(spec)
    dt = time.perf_counter() - t0
    true_cal = replace(est, R=np.asarray(truth["R_cam_from_world"]), t=np.asarray(truth["t_cam_from_world"]),
                       K=np.asarray(truth["K"]), dist=np.asarray(truth["distortion"]), time_offset_s=float(truth["time_offset_s"]))  # fmt: skip
    truth_tab = pq.read_table(spec.truth or capture.parent / "truth.parquet")
    fps = float(truth.get("fps") or spec.roadside.fps or 30.0)
    road_t = np.arange(0.0, float(np.max(truth_tab.column(T.TIME_S).to_numpy())), 1.0 / fps)[::3]
    ref = label_frames(truth_tab, true_cal, road_t, spec.vehicles.classes)
    if tracks_path is not None:
        tracks = pq.read_table(tracks_path)
        label = f"extracted ({tracks_path.name})"
    else:
        rng = np.random.default_rng(seed)
        n = truth_tab.num_rows
        cols = {c: truth_tab.column(c) for c in truth_tab.column_names}
        import pyarrow as pa

        # Per-track constant size error plus per-frame pose noise.
        tid = truth_tab.column(T.TRACK_ID).to_numpy()
        _, inv = np.unique(tid, return_inverse=True)
        dl, dw = rng.normal(0, 0.05, inv.max() + 1), rng.normal(0, 0.05, inv.max() + 1)
        for c, s in ((T.X_M, 0.04), (T.Y_M, 0.04), (T.YAW_RAD, np.radians(0.4))):
            cols[c] = pa.array(truth_tab.column(c).to_numpy() + rng.normal(0, s, n))
        cols[T.LENGTH_M] = pa.array(truth_tab.column(T.LENGTH_M).to_numpy() + dl[inv])
        cols[T.WIDTH_M] = pa.array(truth_tab.column(T.WIDTH_M).to_numpy() + dw[inv])
        tracks = pa.table(cols)
        label = "truth + extraction-like noise"
    a = np.degrees(np.arccos(np.clip((np.trace(est.R.T @ true_cal.R) - 1) / 2, -1, 1)))
    print(f"\n== capture {capture}; calibration {dt:.2f} s")
    print(f"outliers {np.flatnonzero(~est.inliers).tolist()} (truth: mis-click {truth.get('misclick_index')}), rotation error {a:.3f} deg, "
          f"centre error {np.linalg.norm(est.camera_center_m - np.asarray(truth['camera_centre_m'])):.3f} m")  # fmt: skip
    for name, tab in (("true tracks", truth_tab), (label, tracks)):
        t1 = time.perf_counter()
        classes = {**{c: spec.vehicle_class(c) for c in set(tab.column(T.CLASS).to_pylist())}, **spec.vehicles.classes}
        got = label_frames(tab, est, road_t, classes)
        rate = len(road_t) / (time.perf_counter() - t1)
        e_q, e_c, unmatched, pose_err = [], [], 0, []
        for r, g in zip(ref, got):
            # Associate by ground position (extracted ids differ from the truth's).
            for i in range(len(r)):
                d = np.hypot(r.x_m[i] - g.x_m, r.y_m[i] - g.y_m) if len(g) else np.array([np.inf])
                j = int(np.argmin(d))
                if d[j] > 1.5:
                    unmatched += 1
                    continue
                inside = np.all((r.cuboid_px[i] >= 0) & (r.cuboid_px[i] <= np.array(est.image_size)), axis=-1)
                diff = np.linalg.norm(r.cuboid_px[i].astype(float) - g.cuboid_px[j].astype(float), axis=-1)
                e_c.append(diff[inside])
                e_q.append(diff[:4][inside[:4]])
                dyaw = np.degrees(np.angle(np.exp(1j * (g.yaw_rad[j] - r.yaw_rad[i]))))
                pose_err.append([d[j], abs(dyaw), *np.abs(g.size_lwh_m[j] - r.size_lwh_m[i]), r.class_name[i] != g.class_name[j]])
        pe = np.mean(pose_err, axis=0) if pose_err else np.full(6, np.nan)
        print(f"{name:34s} mean |position| {pe[0]:.3f} m, |yaw| {pe[1]:.2f} deg, |length| {pe[2]:.2f} m, |width| {pe[3]:.2f} m, "
              f"|height| {pe[4]:.2f} m, other class {100 * pe[5]:.0f}% of objects")
        print(f"{name:34s} footprint corner RMSE {rmse(e_q):6.3f} px, cuboid corner RMSE {rmse(e_c):6.3f} px, "
              f"{len(e_c)} objects matched, {unmatched} unmatched ({rate:.1f} frames/s labelled)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--capture", type=Path, action="append", default=[])
    ap.add_argument("--tracks", type=Path, default=None, help="extracted tracks.parquet for --capture")
    args = ap.parse_args()
    if args.seeds > 0:
        bench_calibration(args.seeds)
        bench_unknown_focal(args.seeds)
        bench_unknown_focal(args.seeds, pp_offset_px=25.0)
        bench_interpolation()
    for c in args.capture:
        bench_capture(c, args.tracks)


if __name__ == "__main__":
    main()
