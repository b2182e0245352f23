"""Synthetic GPS logs with known clock offset, drift and noise (for tests and benchmarks).

A receiver at a vehicle point is sampled at ``rate_hz`` on its own clock
(``gps_time = drone_time - offset_s``); its position is the true one plus a
slow drift (a constant bias plus a few random sinusoids with periods of
``drift_period_s`` and longer) and white noise; the speed and course come from
the true motion plus white noise, as a Doppler receiver reports them.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from truebox.generator.gps.io import GpsTrack

__all__ = ["SimulatedGps", "simulate_gps_log", "write_gps_csv"]


@dataclass(frozen=True)
class SimulatedGps:
    """A simulated log and its truth.

    Attributes:
        track: the log (GPS clock).
        offset_s: ``drone_time = gps_time + offset_s``.
        true_xy_m: ``(m, 2)`` true antenna position at each fix, local ENU.
        drift_m, noise_m: ``(m, 2)`` the two error parts added to it.
    """

    track: GpsTrack
    offset_s: float
    true_xy_m: np.ndarray
    drift_m: np.ndarray
    noise_m: np.ndarray


def simulate_gps_log(
    time_s: np.ndarray,
    xy_m: np.ndarray,
    *,
    origin: tuple[float, float],
    rng: np.random.Generator,
    offset_s: float = 0.0,
    rate_hz: float = 10.0,
    noise_m: float = 0.3,
    drift_m: float = 2.0,
    drift_period_s: float = 60.0,
    speed_noise_mps: float = 0.05,
    course_noise_deg: float = 1.0,
) -> SimulatedGps:
    """Sample a GPS log of a point moving along ``xy_m (n, 2)`` at drone times ``time_s (n,)``.

    Args:
        origin: ``(lat, lon)`` of the local frame. rng: the only randomness.
        offset_s: clock offset to build in. rate_hz: fix rate.
        noise_m: white position noise std per axis. drift_m: drift scale
            (bias std and sinusoid amplitude per axis). drift_period_s: the
            shortest drift period.
    """
    import pymap3d

    t = np.asarray(time_s, float)
    xy = np.asarray(xy_m, float)
    t_gps = np.arange(t[0] - offset_s + rng.uniform(0, 1 / rate_hz), t[-1] - offset_s, 1.0 / rate_hz)
    td = t_gps + offset_s
    true = np.stack([np.interp(td, t, xy[:, 0]), np.interp(td, t, xy[:, 1])], axis=1)
    vx, vy = np.gradient(xy[:, 0], t), np.gradient(xy[:, 1], t)
    v = np.stack([np.interp(td, t, vx), np.interp(td, t, vy)], axis=1)
    drift = rng.normal(0, drift_m, 2)[None, :] + np.zeros((td.size, 2))
    for _ in range(3):
        period = drift_period_s * rng.uniform(1.0, 3.0)
        phase = rng.uniform(0, 2 * np.pi, 2)
        drift += drift_m * rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * td[:, None] / period + phase[None, :])
    noise = rng.normal(0, noise_m, (td.size, 2))
    meas = true + drift + noise
    lat, lon, _ = pymap3d.enu2geodetic(meas[:, 0], meas[:, 1], 0.0, origin[0], origin[1], 0.0)
    speed = np.abs(np.hypot(v[:, 0], v[:, 1]) + rng.normal(0, speed_noise_mps, td.size))
    heading = np.arctan2(v[:, 1], v[:, 0]) + np.deg2rad(rng.normal(0, course_noise_deg, td.size))
    heading = np.where(speed > 0.3, np.mod(heading + np.pi, 2 * np.pi) - np.pi, np.nan)
    track = GpsTrack(
        time_s=t_gps, lat_deg=np.asarray(lat, float), lon_deg=np.asarray(lon, float), alt_m=np.zeros(td.size),
        speed_mps=speed, heading_rad=heading, fix_quality=np.ones(td.size, int), source="simulated",
    )  # fmt: skip
    return SimulatedGps(track=track, offset_s=float(offset_s), true_xy_m=true, drift_m=drift, noise_m=noise)


def write_gps_csv(track: GpsTrack, path: str | Path) -> Path:
    """Write a log as CSV (``time_s, lat, lon, alt_m, speed_mps, heading_deg, fix``); atomic."""
    p = Path(path)
    course = np.mod(90.0 - np.rad2deg(track.heading_rad), 360.0)
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("time_s,lat,lon,alt_m,speed_mps,heading_deg,fix\n")
            for i in range(len(track)):
                c = "" if not np.isfinite(course[i]) else f"{course[i]:.3f}"
                s = "" if not np.isfinite(track.speed_mps[i]) else f"{track.speed_mps[i]:.4f}"
                fh.write(f"{track.time_s[i]:.4f},{track.lat_deg[i]:.9f},{track.lon_deg[i]:.9f},"
                         f"{track.alt_m[i]:.3f},{s},{c},{track.fix_quality[i]}\n")  # fmt: skip
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
