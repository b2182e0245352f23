"""``render_capture``: a whole synthetic capture folder with exact truth.

Writes ``capture.json`` (capture spec v1), ``drone.mp4``, ``background.png``,
``truth.parquet``, ``truth_frames.parquet`` and optionally ``roadside.mp4`` +
``roadside_truth.json`` and ``gps.csv`` + ``gps_truth.json``. Every random draw
comes from one ``numpy.random.Generator`` seeded with ``seed``, in a fixed
order, so equal arguments give equal truth bytes.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import cv2
import numpy as np

from truebox.generator.geometry import apply_homography
from truebox.generator.synth.camera import RoadsideCamera, look_at
from truebox.generator.synth.gps import GpsNoise, simulate_gps, write_gps_csv
from truebox.generator.synth.hover import HoverMotion, hover_homographies
from truebox.generator.synth.render import CloudShadow, DroneRenderer, Pose, RoadsideRenderer, WorldCanvas
from truebox.generator.synth.scenarios import SPEC_CLASSES, Scene, ScenarioConfig, build_scene, scenario_config
from truebox.generator.synth.textures import PlateLayers, make_vehicle_look, paint_plate
from truebox.generator.synth.truth import frames_table, truth_table, vehicle_rows, write_parquet
from truebox.generator.synth.video import VideoSink

__all__ = ["render_capture", "realdata_root"]

SYNTH_VERSION = "1"


def realdata_root(path: Path | str | None = None) -> Path:
    """The VCI-DUT folder: ``path``, else env ``TRUEBOX_REALDATA``, else ``<repo>/../shared/realdata``.

    Raises FileNotFoundError naming every place looked at.
    """
    tried = []
    cands = [Path(path)] if path is not None else []
    env = os.environ.get("TRUEBOX_REALDATA")
    if env:
        cands.append(Path(env))
    repo = Path(__file__).resolve().parents[2]
    cands.append(repo.parent / "shared" / "realdata")
    for c in cands:
        for d in (c, c / "vci-dut"):
            tried.append(str(d))
            if (d / "backgrounds").is_dir() and (d / "trajectories_filtered").is_dir():
                return d
    raise FileNotFoundError(
        "VCI-DUT real data not found (needed by the replay scenario); looked in: " + ", ".join(tried)
        + ". Set TRUEBOX_REALDATA to the folder holding backgrounds/ and trajectories_filtered/."
    )  # fmt: skip


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _write_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def _canvas_for(H_frame_from_plate: np.ndarray, size: tuple[int, int], H_plate_from_ground: np.ndarray) -> WorldCanvas:
    """The smallest canvas (plate + margin) that every frame's view falls in."""
    w, h = size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64)
    pts = np.concatenate([apply_homography(np.linalg.inv(H), corners) for H in H_frame_from_plate] + [corners])
    lo = np.floor(pts.min(axis=0)).astype(int) - 4
    hi = np.ceil(pts.max(axis=0)).astype(int) + 4
    ox, oy = max(-lo[0], 0), max(-lo[1], 0)
    cw, ch = max(hi[0], w) + ox, max(hi[1], h) + oy
    return WorldCanvas((int(cw), int(ch)), (int(ox), int(oy)), H_plate_from_ground)


def _static_layers(rng: np.random.Generator, scene: Scene, canvas: WorldCanvas, m_per_px: float) -> PlateLayers:
    if scene.plate_image is not None:
        ox, oy = canvas.offset_px
        cw, ch = canvas.size
        h, w = scene.plate_image.shape[:2]
        ground = cv2.copyMakeBorder(scene.plate_image, oy, ch - h - oy, ox, cw - w - ox, cv2.BORDER_REFLECT101)
        return PlateLayers(ground, np.zeros_like(ground), np.zeros(ground.shape[:2], np.float32))
    return paint_plate(rng, canvas.H_ground_from_canvas, canvas.size[::-1], scene.layout, scene.trees, m_per_px)


