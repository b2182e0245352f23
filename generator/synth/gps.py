"""A 10 Hz GPS log at a reference point: white noise plus a slow drift, on a clock offset from the drone's."""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from truebox.generator.synth.motion import point_motion
from truebox.generator.synth.scenarios import SynthVehicle

__all__ = ["GpsNoise", "GpsLog", "simulate_gps", "write_gps_csv", "GPS_COLUMNS"]

GPS_COLUMNS = ("time_s", "lat", "lon", "speed_mps", "heading_deg", "fix")


@dataclass(frozen=True)
class GpsNoise:
    """Noise model: white position noise, a slow drift (random walk, metres), speed noise, clock offset."""

    rate_hz: float = 10.0
    sigma_m: float = 0.03
    drift_sigma_mps: float = 0.01  # random-walk rate of the drift
    offset_m: tuple[float, float] = (0.0, 0.0)  # constant bias of the drift, metres east / north
    sigma_speed_mps: float = 0.05
    sigma_heading_deg: float = 0.3
    clock_offset_s: float = 0.0  # GPS time = drone time + offset


@dataclass(frozen=True)
class GpsLog:
    """Rows of the log and the truth of its errors.

    Attributes:
        time_s: ``(n,)`` GPS clock.
        lat, lon: ``(n,)`` degrees.
        speed_mps, heading_deg: ``(n,)``; heading clockwise from north (NaN at standstill).
        fix: ``(n,)`` int (4: RTK fixed).
        drift_m: ``(n, 2)`` the slow error added (east, north), metres.
        true_xy_m: ``(n, 2)`` the point's true ground position.
    """

    time_s: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed_mps: np.ndarray
    heading_deg: np.ndarray
    fix: np.ndarray
    drift_m: np.ndarray
    true_xy_m: np.ndarray


def simulate_gps(
    rng: np.random.Generator,
    vehicle: SynthVehicle,
    offset_m: float,
    seconds: float,
    origin_lat_lon: tuple[float, float],
    noise: GpsNoise,
) -> GpsLog:
    """Sample the GPS at the point ``offset_m`` ahead of C over the drone clock ``[0, seconds]``."""
    import pymap3d

    gps_t = np.arange(np.ceil(noise.clock_offset_s * noise.rate_hz), np.floor((seconds + noise.clock_offset_s) * noise.rate_hz) + 1) / noise.rate_hz
    drone_t = gps_t - noise.clock_offset_s
    live = vehicle.exists(drone_t)  # a replayed vehicle logs only while it is tracked
    gps_t, drone_t = gps_t[live], drone_t[live]
    m = vehicle.trajectory.motion(drone_t)
    p = point_motion(m, offset_m, standstill_speed_mps=0.2)
    n = drone_t.shape[0]
    walk = np.cumsum(rng.standard_normal((n, 2)) * noise.drift_sigma_mps / np.sqrt(noise.rate_hz), axis=0)
    drift = walk + np.asarray(noise.offset_m)
    xy = p.xy_m + drift + rng.standard_normal((n, 2)) * noise.sigma_m
    lat, lon, _ = pymap3d.enu2geodetic(xy[:, 0], xy[:, 1], np.zeros(n), origin_lat_lon[0], origin_lat_lon[1], 0.0)
    speed = np.abs(p.speed_mps + rng.standard_normal(n) * noise.sigma_speed_mps)
    # course over ground: noisier at low speed, undefined at standstill
    course_noise = rng.standard_normal(n) * noise.sigma_heading_deg * np.maximum(1.0, 2.0 / np.maximum(p.speed_mps, 1e-3))
    heading = np.where(np.isfinite(p.heading_rad), np.mod(90.0 - np.rad2deg(p.heading_rad) + course_noise, 360.0), np.nan)
    return GpsLog(gps_t, np.asarray(lat), np.asarray(lon), speed, heading, np.full(n, 4, np.int64), drift, p.xy_m)


def write_gps_csv(log: GpsLog, path: Path) -> None:
    """Write ``time_s, lat, lon, speed_mps, heading_deg, fix`` (atomic)."""
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(GPS_COLUMNS)
    for i in range(log.time_s.shape[0]):
        hd = "" if not np.isfinite(log.heading_deg[i]) else f"{log.heading_deg[i]:.3f}"
        wr.writerow([f"{round(float(log.time_s[i]), 3) + 0.0:.3f}", f"{log.lat[i]:.9f}", f"{log.lon[i]:.9f}", f"{log.speed_mps[i]:.3f}", hd, int(log.fix[i])])
    tmp = Path(path).with_name(f".{Path(path).name}.part")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)
