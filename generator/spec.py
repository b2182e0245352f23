"""Capture spec v1: load a YAML or JSON file into frozen, typed config objects.

Every key is validated on load. An error names the file, the key path
(``roadside.correspondences[3]``) and what was expected; all problems found are
reported together. Paths are resolved relative to the spec file.

The JSON Schema in ``schemas/capture_spec.schema.json`` describes the same
document for editors; ``tests/generator/test_spec.py`` checks that the two agree.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "SpecError",
    "CaptureSpec",
    "DroneSpec",
    "GroundSpec",
    "VehicleClass",
    "VehiclesSpec",
    "RoadsideSpec",
    "GpsSpec",
    "KinematicsSpec",
    "load_spec",
    "parse_spec",
    "spec_hash",
    "SMOOTHERS",
]

SMOOTHERS = ("moving_average", "causal_moving_average", "savgol", "rts")
DEFAULT_CLASSES = {
    "car": {"max_length_m": 6.0, "height_m": 1.5},
    "truck": {"max_length_m": 20.0, "height_m": 3.5},
}


class SpecError(ValueError):
    """One or more problems in a capture spec; the message lists each with its key path."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: invalid capture spec:\n{lines}")


# -- config objects -----------------------------------------------------------


@dataclass(frozen=True)
class DroneSpec:
    video: Path
    background: Path | None  # None means "median": temporal median of the video
    roi: tuple[int, int, int, int] | None = None  # x, y, w, h in plate pixels

    @property
    def background_is_median(self) -> bool:
        return self.background is None


@dataclass(frozen=True)
class GroundSpec:
    """Plate px -> ground m: control points ``(n, 4)`` rows [u, v, X, Y], or a plain scale."""

    control_points: np.ndarray | None = None
    px_per_m: float | None = None
    origin_px: tuple[float, float] = (0.0, 0.0)
    max_residual_m: float = 0.25

    def ground_map(self, source: str = "ground"):
        """Build the GroundMap this section describes."""
        from truebox.generator.groundmap import GroundMap

        if self.control_points is not None:
            return GroundMap.from_control_points(self.control_points, self.max_residual_m, f"{source}.control_points")
        return GroundMap.from_scale(self.px_per_m, self.origin_px)


@dataclass(frozen=True)
class VehicleClass:
    max_length_m: float = 6.0
    height_m: float = 1.5
    min_length_m: float = 2.5
    min_width_m: float = 1.4
    max_width_m: float = 3.0


@dataclass(frozen=True)
class VehiclesSpec:
    reference_points: dict[str, float] = field(default_factory=dict)
    classes: dict[str, VehicleClass] = field(default_factory=dict)