def _occlusion(layers: PlateLayers, canvas: WorldCanvas, xy: np.ndarray, yaw: np.ndarray, L: float, W: float) -> np.ndarray:
    """``(n,)`` bool: a canopy covers part of the box (sampled on a 9 x 5 grid of body points)."""
    a = np.linspace(-0.5, 0.5, 9) * L * 0.96
    b = np.linspace(-0.5, 0.5, 5) * W * 0.96
    A, B = np.meshgrid(a, b)
    A, B = A.ravel(), B.ravel()
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    gx = xy[:, 0:1] + c * A - s * B
    gy = xy[:, 1:2] + s * A + c * B
    px = apply_homography(canvas.H_canvas_from_ground, np.stack([gx, gy], axis=-1))
    ui = np.clip(np.round(px[..., 0]).astype(int), 0, canvas.size[0] - 1)
    vi = np.clip(np.round(px[..., 1]).astype(int), 0, canvas.size[1] - 1)
    return (layers.tree_alpha[vi, ui] > 0.5).any(axis=1)


def _roadside_camera(rng: np.random.Generator, scene: Scene, size: tuple[int, int]) -> RoadsideCamera:
    w, h = size
    f = 1000.0 * w / 1280.0 * rng.uniform(0.97, 1.03)
    K = np.array([[f, 0.0, w / 2 + rng.uniform(-8, 8)], [0.0, f, h / 2 + rng.uniform(-6, 6)], [0.0, 0.0, 1.0]])
    dist = np.array([rng.uniform(-0.32, -0.24), rng.uniform(0.06, 0.11), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), rng.uniform(-0.02, 0.0)])
    pos = np.asarray(scene.camera_position_m, np.float64) + np.r_[rng.uniform(-0.5, 0.5, 2), 0.0]
    R, t = look_at(pos, np.asarray(scene.camera_target_m, np.float64) + np.r_[rng.uniform(-1, 1, 2), 0.0])
    return RoadsideCamera(K=K, dist=dist, R=R, t=t, size=(int(w), int(h)))


def _correspondences(rng, cam: RoadsideCamera, H_ground_from_plate, plate_size, n: int = 13, misclick: bool = True):
    """Hand-picked-like plate <-> raw roadside pixel pairs, spread over the ground both views see."""
    w, h = plate_size
    gu, gv = np.meshgrid(np.linspace(0.02, 0.98, 40) * w, np.linspace(0.02, 0.98, 24) * h)
    plate = np.stack([gu.ravel(), gv.ravel()], -1)
    ground = apply_homography(H_ground_from_plate, plate)
    xyz = np.column_stack([ground, np.zeros(len(ground))])
    zc = cam.to_camera(xyz)[:, 2]
    raw = cam.project(xyz)
    W, Hh = cam.size
    d = np.hypot(*(ground - cam.centre_m[:2]).T)
    # only rays inside the lens' field of view: beyond the raw corners' radius the
    # distortion polynomial folds back and would put hidden points inside the image
    und = cam.project_undistorted(xyz)
    corners = np.array([[0, 0], [W, 0], [0, Hh], [W, Hh]], np.float64)[:, None, :]
    und_c = cv2.undistortPoints(corners, cam.K, cam.dist, P=cam.K).reshape(-1, 2)
    r_max = np.min(np.hypot(*((und_c - cam.K[:2, 2]) / np.diag(cam.K)[:2]).T))
    r = np.hypot(*((und - cam.K[:2, 2]) / np.diag(cam.K)[:2]).T)
    ok = (zc > 1.0) & (r < r_max) & (raw[:, 0] > 25) & (raw[:, 0] < W - 25) & (raw[:, 1] > 25) & (raw[:, 1] < Hh - 25) & (d < 60)
    idx = np.flatnonzero(ok)
    if idx.size < n:
        raise ValueError(f"roadside camera sees only {idx.size} plate points; need {n} correspondences")
    chosen = [int(rng.choice(idx))]
    for _ in range(n - 1):  # farthest-point sampling in the roadside image: a well spread hand pick
        dmin = np.min(np.linalg.norm(raw[idx][:, None] - raw[chosen][None], axis=-1), axis=1)
        chosen.append(int(idx[np.argmax(dmin + rng.uniform(0, 5, idx.size))]))
    chosen = np.array(chosen)
    true_plate = plate[chosen] + rng.uniform(-3, 3, (n, 2))
    true_ground = apply_homography(H_ground_from_plate, true_plate)
    true_raw = cam.project(np.column_stack([true_ground, np.zeros(n)]))
    meas_plate = true_plate + rng.normal(0, 0.5, (n, 2))
    meas_raw = true_raw + rng.normal(0, 1.0, (n, 2))
    bad = None
    if misclick:
        bad = int(rng.integers(n))
        ang = rng.uniform(0, 2 * np.pi)
        meas_raw[bad] += 30.0 * np.array([np.cos(ang), np.sin(ang)])
    meas_raw = np.clip(meas_raw, 0.0, np.array([W - 1.0, Hh - 1.0]))
    return true_plate, true_raw, meas_plate, meas_raw, bad


