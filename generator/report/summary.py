"""Per-track summary of a tracks table, and the paper's standing-vehicle statistics.

A track *stands* when its centre never leaves a 1 m disc around its median
position and its 95th-percentile speed is below ``standing_speed_mps``. For
such tracks the paper (section 3.2) reports the spread of the measurement:
std of the C position, mean and std of the velocity components, std of the
yaw and mean and std of the yaw rate. A standing vehicle's true values are
constant (zero for the motion), so these are the method's noise floor.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa

from truebox.schemas import tracks as T

__all__ = ["track_arrays", "summarize_tracks", "summary_markdown", "is_standing"]


def track_arrays(table: pa.Table) -> dict[int, dict[str, np.ndarray]]:
    """Split a tracks table into ``{track_id: {column: (n,) array sorted by time}}``.

    Numeric columns only (plus ``class`` as an object array).
    """
    ids = table[T.TRACK_ID].to_numpy(zero_copy_only=False)
    t = table[T.TIME_S].to_numpy(zero_copy_only=False).astype(float)
    order = np.lexsort((t, ids))
    keep = [
        name for name in table.column_names
        if pa.types.is_floating(table.schema.field(name).type) or pa.types.is_integer(table.schema.field(name).type)
        or name == T.CLASS
    ]  # fmt: skip
    cols = {name: table[name].to_numpy(zero_copy_only=False)[order] for name in keep}
    sid = ids[order]
    starts = np.flatnonzero(np.r_[True, sid[1:] != sid[:-1]])
    ends = np.r_[starts[1:], sid.size]
    out = {}
    for a, b in zip(starts, ends):
        out[int(sid[a])] = {k: (v[a:b] if k == T.CLASS else v[a:b].astype(float)) for k, v in cols.items()}
    return out


def is_standing(tr: dict[str, np.ndarray], standing_speed_mps: float = 0.3, radius_m: float = 1.0) -> bool:
    """True when the track's centre stays within ``radius_m`` of its median and it hardly moves."""
    x, y = tr[T.X_M], tr[T.Y_M]
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 10:
        return False
    r = np.hypot(x[ok] - np.median(x[ok]), y[ok] - np.median(y[ok]))
    if r.max() > radius_m:
        return False
    if T.SPEED_MPS in tr and np.isfinite(tr[T.SPEED_MPS]).any():
        return bool(np.nanpercentile(tr[T.SPEED_MPS], 95) < standing_speed_mps)
    return True


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _standing_stats(tr: dict[str, np.ndarray]) -> dict[str, float | None]:
    t = tr[T.TIME_S]
    yaw = np.unwrap(tr[T.YAW_RAD][np.isfinite(tr[T.YAW_RAD])])
    out = {
        "x_std_m": _f(np.nanstd(tr[T.X_M])),
        "y_std_m": _f(np.nanstd(tr[T.Y_M])),
        "yaw_std_rad": _f(np.std(yaw)) if yaw.size else None,
    }
    for col, key in ((T.VX_MPS, "vx"), (T.VY_MPS, "vy")):
        if col in tr:
            out[f"{key}_mean_mps"] = _f(np.nanmean(tr[col]))
            out[f"{key}_std_mps"] = _f(np.nanstd(tr[col]))
    if T.SPEED_MPS in tr:
        out["speed_mean_mps"] = _f(np.nanmean(tr[T.SPEED_MPS]))
        out["speed_std_mps"] = _f(np.nanstd(tr[T.SPEED_MPS]))
    if T.YAW_RATE_RADPS in tr:
        out["yaw_rate_mean_radps"] = _f(np.nanmean(tr[T.YAW_RATE_RADPS]))
        out["yaw_rate_std_radps"] = _f(np.nanstd(tr[T.YAW_RATE_RADPS]))
    out["duration_s"] = _f(t[-1] - t[0])
    return out


