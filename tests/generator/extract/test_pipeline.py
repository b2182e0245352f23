"""Fitter + tracker + ground conversion on scenes composited in code with exact truth.

A textured plate, textured vehicles placed at sub-pixel poses (area-exact
rendering at 4x), blobs from a plain background difference: enough to check the
back half (boxes, ids, front, rigid body, ground frame) without the front half.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from truebox.generator.extract.pipeline import FrameInput, PlateTracks, classify, track_frames, tracks_table
from truebox.generator.extract.types import Blobs
from truebox.generator.groundmap import GroundMap
from truebox.generator.spec import VehicleClass
from truebox.schemas import tracks as T

PX_PER_M = 20.0
FPS = 30.0
PLATE = (640, 400)  # width, height


def textured(rng: np.random.Generator, h: int, w: int, sigma: float = 1.5, amp: float = 30.0, base: float = 120.0) -> np.ndarray:
    n = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), sigma)
    return n / n.std() * amp + base


def vehicle_sprite(rng: np.random.Generator, length_px: float, width_px: float, base: float, ss: int = 4) -> np.ndarray:
    """Top view in the body frame (columns ahead, front at the right), ``ss`` sprite px per plate px."""
    h, w = int(round(width_px * ss)), int(round(length_px * ss))
    img = np.full((h, w), base, np.float32)
    side = slice(int(0.12 * h), int(0.88 * h))  # windows sit inside the body's outline
    img[side, int(0.58 * w) : int(0.72 * w)] = base * 0.35  # windscreen
    img[side, int(0.12 * w) : int(0.22 * w)] = base * 0.45  # rear window
    img[: int(0.08 * h), int(0.55 * w) : int(0.6 * w)] = base * 0.6  # a mirror-side mark: front/back and left/right differ
    img += cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2.0 * ss) * 25
    return img


@dataclass
class Actor:
    sprite: np.ndarray
    length_m: float
    width_m: float
    pose: Callable[[float], tuple[np.ndarray, float] | None]  # t -> (centre px, plate angle) or None


def composite(canvas4: np.ndarray, sprite: np.ndarray, center: np.ndarray, angle: float, k: int = 4, ss: int = 4) -> None:
    """Paint ``sprite`` into the 4x canvas in place, its centre at plate ``center``, plate angle ``angle``."""
    h, w = sprite.shape
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]]) * (k / ss)
    t = (np.asarray(center) + 0.5) * k - 0.5 - R @ [w / 2.0 - 0.5, h / 2.0 - 0.5]
    H, W = canvas4.shape
    ends = np.array([[0, 0], [w, 0], [w, h], [0, h]]) @ R.T + t
    x0, y0 = np.maximum(np.floor(ends.min(0)).astype(int) - 2, 0)
    x1, y1 = np.minimum(np.ceil(ends.max(0)).astype(int) + 2, [W, H])
    if x1 <= x0 or y1 <= y0:
        return
    A = np.hstack([R, (t - [x0, y0])[:, None]])
    size = (int(x1 - x0), int(y1 - y0))
    spr = cv2.warpAffine(sprite, A, size, flags=cv2.INTER_LINEAR)
    alpha = cv2.warpAffine(np.ones_like(sprite), A, size, flags=cv2.INTER_LINEAR)
    roi = canvas4[y0:y1, x0:x1]
    roi *= 1 - alpha
    roi += alpha * spr


def blobs_by_difference(frame: np.ndarray, background: np.ndarray, index: int, t: float, thr: float = 22.0) -> Blobs:
    d = (np.abs(frame - background) > thr).astype(np.uint8)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    d = cv2.morphologyEx(d, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats, cent = cv2.connectedComponentsWithStats(d, connectivity=8)
    H, W = d.shape
    boxes, masks, cents, edge = [], [], [], []
    for i in range(1, n):
        x, y, w, h, a = stats[i]
        if a < 60:
            continue
        boxes.append([x, y, x + w, y + h])
        masks.append(lab[y : y + h, x : x + w] == i)
        cents.append(cent[i])
        edge.append(x == 0 or y == 0 or x + w == W or y + h == H)
    k = len(boxes)
    z = np.zeros(k)
    return Blobs(index, t, np.array(boxes, float).reshape(k, 4), tuple(masks), z, z, z,
                 np.array(edge, bool), np.array(cents, float).reshape(k, 2))  # fmt: skip


def render_scene(actors: list[Actor], seconds: float, *, seed: int, tree: tuple[float, float, float] | None = None, noise: float = 2.0):
    """Frames and truth of a scene. ``tree``: (u, v, radius px) of a canopy drawn over the vehicles."""
    rng = np.random.default_rng(seed)
    W, H = PLATE
    k = 4
    plate = textured(rng, H, W)
    canopy = None
    if tree is not None:
        tu, tv, tr = tree
        vv, uu = np.mgrid[0:H, 0:W]
        canopy = ((uu - tu) ** 2 + (vv - tv) ** 2) <= tr**2
        leaves = textured(rng, H, W, sigma=2.0, amp=20, base=70)
        plate = np.where(canopy, leaves, plate)
    frames, truth = [], []
    for i in range(int(round(seconds * FPS))):
        t = i / FPS
        canvas = cv2.resize(plate, (W * k, H * k), interpolation=cv2.INTER_NEAREST)
        for a_i, actor in enumerate(actors):
            pose = actor.pose(t)
            if pose is None:
                continue
            c, ang = pose
            composite(canvas, actor.sprite, c, ang)
            truth.append((i, t, a_i, c[0], c[1], ang, actor.length_m, actor.width_m))
        img = cv2.resize(canvas, (W, H), interpolation=cv2.INTER_AREA)
        if canopy is not None:
            img = np.where(canopy, plate, img)
        img = img + rng.normal(0, noise, img.shape).astype(np.float32)
        frames.append(FrameInput(i, t, np.clip(img, 0, 255).astype(np.uint8), blobs_by_difference(img, plate, i, t)))
    return frames, np.array(truth), canopy


def fully_visible(truth_row, canopy) -> bool:
    _, _, _, u, v, ang, L, Wd = truth_row
    f = np.array([np.cos(ang), np.sin(ang)])
    p = np.array([-f[1], f[0]])
    hl, hw = L * PX_PER_M / 2, Wd * PX_PER_M / 2
    corners = np.array([[u, v]]) + np.array([f * hl + p * hw, f * hl - p * hw, -f * hl - p * hw, -f * hl + p * hw])
    W, H = PLATE
    if not ((corners[:, 0] >= 0).all() and (corners[:, 0] <= W - 1).all() and (corners[:, 1] >= 0).all() and (corners[:, 1] <= H - 1).all()):
        return False
    if canopy is not None:
        vv, uu = np.mgrid[int(v - hl) : int(v + hl) + 1, int(u - hl) : int(u + hl) + 1]
        d = np.stack([uu - u, vv - v], -1)
        inside = (np.abs(d @ f) <= hl) & (np.abs(d @ p) <= hw)
        uu, vv = np.clip(uu, 0, W - 1), np.clip(vv, 0, H - 1)
        if (canopy[vv, uu] & inside).any():
            return False
    return True


GROUND = GroundMap.from_scale(PX_PER_M, origin_px=(PLATE[0] / 2, PLATE[1] / 2))
CLASSES = {"car": VehicleClass(max_length_m=6.0), "truck": VehicleClass(max_length_m=20.0, min_length_m=6.0)}


def extract(frames) -> tuple[PlateTracks, object]:
    plate = track_frames(frames)
    table = tracks_table(plate, GROUND, classes=CLASSES, reference_points={"R": -1.0}, kinematics=None)
    return plate, table


def score(table, truth: np.ndarray, canopy) -> dict:
    """Match rows to truth per frame (nearest centre within 1 m) and measure errors on fully visible truth."""
    frame = table[T.FRAME].to_numpy()
    ids = table[T.TRACK_ID].to_numpy()
    xy = np.stack([table[T.X_M].to_numpy(), table[T.Y_M].to_numpy()], 1)
    yaw = table[T.YAW_RAD].to_numpy()
    pos_err, yaw_err, ids_of, found, total = [], [], {}, 0, 0
    for row in truth:
        if not fully_visible(row, canopy):
            continue
        total += 1
        i, _, a_i, u, v, ang = row[:6]
        g = GROUND.to_ground(np.array([u, v]))
        sel = np.flatnonzero(frame == int(i))
        if sel.size == 0:
            continue
        d = np.linalg.norm(xy[sel] - g, axis=1)
        j = sel[np.argmin(d)]
        if d.min() > 1.0:
            continue
        found += 1
        pos_err.append(np.linalg.norm(xy[j] - g))
        yaw_err.append(np.angle(np.exp(1j * (yaw[j] - (-ang)))))
        ids_of.setdefault(int(a_i), set()).add(int(ids[j]))
    pos_err, yaw_err = np.array(pos_err), np.array(yaw_err)
    return {
        "recall": found / max(total, 1),
        "ids": ids_of,
        "pos_rmse_m": float(np.sqrt(np.mean(pos_err**2))) if pos_err.size else np.inf,
        "yaw_rmse_deg": float(np.rad2deg(np.sqrt(np.mean(yaw_err**2)))) if yaw_err.size else np.inf,
        "yaw_max_deg": float(np.rad2deg(np.abs(yaw_err).max())) if yaw_err.size else np.inf,
        "total": total,
    }


def no_flips(table) -> bool:
    ids = table[T.TRACK_ID].to_numpy()
    yaw = table[T.YAW_RAD].to_numpy()
    for tid in np.unique(ids):
        y = yaw[ids == tid]
        if (np.abs(np.angle(np.exp(1j * np.diff(y)))) > np.deg2rad(20)).any():
            return False
    return True


def straight(u0, v0, heading, speed_px, t_stop=None, t_start=0.0, t_end=np.inf):
    def pose(t):
        if not t_start <= t < t_end:
            return None
        s = speed_px * (min(t, t_stop) if t_stop is not None else t)
        return np.array([u0 + s * np.cos(heading), v0 + s * np.sin(heading)]), heading

    return pose


def assert_good(res, n_actors, pos_m=0.05, yaw_deg=0.5):
    assert res["total"] > 0
    assert res["recall"] >= 0.98, res
    assert len(res["ids"]) == n_actors and all(len(s) == 1 for s in res["ids"].values()), res["ids"]
    assert len(set.union(*res["ids"].values())) == n_actors, res["ids"]
    assert res["yaw_max_deg"] < 5.0, res  # a flipped or mirrored yaw is off by far more
    assert res["pos_rmse_m"] <= pos_m, res
    assert res["yaw_rmse_deg"] <= yaw_deg, res


def test_turning_truck_keeps_yaw_through_90_degrees():
    rng = np.random.default_rng(1)
    L, Wd = 9.0, 2.5
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 190)
    radius, centre = 150.0, np.array([150.0, 180.0])  # the centre of the turn lies on its left (up on screen)

    def pose(t):
        # drives east, then turns left (north on the ground: up on screen) through 90 degrees,
        # its centre moving along its heading (no slip)
        if t < 1.0:
            return np.array([centre[0] - 90 + 90 * t, centre[1] + radius]), 0.0
        phi = min((t - 1.0) * 0.8, np.pi / 2)
        c = centre + radius * np.array([np.sin(phi), np.cos(phi)])
        return c, -phi

    frames, truth, canopy = render_scene([Actor(spr, L, Wd, pose)], 3.2, seed=2)
    plate, table = extract(frames)
    res = score(table, truth, canopy)
    assert_good(res, 1)
    yaw = table[T.YAW_RAD].to_numpy()
    assert np.rad2deg(yaw.max() - yaw.min()) > 85  # it did turn, counter-clockwise on the ground
    assert yaw[-1] > yaw[0]
    assert table[T.CLASS][0].as_py() == "truck"
    assert abs(table[T.LENGTH_M][0].as_py() - L) < 0.1 and abs(table[T.WIDTH_M][0].as_py() - Wd) < 0.1
    assert no_flips(table)


def test_stopped_car_is_steady_and_keeps_its_front():
    rng = np.random.default_rng(3)
    L, Wd = 4.6, 1.9
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 210)
    heading = np.deg2rad(200.0)  # driving west-south-west on screen, then stopping for 2 s
    frames, truth, canopy = render_scene([Actor(spr, L, Wd, straight(480, 220, heading, 80.0, t_stop=1.0))], 3.0, seed=4)
    plate, table = extract(frames)
    res = score(table, truth, canopy)
    assert_good(res, 1)
    t = table[T.TIME_S].to_numpy()
    still = t > 1.2
    x, y, yaw = (table[c].to_numpy()[still] for c in (T.X_M, T.Y_M, T.YAW_RAD))
    assert max(x.std(), y.std()) < 0.01
    assert yaw.std() < 0.001
    assert np.abs(np.angle(np.exp(1j * (yaw + heading)))).max() < np.deg2rad(1.0)  # front kept while stopped
    assert car_class(table) == "car"


def car_class(table):
    return table[T.CLASS][0].as_py()


def touching_cars(seconds: float):
    """A faster car pulls alongside a slower one, 1 px apart: ``render_scene``'s frames, truth and canopy."""
    rng = np.random.default_rng(5)
    L, Wd = 4.5, 1.8
    gap_px = Wd * PX_PER_M + 1.0
    a = Actor(vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 215), L, Wd, straight(230, 200, 0.0, 60.0))
    b = Actor(vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 60), L, Wd, straight(90, 200 + gap_px, 0.0, 125.0))
    return render_scene([a, b], seconds, seed=6)