@dataclass(frozen=True)
class RoadsideSpec:
    video: Path
    image_size: tuple[int, int]  # width, height
    intrinsics: dict[str, float] | None  # fx, fy, cx, cy; None: focal estimated (square pixels, centred, no distortion)
    distortion: tuple[float, ...]  # OpenCV k1, k2, p1, p2, k3 (or fisheye k1..k4)
    correspondences: np.ndarray  # (n, 4) rows [u_plate, v_plate, u_road, v_road], road in raw pixels
    time_offset_s: float = 0.0  # roadside time = drone time + offset
    fps: float | None = None
    fisheye: bool = False
    truth: Path | None = None  # synthetic captures: the true camera, for scoring

    @property
    def K(self) -> np.ndarray | None:
        """``(3, 3)`` camera matrix, or None when the intrinsics are to be estimated."""
        i = self.intrinsics
        if i is None:
            return None
        return np.array([[i["fx"], 0.0, i["cx"]], [0.0, i["fy"], i["cy"]], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class GpsSpec:
    file: Path
    point: str
    origin_lat: float
    origin_lon: float
    origin_alt: float = 0.0


@dataclass(frozen=True)
class KinematicsSpec:
    smoother: str = "moving_average"
    window: int | None = 21  # frames (the paper's 21-point centred average)
    window_s: float | None = None  # seconds; overrides window when given
    causal: bool = False
    polyorder: int = 2  # savgol
    standstill_speed_mps: float = 0.2  # heading/slip are NaN below this speed
    # rts: measurement noise (None: estimated per track) and process noise densities
    rts_position_noise_m: float | None = None
    rts_yaw_noise_rad: float | None = None
    rts_jerk_psd: float = 1.0  # (m/s^3)^2/Hz on d(a_lon)/dt
    rts_lat_accel_psd: float = 2e-4  # (m/s^2)^2/Hz on d(v_lat)/dt beyond the bicycle model
    rts_curvature_psd: float = 2e-5  # (1/m)^2 per metre travelled, curvature random walk


@dataclass(frozen=True)
class CaptureSpec:
    source: Path  # the spec file itself
    name: str
    drone: DroneSpec
    ground: GroundSpec
    vehicles: VehiclesSpec
    kinematics: KinematicsSpec
    fps: float | None = None
    roadside: RoadsideSpec | None = None
    gps: GpsSpec | None = None
    truth: Path | None = None  # synthetic captures: truth.parquet
    seed: int | None = None

    @property
    def root(self) -> Path:
        return self.source.parent

    def vehicle_class(self, name: str) -> VehicleClass:
        return self.vehicles.classes.get(name) or VehicleClass()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view (paths as strings, arrays as lists)."""

        def conv(x):
            if isinstance(x, Path):
                return str(x)
            if isinstance(x, np.ndarray):
                return x.tolist()
            if isinstance(x, dict):
                return {k: conv(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [conv(v) for v in x]
            return x

        return conv(asdict(self))


# -- validation ---------------------------------------------------------------


class _Checker:
    """Collects problems with their key paths while a spec is parsed."""

    def __init__(self, root: Path, check_files: bool):
        self.problems: list[str] = []
        self.root = root
        self.check_files = check_files

    def fail(self, path: str, msg: str) -> None:
        self.problems.append(f"{path}: {msg}")

    def mapping(self, value: Any, path: str, allowed: set[str], required: set[str] = frozenset()) -> dict | None:
        if not isinstance(value, dict):
            self.fail(path, f"expected a mapping, got {type(value).__name__}")
            return None
        for key in value:
            if key not in allowed:
                self.fail(_join(path, key), f"unknown key (expected one of: {', '.join(sorted(allowed))})")
        for key in sorted(required):
            if key not in value:
                self.fail(_join(path, key), "required key is missing")
        return value

    def number(self, value: Any, path: str, positive: bool = False, minimum: float | None = None) -> float | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(path, f"expected a finite number, got {value!r}")
            return None
        if positive and value <= 0:
            self.fail(path, f"expected a positive number, got {value!r}")
            return None
        if minimum is not None and value < minimum:
            self.fail(path, f"expected a number >= {minimum}, got {value!r}")
            return None
        return float(value)

    def integer(self, value: Any, path: str, minimum: int | None = None) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"expected an integer, got {value!r}")
            return None
        if minimum is not None and value < minimum:
            self.fail(path, f"expected an integer >= {minimum}, got {value!r}")
            return None
        return int(value)

    def string(self, value: Any, path: str) -> str | None:
        if not isinstance(value, str) or not value:
            self.fail(path, f"expected a non-empty string, got {value!r}")
            return None
        return value

    def boolean(self, value: Any, path: str) -> bool | None:
        if not isinstance(value, bool):
            self.fail(path, f"expected true or false, got {value!r}")
            return None
        return value

    def file(self, value: Any, path: str) -> Path | None:
        s = self.string(value, path)
        if s is None:
            return None
        p = (self.root / s).resolve() if not Path(s).is_absolute() else Path(s)
        if self.check_files and not p.is_file():
            self.fail(path, f"file does not exist: {p}")
        return p

    def rows(self, value: Any, path: str, width: int, min_rows: int) -> np.ndarray | None:
        if not isinstance(value, list):
            self.fail(path, f"expected a list of [{width} numbers] rows, got {type(value).__name__}")
            return None
        ok = True
        for i, row in enumerate(value):
            rp = f"{path}[{i}]"
            if not isinstance(row, list) or len(row) != width:
                self.fail(rp, f"expected a row of {width} numbers, got {row!r}")
                ok = False
                continue
            for j, x in enumerate(row):
                if self.number(x, f"{rp}[{j}]") is None:
                    ok = False
        if len(value) < min_rows:
            self.fail(path, f"expected at least {min_rows} rows, got {len(value)}")
            ok = False
        return np.asarray(value, dtype=np.float64) if ok else None

    def numbers(self, value: Any, path: str, length: int | tuple[int, ...]) -> tuple[float, ...] | None:
        lengths = (length,) if isinstance(length, int) else length
        if not isinstance(value, list) or len(value) not in lengths:
            want = " or ".join(str(n) for n in lengths)
            self.fail(path, f"expected a list of {want} numbers, got {value!r}")
            return None
        out = [self.number(x, f"{path}[{i}]") for i, x in enumerate(value)]
        return None if any(x is None for x in out) else tuple(out)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else str(key)


_TOP_KEYS = {"name", "fps", "drone", "ground", "vehicles", "roadside", "gps", "kinematics", "truth", "seed", "version"}


def _parse_drone(c: _Checker, raw: Any) -> DroneSpec | None:
    d = c.mapping(raw, "drone", {"video", "background", "roi"}, {"video", "background"})
    if d is None:
        return None
    video = c.file(d.get("video"), "drone.video") if "video" in d else None
    background = None
    bg = d.get("background")
    if bg is not None and bg != "median":
        background = c.file(bg, "drone.background")
    roi = None
    if "roi" in d:
        vals = c.numbers(d["roi"], "drone.roi", 4)
        if vals is not None:
            if any(v != int(v) for v in vals) or vals[2] <= 0 or vals[3] <= 0 or vals[0] < 0 or vals[1] < 0:
                c.fail("drone.roi", f"expected integer [x, y, w, h] with w, h > 0, got {d['roi']!r}")
            else:
                roi = tuple(int(v) for v in vals)
    return DroneSpec(video=video, background=background, roi=roi) if video is not None else None


def _parse_ground(c: _Checker, raw: Any) -> GroundSpec | None:
    g = c.mapping(raw, "ground", {"control_points", "px_per_m", "origin_px", "max_residual_m"})
    if g is None:
        return None
    if "control_points" not in g and "px_per_m" not in g:
        c.fail("ground", "expected control_points (>= 4 rows [u, v, X, Y]) or px_per_m")
        return None
    cp = c.rows(g["control_points"], "ground.control_points", 4, 4) if "control_points" in g else None
    scale = c.number(g["px_per_m"], "ground.px_per_m", positive=True) if "px_per_m" in g else None
    origin = c.numbers(g["origin_px"], "ground.origin_px", 2) if "origin_px" in g else (0.0, 0.0)
    max_res = c.number(g.get("max_residual_m", 0.25), "ground.max_residual_m", positive=True)
    return GroundSpec(control_points=cp, px_per_m=scale, origin_px=origin or (0.0, 0.0), max_residual_m=max_res or 0.25)


def _parse_vehicles(c: _Checker, raw: Any) -> VehiclesSpec:
    v = c.mapping(raw, "vehicles", {"reference_points", "classes"}) if raw is not None else {}
    if v is None:
        return VehiclesSpec(classes={k: VehicleClass(**x) for k, x in DEFAULT_CLASSES.items()})
    refs: dict[str, float] = {}
    rp = v.get("reference_points", {})
    if c.mapping(rp, "vehicles.reference_points", set(rp) if isinstance(rp, dict) else set()) is not None:
        for name, off in rp.items():
            path = f"vehicles.reference_points.{name}"
            if not isinstance(name, str) or not name.isidentifier() or name == "C":
                c.fail(path, "expected a point name made of letters, digits and _ (not 'C', the box centre)")
                continue
            val = c.number(off, path)
            if val is not None:
                refs[name] = val
    classes: dict[str, VehicleClass] = {k: VehicleClass(**x) for k, x in DEFAULT_CLASSES.items()}
    cl = v.get("classes", {})
    if c.mapping(cl, "vehicles.classes", set(cl) if isinstance(cl, dict) else set()) is not None:
        fields = {"max_length_m", "height_m", "min_length_m", "min_width_m", "max_width_m"}
        for name, body in cl.items():
            path = f"vehicles.classes.{name}"
            m = c.mapping(body, path, fields)
            if m is None:
                continue
            vals = {k: c.number(m[k], f"{path}.{k}", positive=True) for k in m if k in fields}
            if all(x is not None for x in vals.values()):
                base = asdict(classes.get(name, VehicleClass()))
                base.update(vals)
                classes[name] = VehicleClass(**base)
    return VehiclesSpec(reference_points=refs, classes=classes)


def _parse_roadside(c: _Checker, raw: Any) -> RoadsideSpec | None:
    keys = {"video", "image_size", "intrinsics", "distortion", "correspondences", "time_offset_s", "fps", "fisheye", "truth"}
    r = c.mapping(raw, "roadside", keys, {"video", "image_size", "correspondences"})
    if r is None:
        return None
    video = c.file(r["video"], "roadside.video") if "video" in r else None
    size = c.numbers(r["image_size"], "roadside.image_size", 2) if "image_size" in r else None
    if size is not None and (size[0] <= 0 or size[1] <= 0 or any(s != int(s) for s in size)):
        c.fail("roadside.image_size", f"expected positive integers [width, height], got {r['image_size']!r}")
        size = None
    intr = None
    if "intrinsics" in r:
        m = c.mapping(r["intrinsics"], "roadside.intrinsics", {"fx", "fy", "cx", "cy"}, {"fx", "fy", "cx", "cy"})
        if m is not None and all(k in m for k in ("fx", "fy", "cx", "cy")):
            vals = {k: c.number(m[k], f"roadside.intrinsics.{k}", positive=k in ("fx", "fy")) for k in ("fx", "fy", "cx", "cy")}
            intr = vals if all(x is not None for x in vals.values()) else None
    fisheye = c.boolean(r.get("fisheye", False), "roadside.fisheye") or False
    dist: tuple[float, ...] | None = (0.0, 0.0, 0.0, 0.0) if fisheye else (0.0, 0.0, 0.0, 0.0, 0.0)
    if "distortion" in r:
        dist = c.numbers(r["distortion"], "roadside.distortion", (4,) if fisheye else (4, 5, 8))
    if "intrinsics" not in r:
        # Distortion coefficients act on coordinates normalised by a focal length: without it they mean nothing.
        for key in ("distortion", "fisheye") if fisheye else ("distortion",):
            if key in r:
                c.fail(f"roadside.{key}", "needs roadside.intrinsics (lens distortion is relative to a focal length); "
                       "leave both out to estimate the focal length of a distortion-free camera")  # fmt: skip
    corr = c.rows(r["correspondences"], "roadside.correspondences", 4, 4) if "correspondences" in r else None
    if corr is not None and size is not None:
        w, h = size
        for i, (_, _, ur, vr) in enumerate(corr):
            if not (0 <= ur < w and 0 <= vr < h):
                c.fail(f"roadside.correspondences[{i}]", f"roadside pixel ({ur}, {vr}) is outside the {int(w)}x{int(h)} image")
    offset = c.number(r.get("time_offset_s", 0.0), "roadside.time_offset_s")
    fps = c.number(r["fps"], "roadside.fps", positive=True) if "fps" in r else None
    truth = c.file(r["truth"], "roadside.truth") if "truth" in r else None
    if any(x is None for x in (video, size, dist, corr, offset)) or (intr is None and "intrinsics" in r):
        return None
    return RoadsideSpec(
        video=video,
        image_size=(int(size[0]), int(size[1])),
        intrinsics=intr,
        distortion=tuple(dist),
        correspondences=corr,
        time_offset_s=offset,
        fps=fps,
        fisheye=fisheye,
        truth=truth,
    )


def _parse_gps(c: _Checker, raw: Any, refs: dict[str, float]) -> GpsSpec | None:
    g = c.mapping(raw, "gps", {"file", "point", "origin"}, {"file", "point", "origin"})
    if g is None:
        return None
    f = c.file(g["file"], "gps.file") if "file" in g else None
    point = c.string(g.get("point"), "gps.point") if "point" in g else None
    if point is not None and point != "C" and point not in refs:
        c.fail("gps.point", f"expected 'C' or a name from vehicles.reference_points ({', '.join(refs) or 'none'}), got {point!r}")
    o = c.mapping(g.get("origin"), "gps.origin", {"lat", "lon", "alt"}, {"lat", "lon"}) if "origin" in g else None
    lat = lon = None
    alt = 0.0
    if o is not None:
        lat = c.number(o["lat"], "gps.origin.lat") if "lat" in o else None
        lon = c.number(o["lon"], "gps.origin.lon") if "lon" in o else None
        if lat is not None and not -90 <= lat <= 90:
            c.fail("gps.origin.lat", f"expected a latitude in [-90, 90], got {lat}")
        if lon is not None and not -180 <= lon <= 180:
            c.fail("gps.origin.lon", f"expected a longitude in [-180, 180], got {lon}")
        alt = c.number(o.get("alt", 0.0), "gps.origin.alt") or 0.0
    if any(x is None for x in (f, point, lat, lon)):
        return None
    return GpsSpec(file=f, point=point, origin_lat=lat, origin_lon=lon, origin_alt=alt)


def _parse_kinematics(c: _Checker, raw: Any) -> KinematicsSpec:
    rts_keys = ("rts_position_noise_m", "rts_yaw_noise_rad", "rts_jerk_psd", "rts_lat_accel_psd", "rts_curvature_psd")
    keys = {"smoother", "window", "window_s", "causal", "polyorder", "standstill_speed_mps", *rts_keys}
    k = c.mapping(raw, "kinematics", keys) if raw is not None else {}
    if k is None:
        return KinematicsSpec()
    out: dict[str, Any] = {}
    if "smoother" in k:
        if k["smoother"] not in SMOOTHERS:
            c.fail("kinematics.smoother", f"expected one of {', '.join(SMOOTHERS)}, got {k['smoother']!r}")
        else:
            out["smoother"] = k["smoother"]
    if "window" in k:
        out["window"] = c.integer(k["window"], "kinematics.window", minimum=1)
    if "window_s" in k:
        out["window_s"] = c.number(k["window_s"], "kinematics.window_s", positive=True)
    if "causal" in k:
        out["causal"] = c.boolean(k["causal"], "kinematics.causal")
    if "polyorder" in k:
        out["polyorder"] = c.integer(k["polyorder"], "kinematics.polyorder", minimum=0)
    if "standstill_speed_mps" in k:
        out["standstill_speed_mps"] = c.number(k["standstill_speed_mps"], "kinematics.standstill_speed_mps", minimum=0)
    for key in rts_keys:
        if key in k:
            out[key] = c.number(k[key], f"kinematics.{key}", positive=True)
    return KinematicsSpec(**{key: val for key, val in out.items() if val is not None})


def parse_spec(raw: Any, source: Path | str, check_files: bool = True) -> CaptureSpec:
    """Validate an already-decoded spec document; ``source`` is the spec file (paths resolve against it)."""
    source = Path(source).resolve()
    c = _Checker(source.parent, check_files)
    top = c.mapping(raw, "", _TOP_KEYS, {"name", "drone", "ground"})
    if top is None:
        raise SpecError(str(source), c.problems)
    name = c.string(top.get("name"), "name") if "name" in top else None
    fps = c.number(top["fps"], "fps", positive=True) if "fps" in top else None
    if "version" in top and top["version"] not in (1, "1"):
        c.fail("version", f"expected 1, got {top['version']!r}")
    drone = _parse_drone(c, top["drone"]) if "drone" in top else None
    ground = _parse_ground(c, top["ground"]) if "ground" in top else None
    vehicles = _parse_vehicles(c, top.get("vehicles"))
    roadside = _parse_roadside(c, top["roadside"]) if "roadside" in top else None
    gps = _parse_gps(c, top["gps"], vehicles.reference_points) if "gps" in top else None
    kin = _parse_kinematics(c, top.get("kinematics"))
    truth = c.file(top["truth"], "truth") if "truth" in top else None
    seed = c.integer(top["seed"], "seed", minimum=0) if "seed" in top else None
    if c.problems:
        raise SpecError(str(source), c.problems)
    return CaptureSpec(
        source=source, name=name, drone=drone, ground=ground, vehicles=vehicles, kinematics=kin,
        fps=fps, roadside=roadside, gps=gps, truth=truth, seed=seed,
    )  # fmt: skip


def read_spec_document(path: Path | str) -> Any:
    """Decode a spec file (``.json``, ``.yaml`` or ``.yml``) without validating it."""
    p = Path(path)
    if not p.is_file():
        raise SpecError(str(p), ["spec file does not exist"])
    text = p.read_text(encoding="utf-8")
    try:
        if p.suffix.lower() == ".json":
            return json.loads(text)
        import yaml

        return yaml.safe_load(text)
    except (json.JSONDecodeError, Exception) as exc:  # yaml raises its own YAMLError tree
        raise SpecError(str(p), [f"cannot parse as {p.suffix.lstrip('.') or 'YAML'}: {exc}"]) from exc


def load_spec(path: Path | str, check_files: bool = True) -> CaptureSpec:
    """Load and validate a capture spec file. Raises SpecError listing every problem."""
    return parse_spec(read_spec_document(path), path, check_files=check_files)


def spec_hash(path: Path | str) -> str:
    """sha256 of the spec file's bytes (recorded in every output)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
