"""Report figures (matplotlib, Agg backend), each written atomically as a PNG.

- `plot_track_kinematics`: the paper's Fig. 5 for one track: speeds at C and
  every reference point; longitudinal and lateral velocities; heading at each
  point with the yaw.
- `plot_raw_vs_smoothed`: the paper's Fig. 3 curves: speed and yaw rate from
  frame-to-frame differences against the smoothed ones.
- `plot_trajectories`: every track's path drawn on the background plate.
- `plot_gps_comparison`: the paper's Fig. 6: drone vs GPS position, speed and
  heading, plus the position error split into drift and noise.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from truebox.schemas import tracks as T

__all__ = ["plot_track_kinematics", "plot_raw_vs_smoothed", "plot_trajectories", "plot_gps_comparison", "save_figure"]

_POINT_COLOURS = ["tab:green", "tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:olive"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG under a temporary name, then rename; closes the figure."""
    plt = _pyplot()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=p.stem + ".", suffix=".png", dir=p.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return p


def _points(reference_points: dict[str, float]) -> list[tuple[str, str, float, str]]:
    """(label, column prefix, offset, colour), front-most first, C in its place."""
    pts = [("C", "", 0.0)] + [(n, f"{n}_", float(d)) for n, d in reference_points.items()]
    pts.sort(key=lambda p: -p[2])
    colours = iter(_POINT_COLOURS)
    return [(n, pre, d, "tab:red" if n == "C" else next(colours, "tab:gray")) for n, pre, d in pts]


def plot_track_kinematics(
    tr: dict[str, np.ndarray], reference_points: dict[str, float], path: str | Path, title: str = "", dpi: int = 110
) -> Path:
    """Fig. 5 analog for one track (``tr``: columns of one track sorted by time)."""
    plt = _pyplot()
    t = tr[T.TIME_S] - tr[T.TIME_S][0]
    pts = [p for p in _points(reference_points) if p[1] + T.SPEED_MPS in tr]
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), sharex=True, layout="constrained")
    ax = axes[0]
    for name, pre, d, col in pts:
        ax.plot(t, tr[pre + T.SPEED_MPS], color=col, label=f"{name} ({d:+.2f} m)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("(a) speed at each point")
    ax.legend(loc="best", fontsize=9)
    ax = axes[1]
    ax.plot(t, tr[T.V_LON_MPS], color="black", lw=2, label="$v^{lon}$ (all points)")
    for name, pre, d, col in pts:
        ax.plot(t, tr[pre + T.V_LAT_MPS], color=col, label=f"$v^{{lat}}_{{{name}}}$")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_ylabel("velocity (m/s)")
    ax.set_title("(b) longitudinal and lateral velocity")
    ax.legend(loc="best", fontsize=9, ncol=2)
    ax = axes[2]
    for name, pre, d, col in pts:
        ax.plot(t, np.rad2deg(_unwrap_nan(tr[pre + T.HEADING_RAD])), color=col, label=rf"$\theta_{{{name}}}$")
    ax.plot(t, np.rad2deg(np.unwrap(tr[T.YAW_RAD])), color="magenta", ls="--", label=r"yaw $\psi$")
    ax.set_ylabel("angle (deg, CCW from +X)")
    ax.set_xlabel(f"time since track start (s); start at {tr[T.TIME_S][0]:.2f} s")
    ax.set_title("(c) heading at each point and yaw (heading undefined at standstill)")
    ax.legend(loc="best", fontsize=9)
    for a in axes:
        a.grid(alpha=0.3)
    fig.suptitle(title or "track kinematics")
    return save_figure(fig, path, dpi)


def _unwrap_nan(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=float)
    ok = np.isfinite(out)
    if ok.any():
        out[ok] = np.unwrap(out[ok])
    return out


def plot_raw_vs_smoothed(tr: dict[str, np.ndarray], path: str | Path, title: str = "", dpi: int = 110) -> Path:
    """Speed and yaw rate from frame-to-frame differences (raw) against the smoothed columns."""
    plt = _pyplot()
    t_abs = tr[T.TIME_S]
    t = t_abs - t_abs[0]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    if t.size >= 2:
        vx, vy = np.gradient(tr[T.X_M], t_abs), np.gradient(tr[T.Y_M], t_abs)
        raw_speed = np.hypot(vx, vy)
        raw_rate = np.gradient(_unwrap_nan(tr[T.YAW_RAD]), t_abs)
    else:
        raw_speed = raw_rate = np.full(t.shape, np.nan)
    axes[0].plot(t, raw_speed, color="0.65", lw=0.8, label="raw (differences of the boxes)")
    if T.SPEED_MPS in tr:
        axes[0].plot(t, tr[T.SPEED_MPS], color="tab:red", lw=2, label="smoothed")
    axes[0].set_ylabel("speed at C (m/s)")
    axes[0].set_title("speed, raw vs smoothed")
    axes[1].plot(t, raw_rate, color="0.65", lw=0.8, label="raw (differences of the yaw)")
    if T.YAW_RATE_RADPS in tr:
        axes[1].plot(t, tr[T.YAW_RATE_RADPS], color="tab:blue", lw=2, label="smoothed")
    axes[1].set_ylabel("yaw rate (rad/s)")
    axes[1].set_xlabel("time since track start (s)")
    axes[1].set_title("yaw rate, raw vs smoothed")
    for a, smooth_col in zip(axes, (T.SPEED_MPS, T.YAW_RATE_RADPS)):
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=9)
        # Raw differences can be huge; keep the smoothed curve readable.
        ref = tr.get(smooth_col)
        if ref is not None and np.isfinite(ref).any():
            lo, hi = np.nanmin(ref), np.nanmax(ref)
            pad = max(0.5 * (hi - lo), 0.05 if smooth_col == T.YAW_RATE_RADPS else 0.5)
            a.set_ylim(lo - pad, hi + pad)
    fig.suptitle(title or "raw vs smoothed")
    return save_figure(fig, path, dpi)