def test_two_cars_side_by_side_that_touch_keep_their_ids():
    """A faster car pulls alongside a slower one, 1 px apart: one blob for most of the clip."""
    frames, truth, canopy = touching_cars(3.0)
    merged = sum(len(f.blobs) == 1 for f in frames)
    assert merged > 0.5 * len(frames)  # the scene does make them one blob
    plate, table = extract(frames)
    res = score(table, truth, canopy)
    assert_good(res, 2)
    assert no_flips(table)


def test_vehicle_entering_and_leaving():
    rng = np.random.default_rng(7)
    L, Wd = 4.4, 1.8
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 205)
    heading = np.deg2rad(-10.0)
    frames, truth, canopy = render_scene([Actor(spr, L, Wd, straight(-60, 260, heading, 260.0))], 3.2, seed=8)
    plate, table = extract(frames)
    res = score(table, truth, canopy)
    assert_good(res, 1)
    trunc = table[T.TRUNCATED].to_numpy()
    assert trunc[0] and trunc[-1] and not trunc[len(trunc) // 2]
    assert not table[T.VISIBLE].to_numpy()[0]
    assert no_flips(table)


def test_vehicle_under_a_tree_keeps_its_id():
    rng = np.random.default_rng(9)
    L, Wd = 4.5, 1.8
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 200)
    frames, truth, canopy = render_scene([Actor(spr, L, Wd, straight(80, 190, 0.0, 150.0))], 3.4, seed=10, tree=(330, 175, 45))
    plate, table = extract(frames)
    res = score(table, truth, canopy)
    assert_good(res, 1)
    assert table[T.OCCLUDED].to_numpy().any()
    assert no_flips(table)