def render_capture(
    scenario: str,
    out_dir: Path | str,
    *,
    seed: int = 0,
    seconds: float | None = None,
    size: tuple[int, int] | None = None,
    gsd: float | None = None,
    fps: float | None = None,
    roadside: bool = True,
    gps: bool = True,
    dropped_frames: float = 0.0,
    realdata: Path | str | None = None,
    progress: bool = False,
    threads: int | None = None,
    **overrides,
) -> Path:
    """Render a synthetic capture into ``out_dir``; return the path of its ``capture.json``.

    Args:
        scenario: ``mcity``, ``random``, ``replay`` or ``replay:<clip>``.
        seed: seeds the single ``numpy.random.Generator`` behind every draw.
        seconds: capture length (default: the preset's).
        size: plate / frame ``(width, height)``; with ``gsd``, or alone (same ground extent).
        gsd: metres per plate pixel.
        fps: drone frame rate (default: the preset's: 60, or 23.976 for replay).
        roadside: render the roadside camera too.
        gps: write the GPS log of the vehicle carrying the receiver.
        dropped_frames: probability that a drone frame is dropped (its PTS stays a gap).
        realdata: the VCI-DUT folder for replay (else env TRUEBOX_REALDATA, else the shared copy).
        threads: OpenCV and x264 threads while rendering (None: leave their defaults);
            1 keeps a shared machine responsive and costs the least CPU time.
        overrides: further :class:`ScenarioConfig` fields (``n_vehicles``, ``clip``, ``roadside_size``...).
    """
    if threads is not None and threads < 1:
        raise ValueError(f"threads: expected a positive count, got {threads}")
    previous = cv2.getNumThreads()
    if threads is not None:
        cv2.setNumThreads(int(threads))
    try:
        return _render(scenario, Path(out_dir), seed, seconds, size, gsd, fps, roadside, gps, dropped_frames, realdata, progress, threads, overrides)
    finally:
        cv2.setNumThreads(previous)