def plot_trajectories(
    tracks: dict[int, dict[str, np.ndarray]],
    path: str | Path,
    *,
    background: np.ndarray | None = None,
    to_plate=None,
    title: str = "trajectories",
    highlight: int | None = None,
    dpi: int = 110,
) -> Path:
    """Paths of C for every track, on the background plate when one is given.

    Args:
        tracks: ``{track_id: columns}``. background: ``(H, W, 3)`` RGB uint8 or ``(H, W)``.
        to_plate: callable ``(n, 2) ground m -> (n, 2) plate px`` (e.g. ``GroundMap.to_plate``);
            required with ``background``. Without a plate the axes are ground metres.
        highlight: a track drawn thicker (e.g. the GPS vehicle).
    """
    plt = _pyplot()
    on_plate = background is not None and to_plate is not None
    if on_plate:
        h, w = background.shape[:2]
        fig, ax = plt.subplots(figsize=(10, 10 * h / w + 0.8), layout="constrained")
        ax.imshow(background, cmap="gray" if background.ndim == 2 else None)
    else:
        fig, ax = plt.subplots(figsize=(9, 8), layout="constrained")
    cmap = plt.get_cmap("tab20")
    for k, (tid, tr) in enumerate(sorted(tracks.items())):
        xy = np.stack([tr[T.X_M], tr[T.Y_M]], axis=1)
        xy = xy[np.isfinite(xy).all(axis=1)]
        if xy.shape[0] == 0:
            continue
        pts = to_plate(xy) if on_plate else xy
        col = cmap(k % 20)
        lw = 3.0 if tid == highlight else 1.6
        ax.plot(pts[:, 0], pts[:, 1], color=col, lw=lw, label=f"{tid} {tr[T.CLASS][0] if T.CLASS in tr else ''}")
        ax.plot(pts[0, 0], pts[0, 1], "o", color=col, ms=5)
        ax.annotate(str(tid), pts[-1], color=col, fontsize=9, fontweight="bold",
                    xytext=(3, 3), textcoords="offset points")  # fmt: skip
        if pts.shape[0] > 1:
            ax.annotate("", xy=pts[-1], xytext=pts[max(0, pts.shape[0] - 8)], arrowprops={"arrowstyle": "->", "color": col, "lw": lw})
    if on_plate:
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_xlabel("u (plate px)")
        ax.set_ylabel("v (plate px)")
    else:
        ax.set_aspect("equal")
        ax.set_xlabel("X east (m)")
        ax.set_ylabel("Y north (m)")
        ax.grid(alpha=0.3)
    if len(tracks) <= 30:
        ax.legend(loc="upper right", fontsize=8, ncol=2, title="track (dot = start)")
    ax.set_title(title)
    return save_figure(fig, path, dpi)