def summarize_tracks(table: pa.Table, standing_speed_mps: float = 0.3) -> dict:
    """JSON-ready summary: one entry per track, and the standing-vehicle statistics.

    Per track: class, frames, duration, box size, path length (integral of the
    speed), max and mean speed, max |yaw rate|, max |a_lon|, whether it stands.
    """
    tracks = track_arrays(table)
    rows = []
    standing = {}
    for tid, tr in tracks.items():
        t = tr[T.TIME_S]
        speed = tr.get(T.SPEED_MPS)
        row: dict = {
            "track_id": tid,
            "class": str(tr[T.CLASS][0]) if T.CLASS in tr else "",
            "frames": int(t.size),
            "duration_s": _f(t[-1] - t[0]),
            "start_s": _f(t[0]),
        }
        for col in (T.LENGTH_M, T.WIDTH_M):
            if col in tr:
                row[col] = _f(np.nanmedian(tr[col])) if np.isfinite(tr[col]).any() else None
        if speed is not None and np.isfinite(speed).any():
            fin = np.isfinite(speed)
            row["path_length_m"] = _f(np.trapezoid(speed[fin], t[fin])) if fin.sum() > 1 else 0.0
            row["max_speed_mps"] = _f(np.nanmax(speed))
            row["mean_speed_mps"] = _f(np.nanmean(speed))
        else:
            xy = np.stack([tr[T.X_M], tr[T.Y_M]], axis=1)
            row["path_length_m"] = _f(np.nansum(np.hypot(*np.diff(xy, axis=0).T)))
        for col, key in ((T.YAW_RATE_RADPS, "max_abs_yaw_rate_radps"), (T.A_LON_MPS2, "max_abs_a_lon_mps2")):
            if col in tr and np.isfinite(tr[col]).any():
                row[key] = _f(np.nanmax(np.abs(tr[col])))
        row["standing"] = is_standing(tr, standing_speed_mps)
        if row["standing"]:
            standing[str(tid)] = _standing_stats(tr)
        rows.append(row)
    return {
        "tracks": rows,
        "standing": standing,
        "n_tracks": len(rows),
        "n_rows": int(table.num_rows),
        "standing_speed_mps": standing_speed_mps,
    }


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}f}" if abs(x) >= 10 ** (-digits) or x == 0 else f"{x:.2e}"
    return str(x)


def summary_markdown(summary: dict, title: str = "Track report", extra: list[str] | None = None) -> str:
    """The summary as a Markdown document (tables of tracks, standing vehicles, GPS)."""
    lines = [f"# {title}", "", f"{summary['n_tracks']} tracks, {summary['n_rows']} rows.", ""]
    lines += [
        "| track | class | frames | duration (s) | length (m) | path (m) | max speed (m/s) | mean speed (m/s) | max abs yaw rate (rad/s) | standing |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in summary["tracks"]:
        lines.append(
            f"| {r['track_id']} | {r.get('class', '')} | {r['frames']} | {_fmt(r['duration_s'], 2)} | {_fmt(r.get(T.LENGTH_M), 2)} "
            f"| {_fmt(r.get('path_length_m'), 1)} | {_fmt(r.get('max_speed_mps'), 2)} | {_fmt(r.get('mean_speed_mps'), 2)} "
            f"| {_fmt(r.get('max_abs_yaw_rate_radps'), 3)} | {_fmt(r['standing'])} |"
        )
    lines.append("")
    if summary["standing"]:
        lines += [
            "## Standing vehicles (measurement spread; the truth is constant)",
            "",
            "Paper, standing car: position std within 0.03 m, velocity std within 0.09 m/s, "
            "yaw std about 0.002 rad, yaw-rate std 0.01 rad/s.",
            "",
            "| track | x std (m) | y std (m) | vx mean / std (m/s) | vy mean / std (m/s) | yaw std (rad) | yaw rate mean / std (rad/s) |",
            "|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for tid, s in summary["standing"].items():
            lines.append(
                f"| {tid} | {_fmt(s['x_std_m'], 4)} | {_fmt(s['y_std_m'], 4)} "
                f"| {_fmt(s.get('vx_mean_mps'), 4)} / {_fmt(s.get('vx_std_mps'), 4)} "
                f"| {_fmt(s.get('vy_mean_mps'), 4)} / {_fmt(s.get('vy_std_mps'), 4)} | {_fmt(s['yaw_std_rad'], 4)} "
                f"| {_fmt(s.get('yaw_rate_mean_radps'), 4)} / {_fmt(s.get('yaw_rate_std_radps'), 4)} |"
            )
        lines.append("")
    if "gps" in summary:
        g = summary["gps"]
        lines += [
            "## GPS comparison",
            "",
            f"Track {g['track_id']} at point {g['point']}, {g['samples']} fixes; clock offset "
            f"{_fmt(g['offset_s'], 3)} s (drone time = GPS time + offset, speed correlation {_fmt(g['offset_score'], 4)}).",
            "",
            "| position RMSE (m) | drift mean / max (m) | noise std (m) | speed bias / RMSE (m/s) | heading RMSE (rad) |",
            "|---:|---:|---:|---:|---:|",
            f"| {_fmt(g['position_rmse_m'])} | {_fmt(g['drift_mean_m'])} / {_fmt(g['drift_max_m'])} | {_fmt(g['noise_std_m'])} "
            f"| {_fmt(g['speed_bias_mps'])} / {_fmt(g['speed_rmse_mps'])} | {_fmt(g['heading_rmse_rad'])} |",
            "",
        ]
    for line in extra or []:
        lines.append(line)
    return "\n".join(lines) + "\n"