def test_classify_by_size():
    assert classify(4.5, 1.8, CLASSES) == "car"
    assert classify(12.0, 2.5, CLASSES) == "truck"
    assert classify(1.0, 0.5, CLASSES) == "vehicle"
    # Equal bounds (a truck and a bus of the same size): the class listed first wins, in either order.
    same = VehicleClass(max_length_m=20.0, min_length_m=8.0)
    assert classify(10.5, 2.6, {"car": VehicleClass(max_length_m=6.0), "truck": same, "bus": same}) == "truck"
    assert classify(10.5, 2.6, {"car": VehicleClass(max_length_m=6.0), "bus": same, "truck": same}) == "bus"


def test_tracks_table_maps_a_tilted_plate_exactly():
    """Under a perspective ground map the yaw, size and corners come from mapped points, not a scale."""
    H = np.array([[0.05, 0.004, -10.0], [0.001, -0.048, 8.0], [2e-5, 1e-5, 1.0]])
    gm = GroundMap(H_ground_from_plate=H)
    c_g = np.array([[3.0, -2.0]])
    yaw_g = 0.7
    L, Wd = 4.5, 1.8
    from truebox.generator.geometry import box_corners

    corners_g = box_corners(c_g, np.array([yaw_g]), L, Wd)[0]
    # a plate box whose centre and axis are the images of the ground ones
    c_px = gm.to_plate(c_g)[0]
    front_px = gm.to_plate(c_g + 0.001 * np.array([[np.cos(yaw_g), np.sin(yaw_g)]]))[0]
    a = np.arctan2(*(front_px - c_px)[::-1])
    scale = 1.0 / gm.metres_per_pixel(c_px[None])[0]
    tracks = PlateTracks(
        frame=np.array([0]), time_s=np.array([0.0]), track_id=np.array([1]), center_px=c_px[None],
        angle_rad=np.array([a]), length_px=np.array([L * scale]), width_px=np.array([Wd * scale]),
        score=np.array([0.9]), truncated=np.array([False]), occluded=np.array([False]),
        front_known=np.array([True]), plate_size=(2000, 2000),
    )  # fmt: skip
    table = tracks_table(tracks, gm, classes=CLASSES, reference_points={}, kinematics=None)
    assert table[T.X_M][0].as_py() == pytest.approx(3.0, abs=1e-9)
    assert table[T.YAW_RAD][0].as_py() == pytest.approx(yaw_g, abs=2e-3)
    got = np.array(table[T.CORNERS_PX][0].as_py()).reshape(4, 2)
    # FL is on the ground's left of the heading
    g = gm.to_ground(got)
    fwd = np.array([np.cos(yaw_g), np.sin(yaw_g)])
    left = np.array([-fwd[1], fwd[0]])
    assert (g[0] - c_g[0]) @ left > 0 and (g[0] - c_g[0]) @ fwd > 0
    assert (g[2] - c_g[0]) @ left < 0 and (g[2] - c_g[0]) @ fwd < 0
    assert np.abs(g - corners_g).max() < 0.1


