"""The ``replay`` scenario: real VCI-DUT vehicle tracks on their real background plate.

The filtered tracks (x_est, y_est, psi_est at 23.98 fps, image axes: y down,
psi from +x towards +y) become C2 splines in the truebox ground frame
(X = x, Y = -y, yaw = -psi); vehicle sizes come from the raw corner boxes.
Vehicles that never move in the chosen window are already in the plate (it
keeps parked cars) and are left out. Pedestrians are moving distractors.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import cv2
import numpy as np

from truebox.generator.synth.motion import SplineTrajectory
from truebox.generator.synth.scenarios import CLASS_SIZES, Pedestrian, Scene, ScenarioConfig, SynthVehicle

__all__ = ["build_replay_scene", "read_clip", "CLIP_FPS"]

CLIP_FPS = 24000 / 1001
DUT_ORIGIN = (38.8815, 121.5292)  # Dalian University of Technology campus


def _read_csv(path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (expected a VCI-DUT trajectory file)")
    with path.open(newline="") as f:
        rd = csv.DictReader(f)
        missing = [c for c in columns if c not in (rd.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: expected columns {', '.join(columns)}; missing {', '.join(missing)}")
        rows = list(rd)
    try:
        return {c: np.array([float(r[c]) for r in rows]) for c in columns}
    except ValueError as exc:
        raise ValueError(f"{path}: a value is not a number ({exc})") from exc


def read_clip(root: Path, clip: str) -> dict:
    """Plate, px-per-metre ratio, filtered vehicle states, raw boxes and pedestrians of one clip."""
    plate_path = root / "backgrounds" / f"{clip}_background_GSOC.png"
    if not plate_path.is_file():
        have = sorted(p.name.replace("_background_GSOC.png", "") for p in (root / "backgrounds").glob("*_background_GSOC.png"))
        raise FileNotFoundError(f"replay clip {clip!r}: no {plate_path}; clips available: {', '.join(have)}")
    plate = cv2.imread(str(plate_path), cv2.IMREAD_COLOR)
    if plate is None:
        raise ValueError(f"{plate_path}: cannot be read as an image")
    ratio_path = root / "ratios" / f"{clip}_ratio_pixel2meter.txt"
    try:
        ratio = float(ratio_path.read_text().split()[0])
    except (OSError, ValueError, IndexError) as exc:
        raise ValueError(f"{ratio_path}: expected one number, the pixels per metre ({exc})") from exc
    veh = _read_csv(root / "trajectories_filtered" / f"{clip}_traj_veh_filtered.csv", ("id", "frame", "x_est", "y_est", "psi_est", "vel_est"))
    raw = _read_csv(root / "trajectories" / f"{clip}_traj_veh.csv", ("id", "x_fl", "y_fl", "x_fr", "y_fr", "x_rr", "y_rr", "x_rl", "y_rl"))
    ped_path = root / "trajectories_filtered" / f"{clip}_traj_ped_filtered.csv"
    ped = _read_csv(ped_path, ("id", "frame", "x_est", "y_est")) if ped_path.is_file() else None
    return {"plate": plate, "px_per_m": ratio, "veh": veh, "raw": raw, "ped": ped}


def _sizes(raw: dict[str, np.ndarray], vid: int, ratio: float) -> tuple[float, float] | None:
    m = raw["id"] == vid
    if not m.any():
        return None
    fl = np.stack([raw["x_fl"][m], raw["y_fl"][m]], -1)
    fr = np.stack([raw["x_fr"][m], raw["y_fr"][m]], -1)
    rl = np.stack([raw["x_rl"][m], raw["y_rl"][m]], -1)
    return float(np.median(np.linalg.norm(fl - rl, axis=1)) / ratio), float(np.median(np.linalg.norm(fl - fr, axis=1)) / ratio)


def _class_of(length_m: float) -> str:
    return "car" if length_m < 5.2 else "van" if length_m < 7.0 else "bus"


def build_replay_scene(cfg: ScenarioConfig, rng: np.random.Generator, root: Path) -> Scene:
    """Scene of ``cfg.clip`` over ``[start_s, start_s + seconds]`` of clip time; ``cfg.size``/``gsd_m`` rescale the plate."""
    data = read_clip(root, cfg.clip)
    plate, ratio = data["plate"], data["px_per_m"]
    h0, w0 = plate.shape[:2]
    k = 1.0
    if cfg.size[0] > 0:
        k = cfg.size[0] / w0
    elif cfg.gsd_m > 0:
        k = 1.0 / (cfg.gsd_m * ratio)
    if k != 1.0:
        plate = cv2.resize(plate, (int(round(w0 * k)), int(round(h0 * k))), interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_CUBIC)
    plate = plate[: plate.shape[0] // 2 * 2, : plate.shape[1] // 2 * 2]  # even sizes for yuv420p
    ppm = ratio * k
    size = (plate.shape[1], plate.shape[0])
    veh = data["veh"]
    t_all = (veh["frame"] - 1.0) / CLIP_FPS
    clip_len = float(t_all.max()) if t_all.size else 0.0
    start = cfg.start_s
    if start is None:  # the window with the most moving-vehicle samples
        moving = veh["vel_est"] > 0.5
        grid = np.arange(0.0, max(clip_len - cfg.seconds, 0.0) + 1e-9, 0.5)
        counts = [int(((t_all >= g) & (t_all <= g + cfg.seconds) & moving).sum()) for g in grid]
        start = float(grid[int(np.argmax(counts))]) if grid.size else 0.0
    # on a clip frame, so that at the clip's rate the capture frames are its samples (other rates interpolate)
    start = round(start * CLIP_FPS) / CLIP_FPS
    if start < 0 or start >= clip_len:
        raise ValueError(f"replay {cfg.clip}: start_s {start} is outside the clip (0 .. {clip_len:.2f} s)")
    vehicles = []
    tid = 1
    for vid in np.unique(veh["id"]).astype(int):
        m = veh["id"] == vid
        t = t_all[m] - start
        order = np.argsort(t)
        t = t[order]
        keep = np.concatenate([[True], np.diff(t) > 1e-6])
        t = t[keep]
        xy = np.stack([veh["x_est"][m][order][keep], -veh["y_est"][m][order][keep]], -1)
        yaw = np.unwrap(-veh["psi_est"][m][order][keep])
        window = (t >= -0.5) & (t <= cfg.seconds + 0.5)
        if t.size < 4 or window.sum() < 2:
            continue
        if np.ptp(xy[window], axis=0).max() < 0.5:
            continue  # never moves in the window: part of the plate
        sz = _sizes(data["raw"], vid, ratio)
        if sz is None:
            continue
        L, W = sz
        cls = _class_of(L)
        vehicles.append(SynthVehicle(tid, cls, L, W, CLASS_SIZES[cls][2], SplineTrajectory(t, xy, yaw), float(t[0]), float(t[-1])))
        tid += 1
    peds = []
    if data["ped"] is not None:
        p = data["ped"]
        tp = (p["frame"] - 1.0) / CLIP_FPS - start
        inwin = (tp >= -1.0) & (tp <= cfg.seconds + 1.0)
        for pid in np.unique(p["id"][inwin]):
            m = inwin & (p["id"] == pid)
            if m.sum() >= 2:
                o = np.argsort(tp[m])
                peds.append(Pedestrian(tp[m][o], np.stack([p["x_est"][m][o], -p["y_est"][m][o]], -1)))
    H = np.array([[ppm, 0.0, 0.0], [0.0, -ppm, 0.0], [0.0, 0.0, 1.0]])  # inverse of GroundMap.from_scale(ppm)
    ext = (size[0] / ppm, size[1] / ppm)
    centre = (0.5 * ext[0], -0.5 * ext[1])
    cam = (centre[0] - 0.1 * ext[0], centre[1] - 0.5 * ext[1] - 6.0, 8.0)
    longest = max(vehicles, key=lambda v: v.t_end - v.t_start, default=None)
    cfg = dataclasses.replace(cfg, size=size, gsd_m=1.0 / ppm, start_s=start)
    return Scene(
        config=cfg, H_plate_from_ground=H, vehicles=tuple(vehicles), plate_image=plate, pedestrians=tuple(peds),
        camera_position_m=cam, camera_target_m=(centre[0], centre[1] + 0.1 * ext[1], 0.0),
        gps_track_id=longest.track_id if longest else None, gps_point=next(iter(cfg.reference_points), None) if longest else None,
        origin_lat_lon=DUT_ORIGIN, source={"px_per_m": ppm, "clip": cfg.clip, "start_s": start},
    )  # fmt: skip
