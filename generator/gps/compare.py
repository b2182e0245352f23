"""Drone kinematics against a GPS log: clock offset, resampling, errors split into drift and noise.

Section 3.3 of the paper, measured. The receiver sits at a reference point P of
one vehicle (``spec.gps.point``, the paper's T). The steps:

1. Clock offset: the drone and GPS clocks differ by an unknown offset
   (``drone_time = gps_time + offset_s``). It is the lag that maximises the
   normalised correlation of the drone's speed at P with the GPS speed (the
   logged speed over ground, else the derivative of the ENU positions),
   searched on a grid of a quarter GPS step, then refined to a fraction of a
   sample by a parabola through the peak. Only lags where the two overlap for
   at least half of the shorter record count. The offset is then refined on
   the positions: an offset error ``dt`` moves the drone point by ``v dt``
   along its path, and the fast part of that (what the drift low-pass does not
   explain) gives ``dt`` by least squares.
2. The drone's P position (smoothed by a local cubic over ``drone_window_s``),
   speed and heading are interpolated at the GPS times shifted onto the drone
   clock (heading unwrapped first).
3. Errors (GPS minus drone) in position, speed and heading. The position error
   splits into a slow drift (a local linear fit with Gaussian weights,
   ``drift_window_s`` = 4 sigma wide, which also keeps the ends unbiased) and
   the noise around it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from truebox.generator.geometry import wrap_angle
from truebox.generator.gps.io import GpsTrack, to_local_enu
from truebox.generator.kinematics.smoothing import SavgolSmoother
from truebox.schemas import tracks as T

__all__ = ["GpsComparison", "compare_gps", "estimate_clock_offset", "gps_speed", "low_pass", "track_at_point"]


@dataclass(frozen=True)
class GpsComparison:
    """A drone track at one point against a GPS log, on the GPS samples they share.

    Attributes:
        track_id: the drone track compared.
        point: reference point name (``"C"`` for the box centre).
        offset_s: clock offset, ``drone_time = gps_time + offset_s``.
        offset_score: normalised speed correlation at that offset, in [-1, 1].
        time_s: ``(m,)`` compared GPS fixes, on the drone clock.
        gps_xy_m, drone_xy_m: ``(m, 2)`` positions, ground frame (ENU from the origin).
        position_error_m: ``(m, 2)`` GPS minus drone.
        drift_m: ``(m, 2)`` low-passed position error (slow GPS drift).
        noise_m: ``(m, 2)`` ``position_error_m - drift_m``.
        gps_speed_mps, drone_speed_mps, speed_error_mps: ``(m,)``.
        gps_heading_rad, drone_heading_rad, heading_error_rad: ``(m,)``, wrapped;
            NaN where either speed is below the standstill speed or no course was logged.
        drift_window_s: width of the drift low-pass.
    """

    track_id: int
    point: str
    offset_s: float
    offset_score: float
    time_s: np.ndarray
    gps_xy_m: np.ndarray
    drone_xy_m: np.ndarray
    position_error_m: np.ndarray
    drift_m: np.ndarray
    noise_m: np.ndarray
    gps_speed_mps: np.ndarray
    drone_speed_mps: np.ndarray
    speed_error_mps: np.ndarray
    gps_heading_rad: np.ndarray
    drone_heading_rad: np.ndarray
    heading_error_rad: np.ndarray
    drift_window_s: float

    def summary(self) -> dict[str, float | int | str]:
        """JSON-ready figures: offset, RMS errors, drift size, noise std."""
        drift_mag = np.hypot(self.drift_m[:, 0], self.drift_m[:, 1])
        err_mag = np.hypot(self.position_error_m[:, 0], self.position_error_m[:, 1])
        he = self.heading_error_rad[np.isfinite(self.heading_error_rad)]
        se = self.speed_error_mps[np.isfinite(self.speed_error_mps)]

        def f(x) -> float:
            return float(x) if np.isfinite(x) else float("nan")

        return {
            "track_id": int(self.track_id),
            "point": self.point,
            "samples": int(self.time_s.size),
            "offset_s": f(self.offset_s),
            "offset_score": f(self.offset_score),
            "position_rmse_m": f(np.sqrt(np.mean(err_mag**2))),
            "position_max_error_m": f(err_mag.max()),
            "drift_mean_m": f(drift_mag.mean()),
            "drift_max_m": f(drift_mag.max()),
            "drift_mean_x_m": f(self.drift_m[:, 0].mean()),
            "drift_mean_y_m": f(self.drift_m[:, 1].mean()),
            "noise_std_m": f(np.sqrt(np.mean(np.sum(self.noise_m**2, axis=1)) / 2.0)),
            "speed_bias_mps": f(se.mean()) if se.size else float("nan"),
            "speed_rmse_mps": f(np.sqrt(np.mean(se**2))) if se.size else float("nan"),
            "heading_rmse_rad": f(np.sqrt(np.mean(he**2))) if he.size else float("nan"),
            "drift_window_s": float(self.drift_window_s),
        }


def gps_speed(time_s: np.ndarray, xy_m: np.ndarray, logged_speed_mps: np.ndarray | None = None) -> np.ndarray:
    """Speed of a GPS track, m/s: the logged speed where finite, else ``|d xy / dt|``.

    Args:
        time_s: ``(n,)`` seconds, increasing. xy_m: ``(n, 2)`` local metres.
        logged_speed_mps: ``(n,)`` or None.
    """
    t = np.asarray(time_s, float)
    xy = np.asarray(xy_m, float)
    if t.size < 2:
        derived = np.full(t.shape, np.nan)
    else:
        v = np.stack([np.gradient(xy[:, 0], t), np.gradient(xy[:, 1], t)], axis=1)
        derived = np.hypot(v[:, 0], v[:, 1])
    if logged_speed_mps is None:
        return derived
    logged = np.asarray(logged_speed_mps, float)
    return np.where(np.isfinite(logged), logged, derived)


def _interp_finite(t_new: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.isfinite(y)
    if ok.sum() < 2:
        return np.full(np.shape(t_new), np.nan)
    out = np.interp(t_new, t[ok], y[ok])
    return np.where((t_new >= t[ok][0]) & (t_new <= t[ok][-1]), out, np.nan)


def _correlation_at(lags: np.ndarray, t_d: np.ndarray, v_d: np.ndarray, t_g: np.ndarray, v_g: np.ndarray, min_overlap: int):
    scores = np.full(lags.shape, -np.inf)
    for i, lag in enumerate(lags):
        tq = t_g + lag
        inside = (tq >= t_d[0]) & (tq <= t_d[-1]) & np.isfinite(v_g)
        if inside.sum() < min_overlap:
            continue
        a = np.interp(tq[inside], t_d, v_d)
        b = v_g[inside]
        a = a - a.mean()
        b = b - b.mean()
        den = np.sqrt((a * a).sum() * (b * b).sum())
        if den > 0:
            scores[i] = (a * b).sum() / den
    return scores


def estimate_clock_offset(
    drone_time_s: np.ndarray,
    drone_speed_mps: np.ndarray,
    gps_time_s: np.ndarray,
    gps_speed_mps: np.ndarray,
    *,
    max_offset_s: float | None = None,
    min_overlap_frac: float = 0.5,
) -> tuple[float, float]:
    """Clock offset by speed cross-correlation: ``drone_time = gps_time + offset``.

    Args:
        drone_time_s, drone_speed_mps: ``(n,)`` drone samples (NaN speeds are dropped).
        gps_time_s, gps_speed_mps: ``(m,)`` GPS samples.
        max_offset_s: search only ``|offset - offset_0| <= max_offset_s`` where
            ``offset_0`` aligns the two records' centres; None searches every
            lag with enough overlap.
        min_overlap_frac: least overlap, as a fraction of the shorter record.

    Returns:
        ``(offset_s, score)``: the offset, refined below the GPS step, and the
        normalised correlation there. Raises ValueError when no lag has enough
        overlap or the speed never changes.
    """
    td, vd = np.asarray(drone_time_s, float), np.asarray(drone_speed_mps, float)
    ok = np.isfinite(td) & np.isfinite(vd)
    td, vd = td[ok], vd[ok]
    tg, vg = np.asarray(gps_time_s, float), np.asarray(gps_speed_mps, float)
    if td.size < 4 or tg.size < 4:
        raise ValueError(f"clock offset: need at least 4 samples each, got {td.size} drone and {tg.size} GPS")
    step_g = float(np.median(np.diff(tg)))
    dur_d, dur_g = td[-1] - td[0], tg[-1] - tg[0]
    min_overlap = max(4, int(min_overlap_frac * min(dur_d, dur_g) / step_g))
    lo, hi = td[0] - tg[-1], td[-1] - tg[0]
    if max_offset_s is not None:
        centre = 0.5 * (td[0] + td[-1]) - 0.5 * (tg[0] + tg[-1])
        lo, hi = max(lo, centre - max_offset_s), min(hi, centre + max_offset_s)
    coarse = 0.25 * step_g
    # A long log against a short capture: search a sparser grid first (a
    # vehicle's speed changes over seconds), then a quarter GPS step around it.
    sparse = max(coarse, (hi - lo) / 2000.0)
    lags = np.arange(lo, hi + sparse, sparse)
    scores = _correlation_at(lags, td, vd, tg, vg, min_overlap)
    if not np.isfinite(scores).any():
        raise ValueError("clock offset: no lag gives enough overlap with a varying speed")
    if sparse > coarse:
        centre = lags[int(np.argmax(scores))]
        lags = np.arange(centre - 2 * sparse, centre + 2 * sparse + coarse, coarse)
        scores = _correlation_at(lags, td, vd, tg, vg, min_overlap)
    best = lags[int(np.argmax(scores))]
    fine = np.linspace(best - coarse, best + coarse, 41)
    fs = _correlation_at(fine, td, vd, tg, vg, min_overlap)
    j = int(np.argmax(fs))
    offset, score = float(fine[j]), float(fs[j])
    if 0 < j < fine.size - 1 and np.isfinite(fs[j - 1]) and np.isfinite(fs[j + 1]):
        den = fs[j - 1] - 2 * fs[j] + fs[j + 1]
        if den < 0:
            shift = 0.5 * (fs[j - 1] - fs[j + 1]) / den
            offset += float(np.clip(shift, -1, 1)) * (fine[1] - fine[0])
    return offset, score


def low_pass(time_s: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """Local linear fit with Gaussian weights (sigma = ``window_s / 4``) at every sample.

    Args:
        time_s: ``(n,)`` seconds. values: ``(n, k)``. Returns ``(n, k)``.
    """
    t = np.asarray(time_s, float)
    y = np.asarray(values, float)
    sigma = window_s / 4.0
    out = np.empty_like(y)
    for a in range(0, t.size, 512):
        tc = t[a : a + 512]
        d = t[None, :] - tc[:, None]  # (b, n)
        w = np.exp(-0.5 * (d / sigma) ** 2)
        w[np.abs(d) > 4 * sigma] = 0.0
        s0, s1, s2 = w.sum(1), (w * d).sum(1), (w * d * d).sum(1)
        for j in range(y.shape[1]):
            m0, m1 = w @ y[:, j], (w * d) @ y[:, j]
            det = s0 * s2 - s1 * s1
            good = det > 1e-12 * np.maximum(s0 * s2, 1e-300)
            out[a : a + 512, j] = np.where(good, (s2 * m0 - s1 * m1) / np.where(good, det, 1.0), m0 / s0)
    return out


def track_at_point(table: pa.Table, track_id: int, point: str, smooth_window_s: float | None = None) -> dict[str, np.ndarray]:
    """One track's time, position, speed and heading at ``point``, sorted by time.

    Returns ``{"time_s", "x_m", "y_m", "speed_mps", "heading_rad"}`` of ``(n,)``;
    with ``smooth_window_s`` the positions are a local cubic fit over that window.
    Raises ValueError naming the missing columns (run the kinematics first).
    """
    prefix = "" if point == "C" else f"{point}_"
    need = [T.TIME_S, T.TRACK_ID, prefix + T.X_M, prefix + T.Y_M, prefix + T.SPEED_MPS, prefix + T.HEADING_RAD]
    missing = [c for c in need if c not in table.column_names]
    if missing:
        raise ValueError(f"tracks table: missing column(s) {', '.join(missing)} for point {point!r}")
    ids = table[T.TRACK_ID].to_numpy(zero_copy_only=False)
    sel = np.flatnonzero(ids == track_id)
    if sel.size == 0:
        raise ValueError(f"tracks table: no rows for track {track_id}")
    t = table[T.TIME_S].to_numpy(zero_copy_only=False)[sel].astype(float)
    order = np.argsort(t)

    def col(name: str) -> np.ndarray:
        return table[name].to_numpy(zero_copy_only=False)[sel][order].astype(float)

    out = {
        "time_s": t[order], "x_m": col(prefix + T.X_M), "y_m": col(prefix + T.Y_M),
        "speed_mps": col(prefix + T.SPEED_MPS), "heading_rad": col(prefix + T.HEADING_RAD),
    }  # fmt: skip
    ok = np.isfinite(out["x_m"]) & np.isfinite(out["y_m"])
    if smooth_window_s is not None and ok.sum() >= 8 and np.all(np.diff(out["time_s"][ok]) > 0):
        fit = SavgolSmoother(half_width_s=0.5 * smooth_window_s, polyorder=3).fit(
            out["time_s"][ok], np.stack([out["x_m"][ok], out["y_m"][ok]], axis=1)
        )
        out["x_m"][ok], out["y_m"][ok] = fit[0, :, 0], fit[0, :, 1]
    return out


def compare_gps(
    tracks: pa.Table,
    gps: GpsTrack,
    point: str,
    *,
    origin: tuple[float, float] | tuple[float, float, float],
    track_id: int | None = None,
    offset_s: float | None = None,
    max_offset_s: float | None = None,
    drift_window_s: float = 8.0,
    standstill_speed_mps: float = 0.5,
    min_track_s: float = 1.0,
    drone_window_s: float | None = 1.0,
) -> GpsComparison:
    """Compare one drone track at ``point`` with a GPS log.

    Args:
        tracks: tracks table with the motion columns of ``point``.
        gps: the parsed log. origin: ``(lat, lon[, alt])`` of the local frame.
        point: ``"C"`` or a reference point name.
        track_id: the track carrying the receiver; None picks the track that,
            at its own estimated offset, lies closest to the fixes (median
            distance; tracks shorter than ``min_track_s`` are not considered).
        offset_s: a known clock offset; None estimates it (`estimate_clock_offset`).
        max_offset_s: bound on the offset search around the records' centres.
        drift_window_s: width of the drift low-pass (4 sigma), seconds.
        standstill_speed_mps: below this speed headings are not compared.
        drone_window_s: the drone's point positions (measured boxes) are
            smoothed by a local cubic over this window before they are
            resampled at the GPS times, so the drone's own frame-to-frame noise
            stays out of the GPS noise figure; None resamples them raw.
    """
    xy_g = to_local_enu(gps, *origin)
    v_g = gps_speed(gps.time_s, xy_g, gps.speed_mps)
    ids = np.unique(tracks[T.TRACK_ID].to_numpy(zero_copy_only=False))
    candidates = [int(track_id)] if track_id is not None else [int(i) for i in ids]
    # Without a given track, the receiver's vehicle is the one whose path, once
    # its clock offset is applied, lies closest to the fixes (median distance):
    # robust to a drift of metres, unlike a speed correlation on a steady cruise.
    best: tuple[float, int, float, float] | None = None
    for tid in candidates:
        d = track_at_point(tracks, tid, point, drone_window_s)
        if track_id is None and d["time_s"][-1] - d["time_s"][0] < min_track_s:
            continue
        if offset_s is not None:
            off, score = float(offset_s), float("nan")
        else:
            try:
                off, score = estimate_clock_offset(d["time_s"], d["speed_mps"], gps.time_s, v_g, max_offset_s=max_offset_s)
            except ValueError:
                if track_id is not None:
                    raise
                continue
        tq = gps.time_s + off
        inside = (tq >= d["time_s"][0]) & (tq <= d["time_s"][-1])
        if inside.sum() < 2:
            if track_id is not None:
                raise ValueError(f"GPS comparison: fewer than 2 GPS fixes fall inside track {tid} at offset {off:+.3f} s")
            continue
        dxy = xy_g[inside] - np.stack([_interp_finite(tq[inside], d["time_s"], d["x_m"]),
                                       _interp_finite(tq[inside], d["time_s"], d["y_m"])], axis=1)  # fmt: skip
        dist = float(np.nanmedian(np.hypot(dxy[:, 0], dxy[:, 1])))
        if best is None or dist < best[3]:
            best = (score, tid, off, dist)
    if best is None:
        raise ValueError(f"GPS comparison: no track of at least {min_track_s} s overlaps the GPS log {gps.source}")
    score, tid, off, _ = best
    d = track_at_point(tracks, tid, point, drone_window_s)
    step = float(np.median(np.diff(gps.time_s)))

    def resample(offset: float):
        tq = gps.time_s + offset
        inside = (tq >= d["time_s"][0]) & (tq <= d["time_s"][-1])
        tq = tq[inside]
        xy = np.stack([_interp_finite(tq, d["time_s"], d["x_m"]), _interp_finite(tq, d["time_s"], d["y_m"])], axis=1)
        ok = np.isfinite(xy).all(axis=1)
        return tq[ok], xy[ok], np.flatnonzero(inside)[ok]

    if offset_s is None:
        # Sub-sample refinement on positions: with the true offset off + dt,
        # err ~ drift + v dt, and only v's fast part separates it from the drift.
        for _ in range(3):
            tq, drone_xy, idx = resample(off)
            if tq.size < 8:
                break
            err = xy_g[idx] - drone_xy
            vel = np.stack([np.gradient(drone_xy[:, 0], tq), np.gradient(drone_xy[:, 1], tq)], axis=1)
            he = err - low_pass(tq, err, drift_window_s)
            hv = vel - low_pass(tq, vel, drift_window_s)
            den = float(np.sum(hv * hv))
            if den < 1e-6 * tq.size:
                break
            delta = float(np.sum(he * hv)) / den
            if abs(delta) > step:
                break
            off += delta
    tq, drone_xy, idx = resample(off)
    if tq.size < 2:
        raise ValueError(f"GPS comparison: fewer than 2 GPS fixes fall inside track {tid}")
    gxy = xy_g[idx]
    err = gxy - drone_xy
    drift = low_pass(tq, err, drift_window_s)
    v_drone = _interp_finite(tq, d["time_s"], d["speed_mps"])
    h = d["heading_rad"]
    hu = h.copy()
    fin = np.isfinite(h)
    hu[fin] = np.unwrap(h[fin])
    h_drone = wrap_angle(_interp_finite(tq, d["time_s"], hu))
    h_gps = gps.heading_rad[idx]
    if not np.isfinite(h_gps).any():
        dx, dy = np.gradient(gxy[:, 0], tq), np.gradient(gxy[:, 1], tq)
        h_gps = np.arctan2(dy, dx)
    v_gps = v_g[idx]
    moving = (v_gps >= standstill_speed_mps) & (v_drone >= standstill_speed_mps)
    h_gps = np.where(moving, h_gps, np.nan)
    h_drone = np.where(moving, h_drone, np.nan)
    with np.errstate(invalid="ignore"):
        h_err = wrap_angle(h_gps - h_drone)
    return GpsComparison(
        track_id=tid, point=point, offset_s=off, offset_score=float(score), time_s=tq,
        gps_xy_m=gxy, drone_xy_m=drone_xy, position_error_m=err, drift_m=drift, noise_m=err - drift,
        gps_speed_mps=v_gps, drone_speed_mps=v_drone, speed_error_mps=v_gps - v_drone,
        gps_heading_rad=h_gps, drone_heading_rad=h_drone, heading_error_rad=h_err, drift_window_s=drift_window_s,
    )  # fmt: skip