def test_empty_tracks_table_has_the_full_schema(tmp_path):
    empty = track_frames([FrameInput(i, i / FPS, np.zeros((50, 60), np.uint8), Blobs.empty(i, i / FPS)) for i in range(3)])
    table = tracks_table(empty, GROUND, classes=CLASSES, reference_points={"T": 1.0}, kinematics=None)
    assert table.num_rows == 0
    assert table.schema.equals(T.tracks_schema(["T"]))
    pq.write_table(table, tmp_path / "t.parquet")
    assert pq.read_schema(tmp_path / "t.parquet").names == T.tracks_schema(["T"]).names


# -- run_extract on small captures written here ------------------------------------


def write_capture(tmp_path, frames_bgr: list[np.ndarray], background: np.ndarray, name: str = "cap"):
    """A capture folder: drone.mp4 (H.264), background.png and capture.json (plain scale ground map)."""
    import json

    import av

    d = tmp_path / name
    d.mkdir()
    cv2.imwrite(str(d / "background.png"), background)
    with av.open(str(d / "drone.mp4"), "w") as c:
        s = c.add_stream("libx264", rate=int(FPS))
        s.width, s.height = background.shape[1], background.shape[0]
        s.pix_fmt = "yuv420p"
        s.options = {"crf": "12", "preset": "veryfast"}
        for f in frames_bgr:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    spec = {
        "name": name, "fps": FPS,
        "drone": {"video": "drone.mp4", "background": "background.png"},
        "ground": {"px_per_m": PX_PER_M, "origin_px": [PLATE[0] / 2, PLATE[1] / 2]},
        "vehicles": {"reference_points": {"R": -1.2}},
    }  # fmt: skip
    (d / "capture.json").write_text(json.dumps(spec))
    return d / "capture.json"