def _render(scenario, out, seed, seconds, size, gsd, fps, roadside, gps, dropped_frames, realdata, progress, threads, overrides) -> Path:
    if not 0.0 <= dropped_frames < 0.5:
        raise ValueError(f"dropped_frames: expected a probability in [0, 0.5), got {dropped_frames}")
    if seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed}")
    cfg = scenario_config(scenario, **overrides)
    if cfg.name != "replay":
        cfg = cfg.with_size(size, gsd)
    elif size is not None or gsd is not None:
        cfg = dataclasses.replace(cfg, size=tuple(size) if size else (0, 0), gsd_m=float(gsd) if gsd else 0.0)
    if seconds is not None:
        if not seconds > 0:
            raise ValueError(f"seconds: expected a positive duration, got {seconds}")
        cfg = dataclasses.replace(cfg, seconds=float(seconds))
    if fps is not None:
        if not fps > 0:
            raise ValueError(f"fps: expected a positive frame rate, got {fps}")
        cfg = dataclasses.replace(cfg, fps=float(fps))
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    scene = build_scene(cfg, rng, realdata_root(realdata) if cfg.name == "replay" else None)
    cfg = scene.config
    size = cfg.size
    refs = dict(cfg.reference_points)

    n = max(int(round(cfg.seconds * cfg.fps)), 2)
    times = np.arange(n) / cfg.fps
    dropped = rng.random(n) < dropped_frames
    dropped[0] = dropped[-1] = False
    H_frame_from_plate = hover_homographies(rng, times, size, HoverMotion())
    H_plate_from_frame = np.linalg.inv(H_frame_from_plate)
    H_plate_from_frame /= H_plate_from_frame[:, 2:3, 2:3]
    canvas = _canvas_for(H_frame_from_plate, size, scene.H_plate_from_ground)
    m_per_px = float(np.sqrt(abs(np.linalg.det(np.linalg.inv(scene.H_plate_from_ground)[:2, :2]))))
    if scene.plate_image is not None:
        m_per_px = 1.0 / float(scene.source["px_per_m"])
    layers = _static_layers(rng, scene, canvas, m_per_px)
    sun_az = rng.uniform(0, 2 * np.pi)
    sun = 0.55 * np.array([np.cos(sun_az), np.sin(sun_az)])
    cloud = CloudShadow(rng, canvas.size, m_per_px)
    phase = float(rng.uniform(0, 2 * np.pi))
    relief = None
    if cfg.relief_altitude_m is not None:
        if not cfg.relief_altitude_m > 5.0:
            raise ValueError(f"relief_altitude_m: expected a drone altitude above 5 m, got {cfg.relief_altitude_m}")
        nadir = apply_homography(np.linalg.inv(scene.H_plate_from_ground), np.array([size[0] / 2.0, size[1] / 2.0]))
        relief = (float(nadir[0]), float(nadir[1]), float(cfg.relief_altitude_m))
    drone = DroneRenderer(canvas, layers, size, m_per_px, sun, cloud, exposure_phase=phase, relief=relief)
    if scene.parked:  # parked vehicles are part of the plate
        ground = layers.ground.astype(np.float32)
        poses = [Pose(np.asarray(v.trajectory.motion(np.zeros(1)).xy_m[0]), float(v.trajectory.motion(np.zeros(1)).yaw_rad[0]),
                      v.length_m, v.width_m, v.height_m, make_vehicle_look(rng, v.cls, v.length_m, v.width_m)) for v in scene.parked]  # fmt: skip
        for p in poses:
            r = drone.shadow_rect(p)
            if r is not None:
                drone.draw_shadow(ground[r[1] : r[3], r[0] : r[2]], r, p)
        for p in poses:
            r = drone.body_rect(p)
            if r is not None:
                draw = drone.draw_leaning_body if relief is not None else drone.draw_body
                draw(ground[r[1] : r[3], r[0] : r[2]], r, p)
        layers = PlateLayers(np.clip(ground + 0.5, 0, 255).astype(np.uint8), layers.tree_bgr, layers.tree_alpha)
        drone = DroneRenderer(canvas, layers, size, m_per_px, sun, cloud, exposure_phase=phase, relief=relief)
    looks = {v.track_id: make_vehicle_look(rng, v.cls, v.length_m, v.width_m) for v in scene.vehicles}

    # truth
    kept = ~dropped
    frames_kept, t_kept = np.flatnonzero(kept), times[kept]
    parts = []
    motions = {}
    for v in scene.vehicles:
        m = v.trajectory.motion(t_kept)
        motions[v.track_id] = m
        occ = _occlusion(layers, canvas, m.xy_m, m.yaw_rad, v.length_m, v.width_m)
        rows = vehicle_rows(v, frames_kept, t_kept, scene.H_plate_from_ground, size, refs, cfg.standstill_speed_mps, occ)
        if rows is not None:
            parts.append(rows)
    meta = {"truebox.synth.scenario": cfg.name, "truebox.synth.seed": str(seed), "truebox.synth.version": SYNTH_VERSION,
            # the cast shadow's offset on the ground (X east, Y north) per metre of a body's height
            "truebox.synth.shadow_offset_per_m": json.dumps([round(float(sun[0]), 6), round(float(sun[1]), 6)])}  # fmt: skip
    write_parquet(truth_table(parts, list(refs)), out / "truth.parquet", meta)
    write_parquet(frames_table(times, H_plate_from_frame, dropped), out / "truth_frames.parquet", meta)

    # drone video and plate
    ox, oy = canvas.offset_px
    _write_png(out / "background.png", drone.background[oy : oy + size[1], ox : ox + size[0]])
    noise_rng = np.random.default_rng(rng.integers(2**63))
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="drone", unit="frame")
    with VideoSink(out / "drone.mp4", size, cfg.fps, crf=cfg.crf, preset=cfg.preset, threads=threads) as sink:
        for j, i in enumerate(it):
            if dropped[i]:
                continue
            k = int(np.searchsorted(frames_kept, i))
            poses = []
            for v in scene.vehicles:
                if not v.exists(np.array([times[i]]))[0]:
                    continue
                m = motions[v.track_id]
                poses.append(Pose(m.xy_m[k], float(m.yaw_rad[k]), v.length_m, v.width_m, v.height_m, looks[v.track_id]))
            extra = [(xy, 0.28) for xy in (p.position(times[i]) for p in scene.pedestrians) if xy is not None]
            sink.write(drone.render(times[i], poses, H_frame_from_plate[i], noise_rng, extra), i)

    doc: dict = {
        "version": 1,
        # The name is the capture id in datasets, unique per scenario, clip and seed.
        "name": f"synth-{cfg.name}" + (f"-{cfg.clip}" if cfg.name == "replay" else "") + f"-seed{int(seed)}",
        "fps": cfg.fps,
        "seed": int(seed),
        "truth": "truth.parquet",
        "drone": {"video": "drone.mp4", "background": "background.png"},
        "ground": _ground_section(scene, size),
        "vehicles": {"reference_points": refs, "classes": SPEC_CLASSES},
        "kinematics": {"smoother": "moving_average", "window": max(3, int(round(cfg.fps / 3)) // 2 * 2 + 1), "standstill_speed_mps": cfg.standstill_speed_mps},
    }

    if roadside:
        doc["roadside"] = _render_roadside(rng, scene, cfg, canvas, drone, cloud, looks, out, threads)
    if gps and scene.gps_track_id is not None and scene.gps_point is not None:
        v = next(x for x in scene.vehicles if x.track_id == scene.gps_track_id)
        noise = GpsNoise(offset_m=tuple(rng.normal(0, 0.15, 2)), clock_offset_s=float(rng.uniform(-0.2, 0.2)))
        log = simulate_gps(rng, v, refs[scene.gps_point], cfg.seconds, scene.origin_lat_lon, noise)
        write_gps_csv(log, out / "gps.csv")
        _write_json(out / "gps_truth.json", {
            "track_id": v.track_id, "point": scene.gps_point, "point_offset_m": refs[scene.gps_point],
            "origin": {"lat": scene.origin_lat_lon[0], "lon": scene.origin_lat_lon[1], "alt": 0.0},
            "rate_hz": noise.rate_hz, "clock_offset_s": noise.clock_offset_s, "sigma_m": noise.sigma_m,
            "bias_m": list(noise.offset_m), "drift_sigma_mps": noise.drift_sigma_mps, "sigma_speed_mps": noise.sigma_speed_mps,
            "sigma_heading_deg": noise.sigma_heading_deg,
            "drift_m": log.drift_m.round(6).tolist(), "true_xy_m": log.true_xy_m.round(6).tolist(),
            "note": "GPS time_s = drone time_s + clock_offset_s; drift_m (east, north) is added before the white noise",
        })  # fmt: skip
        doc["gps"] = {"file": "gps.csv", "point": scene.gps_point, "origin": {"lat": scene.origin_lat_lon[0], "lon": scene.origin_lat_lon[1]}}
    spec_path = out / "capture.json"
    _write_json(spec_path, doc)
    return spec_path


def _ground_section(scene: Scene, size: tuple[int, int]) -> dict:
    if scene.plate_image is not None:
        return {"px_per_m": float(scene.source["px_per_m"])}
    w, h = size
    uv = np.array([[0.1, 0.1], [0.9, 0.12], [0.88, 0.9], [0.12, 0.88], [0.5, 0.3], [0.3, 0.6], [0.7, 0.55], [0.5, 0.5]]) * [w, h]
    xy = apply_homography(np.linalg.inv(scene.H_plate_from_ground), uv)
    return {"control_points": [[round(float(a), 6) for a in (*p, *g)] for p, g in zip(uv, xy)]}


def _render_roadside(rng, scene: Scene, cfg: ScenarioConfig, canvas: WorldCanvas, drone: DroneRenderer, cloud, looks, out: Path, threads=None) -> dict:
    cam = _roadside_camera(rng, scene, cfg.roadside_size)
    offset = float(rng.uniform(-0.3, 0.3))
    H_ground_from_plate = np.linalg.inv(scene.H_plate_from_ground)
    true_plate, true_raw, meas_plate, meas_raw, bad = _correspondences(rng, cam, H_ground_from_plate, cfg.size, misclick=cfg.misclick)
    renderer = RoadsideRenderer(cam, canvas, drone, cloud)
    n = max(int(np.floor(cfg.seconds * cfg.roadside_fps)), 1)
    noise_rng = np.random.default_rng(rng.integers(2**63))
    with VideoSink(out / "roadside.mp4", cam.size, cfg.roadside_fps, crf=cfg.crf + 2, preset=cfg.preset, threads=threads) as sink:
        for j in range(n):
            t = j / cfg.roadside_fps - offset  # drone clock
            poses = []
            for v in scene.vehicles:
                if not v.exists(np.array([t]))[0]:
                    continue
                m = v.trajectory.motion(np.array([t]))
                poses.append(Pose(m.xy_m[0], float(m.yaw_rad[0]), v.length_m, v.width_m, v.height_m, looks[v.track_id]))
            sink.write(renderer.render(t, poses, noise_rng), j)
    H_road_from_plate = cam.H_undist_from_ground @ H_ground_from_plate
    H_road_from_plate /= H_road_from_plate[2, 2]
    _write_json(out / "roadside_truth.json", {
        "K": cam.K.tolist(), "distortion": cam.dist.tolist(), "R_cam_from_world": cam.R.tolist(),
        "t_cam_from_world": cam.t.tolist(), "camera_centre_m": cam.centre_m.tolist(),
        "image_size": list(cam.size), "fps": cfg.roadside_fps, "time_offset_s": offset,
        "H_road_undistorted_from_plate": H_road_from_plate.tolist(),
        "correspondences_true": np.column_stack([true_plate, true_raw]).tolist(),
        "misclick_index": bad, "noise_px": {"plate": 0.5, "road": 1.0},
        "note": "roadside time = drone time + time_offset_s; x_cam = R @ X_world + t; H maps plate px to undistorted roadside px",
    })  # fmt: skip
    return {
        "video": "roadside.mp4", "image_size": list(cam.size), "fps": cfg.roadside_fps,
        "intrinsics": {"fx": float(cam.K[0, 0]), "fy": float(cam.K[1, 1]), "cx": float(cam.K[0, 2]), "cy": float(cam.K[1, 2])},
        "distortion": [float(x) for x in cam.dist],
        "correspondences": [[round(float(x), 3) for x in row] for row in np.column_stack([meas_plate, meas_raw])],
        "time_offset_s": offset, "truth": "roadside_truth.json",
    }  # fmt: skip
