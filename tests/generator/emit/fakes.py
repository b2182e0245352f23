"""A labeller for the emit tests: a small seeded scene with exact roadside labels.

Stands in for extraction + roadside labelling so the dataset writer can be
tested fast and on its own: vehicles drive on the ground plane in front of a
pinhole camera; labels are the exact projections of their cuboids (through the
roadside lens model), images are drawn from the same projections.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pyarrow as pa

from truebox.generator.emit import projection as P
from truebox.generator.emit.job import LabelledCapture, LabelledFrame
from truebox.generator.emit.shards import Camera
from truebox.schemas import tracks as T

W, H = 160, 120
FRAMES = 24


def make_camera(pitch_rad: float = 0.25, height_m: float = 6.0, back_m: float = 20.0) -> Camera:
    K = np.array([[140.0, 0.0, 80.0], [0.0, 140.0, 60.0], [0.0, 0.0, 1.0]])
    z = np.array([0.0, np.cos(pitch_rad), -np.sin(pitch_rad)])
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    centre = np.array([0.0, -back_m, height_m])
    return Camera(K=K, distortion=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]), R=R, t=-R @ centre, image_size=(W, H))


def _frame_labels(t: float, states: dict, camera: Camera) -> SimpleNamespace:
    n = states["x_m"].shape[0]
    size = np.stack([states["length_m"], states["width_m"], np.full(n, 1.5)], axis=-1)
    ground = P.cuboid_corners_ground(states["x_m"], states["y_m"], states["yaw_rad"], size)
    cam = P.to_camera(ground, camera.R, camera.t)
    px = P.project_camera_points(cam, camera.K, camera.distortion)
    keep = []
    boxes = []
    for i in range(n):
        if not (cam[i, :, 2] > 0.1).all():
            continue
        lo = np.clip(px[i].min(axis=0), 0, [W, H])
        hi = np.clip(px[i].max(axis=0), 0, [W, H])
        if (hi - lo).min() <= 1:
            continue
        keep.append(i)
        boxes.append([lo[0], lo[1], hi[0], hi[1]])
    k = np.asarray(keep, dtype=np.int64)
    m = k.size
    centre = cam[k].mean(axis=1) if m else np.zeros((0, 3))
    return SimpleNamespace(
        time_s=t, drone_time_s=t, track_id=states["track_id"][k], class_name=states["class"][k],
        bbox_xyxy=np.asarray(boxes, np.float32).reshape(m, 4), quad_px=px[k, :4].astype(np.float32),
        cuboid_px=px[k].astype(np.float32), truncation=np.zeros(m), visible_fraction=np.ones(m),
        occlusion_level=np.zeros(m, np.int8), center_cam_m=centre, size_lwh_m=size[k],
        yaw_cam_rad=np.zeros(m), distance_m=np.linalg.norm(centre, axis=1), x_m=states["x_m"][k],
        y_m=states["y_m"][k], yaw_rad=states["yaw_rad"][k], speed_mps=states["speed"][k],
        v_lon_mps=states["speed"][k], v_lat_mps=np.zeros(m), yaw_rate_radps=np.zeros(m),
        slip_rad=np.where(states["speed"][k] > 0.2, 0.0, np.nan), a_lon_mps2=np.zeros(m), a_lat_mps2=np.zeros(m),
    )  # fmt: skip


def fake_labeller(spec, cache_dir: Path, source: str) -> LabelledCapture:
    """Labeller with ``(spec, cache_dir, source)``; a capture named ``broken*`` fails on purpose."""
    if spec.name.startswith("broken"):
        raise RuntimeError(f"labelling of {spec.name} failed on purpose")
    rng = np.random.default_rng(spec.seed or 0)
    fps = spec.fps or 10.0
    n_veh = 3
    camera = make_camera()
    x0 = rng.uniform(-12, 0, n_veh)
    lane_y = np.array([-3.0, 0.0, 4.0])[:n_veh]
    speed = rng.uniform(2.0, 6.0, n_veh)
    length = rng.uniform(3.8, 5.0, n_veh)
    width = rng.uniform(1.7, 2.0, n_veh)
    classes = np.array(["car", "truck", "car"], dtype=object)
    rows = []
    frames = []
    base = np.linspace(60, 200, W, dtype=np.float32)[None, :].repeat(H, 0)
    for f in range(FRAMES):
        t = f / fps
        st = {
            "track_id": np.arange(1, n_veh + 1, dtype=np.int64), "class": classes, "x_m": x0 + speed * t,
            "y_m": lane_y.copy(), "yaw_rad": np.zeros(n_veh), "length_m": length, "width_m": width, "speed": speed,
        }  # fmt: skip
        lab = _frame_labels(t, st, camera)
        img = np.dstack([base, base * 0.9, base * 0.8]).astype(np.uint8)
        for q in lab.cuboid_px:
            hull = P.convex_hull(q)
            cv2.fillConvexPoly(img, np.round(hull).astype(np.int32), (40, 40, 200))
        frames.append(LabelledFrame(index=f, time_s=t, drone_time_s=t, image=img, labels=lab))
        for i in range(n_veh):
            rows.append({
                T.FRAME: f, T.TIME_S: t, T.TRACK_ID: i + 1, T.CLASS: classes[i], T.LENGTH_M: length[i],
                T.WIDTH_M: width[i], T.X_M: st["x_m"][i], T.Y_M: lane_y[i], T.YAW_RAD: 0.0, T.YAW_RATE_RADPS: 0.0,
                T.VX_MPS: speed[i], T.VY_MPS: 0.0, T.SPEED_MPS: speed[i], T.V_LON_MPS: speed[i], T.V_LAT_MPS: 0.0,
                T.HEADING_RAD: 0.0, T.SLIP_RAD: 0.0, T.A_LON_MPS2: 0.0, T.A_LAT_MPS2: 0.0,
            })  # fmt: skip
    schema = T.tracks_schema(with_drone_view=False)
    tracks = pa.Table.from_pylist(rows, schema=schema)
    return LabelledCapture(capture_id=spec.name, camera=camera, tracks=tracks, reference_points=(), frames=frames)


def write_spec(folder: Path, name: str, seed: int = 0, fps: float = 10.0) -> Path:
    """A minimal valid capture spec (dummy video files; the fake labeller never reads them)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "drone.mp4").write_bytes(b"")
    path = folder / f"{name}.json"
    path.write_text(
        '{"name": "%s", "seed": %d, "fps": %g, "drone": {"video": "drone.mp4", "background": "median"},'
        ' "ground": {"px_per_m": 10}}' % (name, seed, fps)
    )
    return path


LABELLER = "emit.fakes:fake_labeller"