def _bgr(img: np.ndarray) -> np.ndarray:
    g = np.clip(img, 0, 255).astype(np.uint8)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def test_run_extract_writes_tracks_and_summary(tmp_path):
    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec

    rng = np.random.default_rng(11)
    L, Wd = 4.5, 1.8
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 215)
    frames, truth, _ = render_scene([Actor(spr, L, Wd, straight(150, 230, np.deg2rad(-15), 120.0))], 1.3, seed=12)
    plate = textured(np.random.default_rng(12), PLATE[1], PLATE[0])  # render_scene's plate, same seed and order
    spec_path = write_capture(tmp_path, [_bgr(f.image) for f in frames], _bgr(plate))
    out = tmp_path / "out"
    path = run_extract(load_spec(spec_path), out, overlay=True, progress=False)
    table = pq.read_table(path)
    assert table.schema.names == T.tracks_schema(["R"]).names
    ids = table[T.TRACK_ID].to_numpy()
    assert len(np.unique(ids)) == 1 and table.num_rows >= 0.9 * len(frames)
    x = table[T.X_M].to_numpy()
    t = table[T.TIME_S].to_numpy()
    true_x = (150 + 120.0 * np.cos(np.deg2rad(-15)) * t - PLATE[0] / 2) / PX_PER_M
    # through the real detector the body is ~0.15 m long at the front (its masks grow); a fit that ignored
    # the motion, or turned the wrong way, is off by metres and degrees
    assert np.sqrt(np.mean((x - true_x) ** 2)) < 0.2
    assert np.abs(np.angle(np.exp(1j * (table[T.YAW_RAD].to_numpy() - np.deg2rad(15))))).max() < np.deg2rad(1.5)
    info = __import__("json").loads((out / "extract.json").read_text())
    assert info["counts"]["tracks"] == 1 and info["registration"]["registered"] == len(frames)
    assert len(info["spec_hash"]) == 64
    assert (out / "overlay.mp4").stat().st_size > 0
    assert not list(out.glob(".*tmp*"))


def test_extract_summary_gives_the_capture_sun_on_the_ground(synth_capture_small, tmp_path):
    # the mcity capture: a truck and a car in the sun. extract.json tells where their shadows lie, on the
    # ground (X east, Y north); the renderer's own sun is in the truth's metadata. A plate direction read
    # with v up is about 48 degrees off here, the vote's sign turned 180. The votes come from the slant of
    # each shadow's band (about 1.5 degrees off here); the shadows' excess over the outline gave 10.5
    import json

    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec

    run_extract(load_spec(synth_capture_small), tmp_path / "out", progress=False)
    shadow = json.loads((tmp_path / "out" / "extract.json").read_text())["shadow"]
    e, n = json.loads(pq.read_schema(synth_capture_small.parent / "truth.parquet").metadata[b"truebox.synth.shadow_offset_per_m"])
    assert shadow["ratio"] is not None and 0.3 < shadow["ratio"] < 0.7
    off = np.angle(np.exp(1j * (np.deg2rad(shadow["azimuth_deg"]) - np.arctan2(n, e))))
    assert abs(np.degrees(off)) < 5.0, (shadow, e, n)
    assert abs(np.hypot(*shadow["direction_plate"]) - 1.0) < 1e-3


def test_run_extract_without_vehicles_gives_an_empty_table(tmp_path):
    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec

    rng = np.random.default_rng(13)
    plate = textured(rng, PLATE[1], PLATE[0])
    frames = [_bgr(plate + rng.normal(0, 1.5, plate.shape)) for _ in range(12)]
    spec_path = write_capture(tmp_path, frames, _bgr(plate))
    path = run_extract(load_spec(spec_path), tmp_path / "out", progress=False)
    table = pq.read_table(path)
    assert table.num_rows == 0
    assert table.schema.names == T.tracks_schema(["R"]).names


def test_a_failed_run_leaves_no_tracks_file(tmp_path):
    from truebox.generator.extract.pipeline import run_extract
    from truebox.generator.spec import load_spec

    rng = np.random.default_rng(14)
    plate = textured(rng, PLATE[1], PLATE[0])
    spec_path = write_capture(tmp_path, [_bgr(plate) for _ in range(10)], _bgr(plate))
    video = spec_path.parent / "drone.mp4"
    video.write_bytes(video.read_bytes()[:600])  # cut the file: decoding fails part-way
    out = tmp_path / "out"
    with pytest.raises(Exception):
        run_extract(load_spec(spec_path), out, progress=False)
    assert not (out / "tracks.parquet").exists()
    assert not [p for p in out.glob("*") if p.name.endswith(".tmp")]