def plot_gps_comparison(cmp, path: str | Path, title: str = "", dpi: int = 110) -> Path:
    """Fig. 6 analog from a `truebox.generator.gps.GpsComparison`."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 10), layout="constrained")
    gs = fig.add_gridspec(3, 2)
    t = cmp.time_s - cmp.time_s[0]
    ax = fig.add_subplot(gs[:2, 0])
    ax.plot(cmp.drone_xy_m[:, 0], cmp.drone_xy_m[:, 1], color="tab:green", lw=2, label=f"drone, point {cmp.point}")
    ax.plot(cmp.gps_xy_m[:, 0], cmp.gps_xy_m[:, 1], "o", mfc="none", color="black", ms=4, label="GPS")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X east (m)")
    ax.set_ylabel("Y north (m)")
    ax.set_title("(a) position")
    ax.legend(loc="best")
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(t, cmp.drone_speed_mps, color="tab:green", lw=2, label="drone")
    ax.plot(t, cmp.gps_speed_mps, "o", mfc="none", color="black", ms=3, label="GPS")
    ax.set_ylabel("speed (m/s)")
    ax.set_title(f"(b) speed at {cmp.point}")
    ax.legend(loc="best")
    ax = fig.add_subplot(gs[1, 1], sharex=ax)
    ax.plot(t, np.rad2deg(_unwrap_nan(cmp.drone_heading_rad)), color="tab:green", lw=2, label="drone")
    hg = np.rad2deg(_unwrap_nan(cmp.gps_heading_rad))
    hd = np.rad2deg(_unwrap_nan(cmp.drone_heading_rad))
    # Put the GPS course on the same branch as the drone heading.
    ok = np.isfinite(hg) & np.isfinite(hd)
    if ok.any():
        hg = hg - 360.0 * np.round(np.nanmedian(hg[ok] - hd[ok]) / 360.0)
    ax.plot(t, hg, "o", mfc="none", color="black", ms=3, label="GPS course")
    ax.set_ylabel("heading (deg, CCW from +X)")
    ax.set_title(f"(c) heading at {cmp.point}")
    ax.legend(loc="best")
    ax = fig.add_subplot(gs[2, :])
    for j, (axis, col) in enumerate((("X", "tab:blue"), ("Y", "tab:orange"))):
        ax.plot(t, cmp.position_error_m[:, j], ".", color=col, ms=3, alpha=0.6, label=f"error {axis}")
        ax.plot(t, cmp.drift_m[:, j], color=col, lw=2, label=f"drift {axis}")
    ax.axhline(0.0, color="0.6", lw=0.8)
    s = cmp.summary()
    ax.set_title(
        f"(d) GPS - drone position: drift mean {s['drift_mean_m']:.2f} m (max {s['drift_max_m']:.2f} m), "
        f"noise std {s['noise_std_m']:.2f} m"
    )
    ax.set_xlabel("time since first compared fix (s)")
    ax.set_ylabel("error (m)")
    ax.legend(loc="best", ncol=4, fontsize=9)
    for a in fig.axes:
        a.grid(alpha=0.3)
    fig.suptitle(title or f"drone vs GPS, track {cmp.track_id}, clock offset {cmp.offset_s:+.3f} s")
    return save_figure(fig, path, dpi)
