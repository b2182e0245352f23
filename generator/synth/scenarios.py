"""Scenario presets and the scenes they build.

A :class:`ScenarioConfig` is a frozen, named preset (``scenario_config("mcity")``);
``build_scene(config, rng)`` turns it into a :class:`Scene`: the plate, its
ground map, the moving vehicles with analytic trajectories, the parked ones,
trees, distractors and where the roadside camera stands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from truebox.generator.geometry import box_corners
from truebox.generator.synth.motion import BicycleTrajectory, Ramp, SplineTrajectory
from truebox.generator.synth.textures import RoadLayout, TreeSpec

__all__ = [
    "ScenarioConfig",
    "SynthVehicle",
    "Pedestrian",
    "Scene",
    "SCENARIOS",
    "CLASS_SIZES",
    "scenario_config",
    "build_scene",
]

# class -> (length range m, width range m, height m, rear axle as a fraction of length behind C)
CLASS_SIZES: dict[str, tuple[tuple[float, float], tuple[float, float], float, float]] = {
    "car": ((4.2, 4.9), (1.75, 1.9), 1.5, 0.30),
    "van": ((5.0, 5.9), (1.95, 2.1), 2.2, 0.28),
    "truck": ((8.0, 10.5), (2.45, 2.6), 3.5, 0.21),
    "bus": ((11.0, 12.5), (2.5, 2.55), 3.1, 0.25),
}
SPEC_CLASSES = {
    "car": {"max_length_m": 6.0, "height_m": 1.5},
    "van": {"max_length_m": 7.5, "height_m": 2.2},
    "truck": {"max_length_m": 20.0, "height_m": 3.5},
    "bus": {"max_length_m": 20.0, "height_m": 3.1, "min_length_m": 8.0},
}


@dataclass(frozen=True)
class ScenarioConfig:
    """A named scenario preset; every field can be overridden.

    Attributes:
        name: ``mcity``, ``random`` or ``replay``.
        size: plate and drone frame ``(width, height)`` pixels.
        gsd_m: metres per plate pixel at the plate centre.
        seconds: capture length.
        fps: drone frame rate.
        reference_points: named offsets along the body axis from C (m, + ahead).
        n_vehicles: moving vehicles (``random``).
        clip: VCI-DUT clip name (``replay``).
        start_s: scenario time at which the capture starts (for replay: time into the clip).
        misclick: add one ~30 px mis-click to the roadside correspondences.
        roadside_size: roadside ``(width, height)``; roadside_fps its frame rate.
        standstill_speed_mps: heading and slip are NaN below this speed.
        relief_altitude_m: drone altitude for relief displacement (tall bodies lean away
            from the nadir, their roofs drawn where a camera at that height sees them;
            the truth stays the ground footprint). None: an orthographic top view.
        crf, preset: x264 settings.
    """

    name: str
    size: tuple[int, int] = (3840, 2160)
    gsd_m: float = 0.0275
    seconds: float = 12.0
    fps: float = 60.0
    reference_points: dict[str, float] = field(default_factory=lambda: {"T": 3.49, "R": -2.21})
    n_vehicles: int = 8
    clip: str = "intersection_04"
    start_s: float | None = None
    misclick: bool = True
    roadside_size: tuple[int, int] = (1280, 720)
    roadside_fps: float = 30.0
    standstill_speed_mps: float = 0.2
    relief_altitude_m: float | None = None
    crf: int = 18
    preset: str = "medium"

    def with_size(self, size: tuple[int, int] | None, gsd_m: float | None) -> "ScenarioConfig":
        """Same ground extent at another resolution: give a size, a gsd, or both."""
        if size is None and gsd_m is None:
            return self
        if gsd_m is not None and not gsd_m > 0:
            raise ValueError(f"gsd: expected a positive number of metres per pixel, got {gsd_m}")
        if size is not None and (len(size) != 2 or any(int(x) != x or x <= 0 for x in size)):
            raise ValueError(f"size: expected (width, height) in whole pixels, got {size!r}")
        extent = (self.size[0] * self.gsd_m, self.size[1] * self.gsd_m)
        if size is not None and gsd_m is None:
            gsd_m = extent[0] / size[0]
        if size is None:
            size = (int(round(extent[0] / gsd_m)), int(round(extent[1] / gsd_m)))
        size = (int(size[0]) // 2 * 2, int(size[1]) // 2 * 2)  # yuv420p needs even sizes
        if size[0] < 64 or size[1] < 64:
            raise ValueError(f"size: expected at least 64x64 pixels, got {size[0]}x{size[1]}")
        return dataclasses.replace(self, size=size, gsd_m=float(gsd_m))


SCENARIOS: dict[str, ScenarioConfig] = {
    "mcity": ScenarioConfig(name="mcity", seconds=12.0),
    "random": ScenarioConfig(name="random", seconds=10.0, reference_points={"F": 1.5, "R": -1.4}),
    "replay": ScenarioConfig(
        name="replay", size=(0, 0), gsd_m=0.0, seconds=10.0, fps=24000 / 1001,
        reference_points={"F": 1.5, "R": -1.4},
    ),  # fmt: skip
}


def scenario_config(name: str, **overrides) -> ScenarioConfig:
    """The named preset with ``overrides`` applied. ``replay:<clip>`` picks a clip."""
    base, _, clip = name.partition(":")
    if base not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: expected one of {', '.join(SCENARIOS)} (or replay:<clip>)")
    cfg = SCENARIOS[base]
    if clip:
        if base != "replay":
            raise ValueError(f"scenario {name!r}: only replay takes a ':<clip>' suffix")
        cfg = dataclasses.replace(cfg, clip=clip)
    unknown = set(overrides) - {f.name for f in dataclasses.fields(ScenarioConfig)}
    if unknown:
        raise ValueError(f"unknown scenario setting(s): {', '.join(sorted(unknown))}")
    return dataclasses.replace(cfg, **overrides)


@dataclass(frozen=True)
class SynthVehicle:
    """One vehicle with exact motion.

    Attributes:
        track_id: id in the truth table.
        cls: class name.
        length_m, width_m, height_m: box size.
        trajectory: analytic motion of the box centre.
        t_start, t_end: drone-clock interval in which it exists (None: always).
    """

    track_id: int
    cls: str
    length_m: float
    width_m: float
    height_m: float
    trajectory: BicycleTrajectory | SplineTrajectory
    t_start: float | None = None
    t_end: float | None = None

    def exists(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        ok = np.ones(t.shape, bool)
        if self.t_start is not None:
            ok &= t >= self.t_start - 1e-9
        if self.t_end is not None:
            ok &= t <= self.t_end + 1e-9
        return ok


@dataclass(frozen=True)
class Pedestrian:
    """A moving distractor (not in the truth): positions ``xy_m`` (k, 2) at times ``time_s`` (k,)."""

    time_s: np.ndarray
    xy_m: np.ndarray

    def position(self, t: float) -> np.ndarray | None:
        if t < self.time_s[0] or t > self.time_s[-1]:
            return None
        return np.array([np.interp(t, self.time_s, self.xy_m[:, 0]), np.interp(t, self.time_s, self.xy_m[:, 1])])


@dataclass(frozen=True)
class Scene:
    """Everything a capture is rendered from.

    Attributes:
        H_plate_from_ground: ``(3, 3)`` ground m -> plate px.
        layout: road layout to paint (None when ``plate_image`` is given).
        plate_image: a real background plate ``(H, W, 3)`` uint8 (replay).
        parked: static vehicles painted into the plate (not in the truth).
        camera_position_m, camera_target_m: roadside camera placement ``(3,)``.
        gps_track_id: the vehicle carrying the GPS receiver (None: no GPS).
    """

    config: ScenarioConfig
    H_plate_from_ground: np.ndarray
    vehicles: tuple[SynthVehicle, ...]
    layout: RoadLayout | None = None
    plate_image: np.ndarray | None = None
    trees: tuple[TreeSpec, ...] = ()
    parked: tuple[SynthVehicle, ...] = ()
    pedestrians: tuple[Pedestrian, ...] = ()
    camera_position_m: tuple[float, float, float] = (-25.0, -6.0, 7.0)
    camera_target_m: tuple[float, float, float] = (8.0, 0.0, 0.0)
    gps_track_id: int | None = None
    gps_point: str | None = None
    origin_lat_lon: tuple[float, float] = (42.2995, -83.6985)
    source: dict = field(default_factory=dict)


# -- geometry ----------------------------------------------------------------------


def plate_from_ground(size: tuple[int, int], gsd_m: float, centre_px: tuple[float, float], rotation_deg: float, perspective: float) -> np.ndarray:
    """A near-nadir plate: square pixels of ``gsd_m`` at ``centre_px``, rotated, with a slight perspective.

    ``perspective`` is the relative scale change from the centre to the plate edge.
    """
    s = 1.0 / gsd_m
    th = np.deg2rad(rotation_deg)
    c, si = np.cos(th), np.sin(th)
    half_extent = 0.5 * size[0] * gsd_m
    p = perspective / half_extent
    A = np.array([[s * c, -s * si, 0.0], [-s * si, -s * c, 0.0], [0.0, 0.0, 1.0]])
    P = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [p * 0.8, p * 0.6, 1.0]])
    T = np.array([[1.0, 0.0, centre_px[0]], [0.0, 1.0, centre_px[1]], [0.0, 0.0, 1.0]])
    H = T @ A @ P
    return H / H[2, 2]


def _speed_profile(v0: float, events: list[tuple[float, float, float]]) -> tuple[Ramp, ...]:
    """Ramps from (start_s, duration_s, new_speed) events applied in order."""
    ramps, v = [], v0
    for start, dur, new in events:
        ramps.append(Ramp(start, dur, new - v))
        v = new
    return tuple(ramps)


def _turn_ramps(s_turn: float, angle_rad: float, radius_m: float, ramp_m: float) -> tuple[Ramp, ...]:
    """Curvature ramps for a turn of ``angle_rad`` (+ left) of radius ``radius_m`` starting at arc length ``s_turn``."""
    k = np.sign(angle_rad) / radius_m
    arc = abs(angle_rad) * radius_m
    return (Ramp(s_turn - ramp_m / 2, ramp_m, k), Ramp(s_turn + arc - ramp_m / 2, ramp_m, -k))


def _stop_events(v0: float, s0: float, s_stop: float, decel_s: float, hold_s: float, go_speed: float, go_s: float):
    """Events that bring a vehicle starting at arc length s0 with speed v0 to rest at s_stop, then drive off."""
    t1 = (s_stop - s0 - v0 * decel_s / 2.0) / v0
    if t1 < 0:
        raise ValueError("stop too close for this speed")
    events = [(t1, decel_s, 0.0)]
    if np.isfinite(hold_s):
        events.append((t1 + decel_s + hold_s, go_s, go_speed))
    return events


# -- mcity -----------------------------------------------------------------------


def _build_mcity(cfg: ScenarioConfig, rng: np.random.Generator) -> Scene:
    w, h = cfg.size
    H = plate_from_ground(cfg.size, cfg.gsd_m, (0.52 * w, 0.47 * h), rotation_deg=2.0, perspective=0.012)
    layout = RoadLayout(lanes=1, lane_m=3.6, shoulder_m=2.6, sidewalk_m=3.0, corner_radius_m=7.0, stop_line_m=12.0)
    lane = layout.lane_m / 2.0
    # the truck: westbound on the north half (y = +lane), left turn to the south (x = -lane)
    L, W = 10.5, 2.6
    rear = -2.21  # R 2.21 m behind C (the paper's truck)
    radius, ramp = 11.5, 5.0
    turn_x0 = radius - lane + 0.5  # path x where the turn starts (heading west)
    start_x = 44.0 + rng.uniform(-1.0, 1.0)
    s_turn = start_x - turn_x0
    v0 = 7.0 + rng.uniform(-0.3, 0.3)
    speed = _speed_profile(v0, [(1.5, 2.5, 4.0), (5.6, 3.0, 6.5)])
    truck = SynthVehicle(
        track_id=1, cls="truck", length_m=L, width_m=W, height_m=3.5,
        trajectory=BicycleTrajectory(
            start_xy_m=(start_x, lane), start_yaw_rad=np.pi, start_s_m=0.0, speed_mps=v0,
            speed_ramps=speed, curvature_ramps=_turn_ramps(s_turn, np.pi / 2, radius, ramp), rear_axle_m=rear,
        ),
    )  # fmt: skip
    # the standing car with the camera, eastbound at the west side
    car = SynthVehicle(
        track_id=2, cls="car", length_m=4.6, width_m=1.85, height_m=1.5,
        trajectory=BicycleTrajectory((-19.5, -lane), 0.0, 0.0, 0.0, (), (), -1.38),
    )  # fmt: skip
    parked = tuple(
        SynthVehicle(100 + i, "car", float(rng.uniform(4.3, 4.8)), 1.8, 1.5, BicycleTrajectory((x, y), yaw, 0.0, 0.0, (), (), -1.3))
        for i, (x, y, yaw) in enumerate([(24.0, 5.0, np.pi), (30.5, 5.1, np.pi), (-5.3, 22.0, -np.pi / 2)])
    )
    trees = (
        TreeSpec(-6.3, -21.0, 4.5),  # overhangs the southbound exit lane: partial occlusion of the truck
        TreeSpec(17.0, 12.5, 4.0),
        TreeSpec(-20.0, 13.0, 4.5),
        TreeSpec(36.0, -12.0, 3.5),
        TreeSpec(15.5, -18.0, 3.8),
    )
    return Scene(
        config=cfg, H_plate_from_ground=H, vehicles=(truck, car), layout=layout, trees=trees, parked=parked,
        camera_position_m=(-27.0, -6.2, 7.0), camera_target_m=(6.0, 1.5, 0.0), gps_track_id=1,
        gps_point="T" if "T" in cfg.reference_points else None, origin_lat_lon=(42.2995, -83.6985),
    )  # fmt: skip


# -- random ------------------------------------------------------------------------

_ARM_YAW = {"E": np.pi, "N": -np.pi / 2, "W": 0.0, "S": np.pi / 2}  # inbound heading from each arm


def _route(
    layout: RoadLayout, arm: str, lane_idx: int, turn: str, start_dist_m: float
) -> tuple[tuple[float, float], float, tuple[Ramp, ...], float]:
    """Start point, yaw, curvature ramps and stop-line arc length of an inbound route.

    Local frame: heading +X, the intersection centre at x = 0, lanes on the right
    (y < 0). ``start_dist_m``: distance of the rear axle from the centre at s = 0.
    """
    lw = layout.lane_m
    y_in = -(lane_idx + 0.5) * lw
    ramps: tuple[Ramp, ...] = ()
    if turn == "left":
        x_out = (lane_idx + 0.5) * lw
        radius = x_out - y_in + 2.0
        ramps = _turn_ramps(start_dist_m + (x_out - radius), np.pi / 2, radius, 3.0)
    elif turn == "right":
        x_out = -(lane_idx + 0.5) * lw
        radius = max(5.5, layout.corner_radius_m + layout.shoulder_m - 1.0 + (lane_idx + 0.5) * lw)
        ramps = _turn_ramps(start_dist_m + (x_out - radius) + 1.0, -np.pi / 2, radius, 3.0)
    yaw = _ARM_YAW[arm]
    c, s = np.cos(yaw), np.sin(yaw)
    lx, ly = -start_dist_m, y_in
    start = (c * lx - s * ly, s * lx + c * ly)
    s_line = start_dist_m - layout.stop_line_m  # arc length of R when R is on the stop line
    return start, yaw, ramps, s_line


def _build_random(cfg: ScenarioConfig, rng: np.random.Generator) -> Scene:
    w, h = cfg.size
    H = plate_from_ground(cfg.size, cfg.gsd_m, (rng.uniform(0.45, 0.55) * w, rng.uniform(0.45, 0.55) * h),
                          rotation_deg=rng.uniform(-4, 4), perspective=rng.uniform(0.0, 0.015))  # fmt: skip
    layout = RoadLayout(
        lanes=2, lane_m=float(rng.uniform(3.2, 3.7)), shoulder_m=float(rng.uniform(1.0, 2.5)), sidewalk_m=float(rng.uniform(2.0, 4.0)),
        corner_radius_m=float(rng.uniform(5.0, 9.0)), stop_line_m=float(rng.uniform(14.0, 16.0)),
        asphalt_grey=float(rng.uniform(70.0, 110.0)),
        grass_bgr=tuple(float(x) for x in rng.uniform([35, 70, 60], [70, 120, 110])),
    )  # fmt: skip
    half_x, half_y = 0.5 * w * cfg.gsd_m, 0.5 * h * cfg.gsd_m

    def extent(arm: str) -> float:  # distance from the centre to the plate edge along an arm
        return half_x if arm in ("E", "W") else half_y

    classes = ["car", "car", "car", "van", "truck", "bus"]
    vehicles: list[SynthVehicle] = []
    n = max(int(cfg.n_vehicles), 0)
    arms = ["E", "N", "W", "S"]
    tid = 1

    t_check = np.arange(-1.0, cfg.seconds + 1.0, 0.1)
    footprints: list[np.ndarray] = []

    def make(cls, arm, lane_idx, turn, dist, speed_fn) -> bool:
        """Add a vehicle unless its box would ever overlap another's (drivers do not collide)."""
        nonlocal tid
        (lo, hi), (wlo, whi), height, rear_frac = CLASS_SIZES[cls]
        L, W = float(rng.uniform(lo, hi)), float(rng.uniform(wlo, whi))
        rear = -rear_frac * L
        dist = dist(L, rear) if callable(dist) else dist
        start, yaw, ramps, s_line = _route(layout, arm, lane_idx, turn, dist)
        v0, events = speed_fn(s_line - (L / 2 - rear) - 0.8)  # R's arc length with the nose 0.8 m short of the line
        traj = BicycleTrajectory(start, float(yaw), 0.0, float(v0), _speed_profile(v0, events), ramps, rear)
        m = traj.motion(t_check)
        fp = box_corners(m.xy_m, m.yaw_rad, L + 1.0, W + 0.6)
        if any(_boxes_overlap(fp, other).any() for other in footprints):
            return False
        footprints.append(fp)
        vehicles.append(SynthVehicle(tid, cls, L, W, height, traj))
        tid += 1
        return True

    def cruise(v):
        return lambda s_stop: (v, [])

    order = [arms[i] for i in rng.permutation(4)]
    if n >= 2:  # two vehicles side by side, already in view
        arm = order[0]
        v = float(rng.uniform(6.0, 8.0))
        d = extent(arm) * float(rng.uniform(0.45, 0.7))
        make("car", arm, 0, "straight", d, cruise(v))
        make("car", arm, 1, str(rng.choice(["straight", "right"])), d + float(rng.uniform(-0.5, 0.5)), cruise(v))
    if n >= 3:  # waiting at the stop line, drives off late in the capture
        go = 0.6 * cfg.seconds
        for _ in range(12):
            if make("car", order[int(rng.integers(1, 4))], int(rng.integers(2)), str(rng.choice(["straight", "left", "right"])),
                    lambda L, rear: layout.stop_line_m + 0.8 + (L / 2 - rear), lambda s_stop: (0.0, [(go, 3.0, 6.0)])):  # fmt: skip
                break
    if n >= 4:  # creeping, then away
        for _ in range(12):
            if make("van", order[int(rng.integers(1, 4))], int(rng.integers(2)), str(rng.choice(["straight", "left"])),
                    layout.stop_line_m + float(rng.uniform(6.0, 12.0)), lambda s_stop: (0.6, [(0.5 * cfg.seconds, 2.5, 4.0)])):  # fmt: skip
                break
    attempts = 0
    while len(vehicles) < n and attempts < 20 * n:
        attempts += 1
        cls = classes[rng.integers(len(classes))]
        arm = arms[rng.integers(4)]
        lane_idx = int(rng.integers(2))
        turn = str(rng.choice(["straight", "left", "right"]))
        d = extent(arm) + float(rng.uniform(2.0, 30.0))  # enters the view
        v = float(rng.uniform(5.0, 10.0))
        if rng.random() < 0.4:
            hold = float(rng.uniform(0.5, 2.0))
            make(cls, arm, lane_idx, turn, d, lambda s_stop, v=v, hold=hold: (v, _stop_events(v, 0.0, max(s_stop, v * 1.5), 2.5, hold, v * 0.8, 2.5)))
        else:
            make(cls, arm, lane_idx, turn, d, cruise(v))
    trees = []
    for _ in range(int(rng.integers(3, 7))):  # canopies beside the road, some overhanging it
        sx, sy = rng.choice([-1.0, 1.0], 2)
        trees.append(TreeSpec(float(sx * rng.uniform(layout.half_road_m + 1.5, 0.9 * half_x)),
                              float(sy * rng.uniform(layout.half_road_m + 1.5, 0.9 * half_y)), float(rng.uniform(3.0, 5.5))))  # fmt: skip
    trees = tuple(trees)
    parked = ()
    cam_d = min(28.0, half_x * 0.9)
    return Scene(
        config=cfg, H_plate_from_ground=H, vehicles=tuple(vehicles), layout=layout, trees=trees, parked=parked,
        camera_position_m=(-cam_d, -layout.half_road_m - 2.0, 8.0), camera_target_m=(5.0, 0.0, 0.0),
        gps_track_id=1 if vehicles else None, gps_point=next(iter(cfg.reference_points), None),
    )  # fmt: skip