def test_cli_reports_a_bad_spec(tmp_path, capsys):
    from truebox.generator.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x"}')
    assert main(["extract", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "drone" in capsys.readouterr().err


def test_warmup_rows_take_the_first_confident_motion_and_the_settled_angle():
    """Rows measured before the template existed are back-filled; truncated or long lead-ins are kept.

    The centre follows the line of the first confident rows back; the angle is their
    median, not their trend: a new template's first angles settle while it is learned.
    """
    from truebox.generator.extract.pipeline import backfill_warmup

    t = np.arange(20) / 30.0
    centre = np.stack([100.0 + 150.0 * t, 50.0 - 30.0 * t], axis=1)
    heading = 0.2  # drives straight
    settle = np.r_[0.0, 0.0, -0.04 * np.exp(-np.arange(18) / 2.0)]  # the first aligned angles settle onto the heading
    noisy_c, noisy_a = centre.copy(), heading + settle
    noisy_c[:2] += [12.0, -5.0]  # the shadowed coarse box of the first two frames
    noisy_a[:2] += 0.05
    score = np.r_[0.0, 0.0, np.full(18, 0.95)]
    ids = np.ones(20, int)
    c, a = backfill_warmup(t, ids, noisy_c, noisy_a, score, np.zeros(20, bool))
    np.testing.assert_allclose(c, centre, atol=1e-9)
    np.testing.assert_allclose(a[2:], noisy_a[2:])  # measured rows are kept
    np.testing.assert_allclose(a[:2], np.median(noisy_a[2:10]))
    assert np.all(np.abs(a[:2] - heading) < 0.01)
    # the line through the settling angles, carried back, would be several times further off
    slope, start = np.polyfit(t[2:10], noisy_a[2:10], 1)
    assert np.all(np.abs(slope * t[:2] + start - heading) > 3 * np.abs(a[:2] - heading))
    # An entering (truncated) lead-in is left as measured.
    trunc = np.zeros(20, bool)
    trunc[:2] = True
    c, a = backfill_warmup(t, ids, noisy_c, noisy_a, score, trunc)
    np.testing.assert_allclose(c, noisy_c)
    np.testing.assert_allclose(a, noisy_a)


def _motion_rows(centres: np.ndarray, angles: np.ndarray, length_px: float = 120.0, width_px: float = 36.0) -> list[list]:
    """Rows as track_frames stores them (frame, time, centre, template angle, length, width, score, ...)."""
    return [[k, k / 30.0, c, float(a), length_px, width_px, 0.95, False, False, True] for k, (c, a) in enumerate(zip(centres, angles))]


def test_a_creeping_vehicle_gives_its_axis_from_chords_a_quarter_of_its_length_long():
    """0.6 px a frame: ten frames move it less than a fifth of its width, yet it crosses 30 px in 50."""
    from truebox.generator.extract.pipeline import _axis_from_motion

    rng = np.random.default_rng(3)
    tilt = np.deg2rad(1.0)  # the template sits 1 deg off the body
    n, heading = 120, 0.4
    s = 0.6 * np.arange(n)
    centres = np.stack([300 + s * np.cos(heading), 200 + s * np.sin(heading)], axis=1) + rng.normal(0, 0.05, (n, 2))
    angles = heading - tilt + rng.normal(0, np.deg2rad(0.03), n)
    axis = _axis_from_motion(_motion_rows(centres, angles), np.ones(n, bool))
    assert axis is not None
    assert abs(np.rad2deg(axis - tilt)) < 0.1


def test_a_slow_vehicle_on_a_curve_gives_no_axis_from_its_motion():
    """Its centre slips off the axis by its distance to the rear axle times the curvature (here 0.76 deg)."""
    from truebox.generator.extract.pipeline import _axis_from_motion

    n, radius, ahead = 120, 3000.0, 40.0  # px; the centre rides 40 px ahead of the rear axle
    phi = 1.0 * np.arange(n) / radius  # the rear axle moves 1 px a frame round the circle
    heading = phi + np.pi / 2
    rear = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=1) - [radius - 300.0, -200.0]
    centres = rear + ahead * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    # ten frames turn it by 0.19 deg only, yet the centre moves 0.76 deg off the body's axis
    assert np.rad2deg(10.0 / radius) < 0.5
    assert _axis_from_motion(_motion_rows(centres, heading), np.ones(n, bool)) is None


def test_an_entering_vehicle_does_not_jump_where_its_template_takes_over():
    """Its truncated first rows are anchored on a blob that took in the shadow ahead: they join the aligned rows."""
    from truebox.generator.extract.pipeline import _join_truncated_runs

    t = np.arange(40) / 30.0
    true = np.stack([100.0 + 240.0 * t, 200.0 - 12.0 * t], axis=1)  # 8 px a frame
    truncated = np.arange(40) < 15
    templated = ~truncated
    measured = true + np.where(truncated[:, None], [46.0, 3.0], 0.0)  # anchored 46 px ahead, 3 px aside
    joined = _join_truncated_runs(t, measured, templated, truncated)
    np.testing.assert_allclose(joined, true, atol=1e-6)
    # a vehicle leaving: the run after the aligned rows
    leaving = true + np.where(~truncated[::-1, None], 0.0, [-20.0, 0.0])
    np.testing.assert_allclose(_join_truncated_runs(t, leaving, truncated[::-1] == 0, truncated[::-1]), true, atol=1e-6)
    # with fewer than 3 aligned rows beside it, a run stays as anchored
    few = np.arange(40) < 38
    np.testing.assert_array_equal(_join_truncated_runs(t, measured, ~few, few), measured)


def _pieces(specs, n=20):
    """PlateTracks of rigid boxes moving along +u at 3 px a frame: specs = [(track_id, offset_along, offset_across, L, W, angle_extra)]."""
    from truebox.generator.extract.pipeline import PlateTracks

    rows = []
    for k in range(n):
        for tid, da, dc, L, W, extra in specs:
            rows.append((k, k / 30.0, tid, [100.0 + 3.0 * k + da, 200.0 + dc], extra, L, W))
    rows.sort(key=lambda r: (r[0], r[2]))
    m = len(rows)
    return PlateTracks(
        frame=np.array([r[0] for r in rows]), time_s=np.array([r[1] for r in rows]), track_id=np.array([r[2] for r in rows]),
        center_px=np.array([r[3] for r in rows], float), angle_rad=np.array([r[4] for r in rows], float),
        length_px=np.array([r[5] for r in rows], float), width_px=np.array([r[6] for r in rows], float),
        score=np.ones(m), truncated=np.zeros(m, bool), occluded=np.zeros(m, bool), front_known=np.ones(m, bool), plate_size=(640, 480),
    )  # fmt: skip


def test_pieces_of_one_truck_become_one_track_but_two_vehicles_do_not():
    from truebox.generator.extract.pipeline import merge_rigid_pieces

    # a 90 px trailer and, touching its front, a 30 x 31 px cab whose axis came out across
    truck = _pieces([(1, 0.0, 0.0, 90.0, 30.0, 0.0), (2, 60.5, 0.0, 31.0, 30.0, np.pi / 2)])
    out = merge_rigid_pieces(truck, max_length_px=200.0)
    assert set(out.track_id.tolist()) == {1}
    assert np.allclose(out.length_px, 120.5) and np.allclose(out.width_px, 31.0)  # the cab is 31 px across the truck
    k0 = out.frame == 0
    assert np.allclose(out.center_px[k0][0], [100.0 + (76.0 - 45.0) / 2.0, 200.0], atol=0.3)  # union of [-45, 45] and [45, 76]
    assert np.allclose(out.angle_rad, 0.0)
    # two cars nose to tail with a 12 px gap, and two side by side: vehicles, not pieces
    follow = merge_rigid_pieces(_pieces([(1, 0.0, 0.0, 50.0, 20.0, 0.0), (2, 62.0, 0.0, 50.0, 20.0, 0.0)]), max_length_px=200.0)
    assert set(follow.track_id.tolist()) == {1, 2}
    side = merge_rigid_pieces(_pieces([(1, 0.0, 0.0, 50.0, 20.0, 0.0), (2, 0.0, 21.0, 50.0, 20.0, 0.0)]), max_length_px=200.0)
    assert set(side.track_id.tolist()) == {1, 2}
    # too long together for any class
    assert set(merge_rigid_pieces(truck, max_length_px=100.0).track_id.tolist()) == {1, 2}


def test_three_pieces_of_one_vehicle_keep_every_row():
    from truebox.generator.extract.pipeline import merge_rigid_pieces

    # three pieces end to end: the middle one joins the rear one first, then meets a front piece
    # with a clearer axis than its own, which must not take the middle one away from the rear one
    parts = _pieces([(1, 0.0, 0.0, 40.0, 30.0, 0.0), (2, -38.0, 0.0, 36.0, 30.0, 0.0), (3, 50.0, 0.0, 60.0, 30.0, 0.0)])
    out = merge_rigid_pieces(parts, max_length_px=300.0)
    assert len(out) == 20 * len(set(out.track_id.tolist()))  # one row per frame and track: no piece's rows lost
    assert out.length_px.max() <= 136.0 + 1e-9
    assert set(np.round(out.length_px, 6).tolist()) <= {136.0, 76.0, 60.0, 40.0, 36.0}


class _CroppedView:
    """A lazy plate image over a whole array that records which rectangles were asked for."""

    def __init__(self, image: np.ndarray, asked: list):
        self.image, self.shape, self.asked = image, image.shape, asked

    def region(self, box):
        self.asked.append(tuple(int(x) for x in box))
        x0, y0, x1, y1 = box
        return self.image[y0:y1, x0:x1]


def test_a_lazy_plate_image_gives_the_same_tracks_reading_only_around_the_vehicles():
    """Fitting from a plate image resampled only where the fitter reads equals fitting from the whole image."""
    frames, _, _ = touching_cars(1.5)
    background = _bgr(textured(np.random.default_rng(6), PLATE[1], PLATE[0]))  # colour: the shadow test reads colour too
    whole = [FrameInput(f.frame, f.time_s, _bgr(f.image), f.blobs, background=background) for f in frames]
    asked: list = []
    lazy = [FrameInput(f.frame, f.time_s, _CroppedView(f.image, asked), f.blobs, background=background) for f in whole]
    p_whole, p_lazy = track_frames(whole), track_frames(lazy)
    assert len(p_whole) > 40
    for name in ("frame", "track_id", "center_px", "angle_rad", "length_px", "width_px", "score", "truncated", "occluded"):
        np.testing.assert_array_equal(getattr(p_lazy, name), getattr(p_whole, name), err_msg=name)
    area = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in asked) / (len(frames) * PLATE[0] * PLATE[1])
    assert 0.0 < area < 0.5  # two cars on a 32 x 20 m plate: most of it is never resampled


def _late_car(missed: int, start: float = 0.2):
    """A car driving in view from ``start`` whose blobs are dropped before frame ``missed``: frames, truth, canopy, first frame in view."""
    rng = np.random.default_rng(11)
    L, Wd = 4.4, 1.8
    spr = vehicle_sprite(rng, L * PX_PER_M, Wd * PX_PER_M, 200)
    pose = straight(120, 180, np.deg2rad(8.0), 150.0, t_start=start)
    frames, truth, canopy = render_scene([Actor(spr, L, Wd, pose)], 1.5, seed=12)
    frames = [FrameInput(f.frame, f.time_s, f.image, Blobs.empty(f.frame, f.time_s)) if f.frame < missed else f for f in frames]
    return frames, truth, canopy, min(int(r[0]) for r in truth)


def test_frames_before_a_track_is_found_are_aligned_back_with_its_template():
    """A car the detector misses on its first frames in view (as beside its shadow at the edge) is found there too.

    The car drives in from t = 0.2 s; its blobs are dropped up to frame 12. Its template,
    cut later, is aligned back over the kept frames: rows appear on the missed frames,
    where the car was, and on none before it came (the rewind stops on the empty plate).
    """
    missed = 12
    frames, truth, canopy, first_in_view = _late_car(missed)

    no_rewind = track_frames(frames, rewind_frames=0)
    assert no_rewind.frame.min() >= missed

    plate, table = extract(frames)
    rows = table[T.FRAME].to_numpy()
    assert rows.min() == first_in_view  # back to the car's first frame, and not before it
    back = rows < missed
    assert back.sum() == missed - first_in_view
    assert (table[T.CONFIDENCE].to_numpy()[back] > 0.8).all()  # aligned rows, not blob rectangles
    res = score(table, truth, canopy)
    assert_good(res, 1, pos_m=0.03, yaw_deg=0.3)
    assert res["total"] == len(truth) and res["recall"] == 1.0