def _boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: boxes ``a[i]`` and ``b[i]`` (``(n, 4, 2)`` corners) intersect (separating axes)."""
    hit = np.ones(a.shape[0], bool)
    for box in (a, b):
        for i in (0, 1):
            axis = box[:, i + 1] - box[:, i]
            pa = np.einsum("nkj,nj->nk", a, axis)
            pb = np.einsum("nkj,nj->nk", b, axis)
            hit &= (pa.max(1) >= pb.min(1)) & (pb.max(1) >= pa.min(1))
    return hit


def build_scene(cfg: ScenarioConfig, rng: np.random.Generator, realdata: Path | None = None) -> Scene:
    """Build the scene of a preset; every random draw comes from ``rng``."""
    if cfg.name in ("mcity", "random"):
        scene = _build_mcity(cfg, rng) if cfg.name == "mcity" else _build_random(cfg, rng)
        if cfg.start_s:  # start the capture later in the scenario's story
            moved = tuple(dataclasses.replace(v, trajectory=v.trajectory.shifted(cfg.start_s)) for v in scene.vehicles)
            scene = dataclasses.replace(scene, vehicles=moved)
        return scene
    if cfg.name == "replay":
        from truebox.generator.synth.replay import build_replay_scene

        return build_replay_scene(cfg, rng, realdata)
    raise ValueError(f"unknown scenario {cfg.name!r}")