def test_the_rewind_stops_where_another_track_holds_the_place():
    """``OrientedBoxFitter.rewind`` ends at the first frame its ``stop`` names; the rows store answers it."""
    from truebox.generator.extract.fit import OrientedBoxFitter
    from truebox.generator.extract.pipeline import _Rows

    frames, truth = _late_car(missed=12)[:2]
    fitter = OrientedBoxFitter()
    plate = track_frames(frames, fitter=fitter, rewind_frames=0)
    (tid,) = fitter._templates
    first = np.argmin(plate.frame)
    history = [(plate.time_s[first], plate.center_px[first], plate.angle_rad[first])]
    earlier = [(f.time_s, f.image, None) for f in reversed(frames[: plate.frame[first]])]
    full = fitter.rewind(tid, history, earlier, velocity_pxps=150.0 * np.array([np.cos(np.deg2rad(8.0)), np.sin(np.deg2rad(8.0))]))
    assert len(full) >= 5
    for i, c, a, score, occluded, truncated in full:
        f = plate.frame[first] - 1 - i
        u, v = truth[truth[:, 0] == f][0, 3:5]
        assert np.hypot(c[0] - u, c[1] - v) < 1.5 and score > 0.8 and not occluded
    held = fitter.rewind(tid, history, earlier, velocity_pxps=None, stop=lambda i, c: i == 3)
    assert [r[0] for r in held] == [0, 1, 2]

    store = _Rows()
    store.at_frame[7] = [(1, np.array([100.0, 50.0])), (2, np.array([300.0, 50.0]))]
    store.confirmed.add(1)
    assert store.held_by_other(3, 7, np.array([104.0, 52.0]), 18.0, ended=set())
    assert store.held_by_other(3, 7, np.array([104.0, 52.0]), 18.0, ended={1})  # confirmed: still reported
    assert not store.held_by_other(1, 7, np.array([104.0, 52.0]), 18.0, ended=set())  # its own row
    assert not store.held_by_other(3, 7, np.array([296.0, 50.0]), 18.0, ended={2})  # dropped, never confirmed
    assert not store.held_by_other(3, 8, np.array([104.0, 52.0]), 18.0, ended=set())
