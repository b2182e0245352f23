"""Build the report of a tracks table: figures, ``summary.json`` and ``summary.md``."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from truebox.generator.kinematics import add_kinematics
from truebox.generator.report.figures import plot_gps_comparison, plot_raw_vs_smoothed, plot_track_kinematics, plot_trajectories
from truebox.generator.report.summary import summarize_tracks, summary_markdown, track_arrays
from truebox.generator.spec import KinematicsSpec
from truebox.schemas import tracks as T

__all__ = ["ReportInputs", "build_report", "reference_offsets_from_table", "write_text_atomic"]


@dataclass(frozen=True)
class ReportInputs:
    """What a report can use besides the tracks table (all optional).

    Attributes:
        reference_points: point name -> offset from C (m); None reads the names
            from the table and measures the offsets from its columns.
        kinematics: smoother settings, used when the table lacks motion columns
            (or ``recompute``).
        background: plate image ``(H, W, 3)`` RGB uint8; ``to_plate`` maps
            ``(n, 2)`` ground m to plate px.
        gps: a `truebox.generator.gps.GpsTrack`, its point and ``(lat, lon[, alt])`` origin.
        title: report title.
    """

    reference_points: dict[str, float] | None = None
    kinematics: KinematicsSpec | None = None
    recompute: bool = False
    background: np.ndarray | None = None
    to_plate: object | None = None
    gps: object | None = None
    gps_point: str | None = None
    gps_origin: tuple[float, ...] | None = None
    title: str = "Track report"
    notes: list[str] = field(default_factory=list)


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` under a temporary name in the same folder, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def reference_offsets_from_table(table: pa.Table) -> dict[str, float]:
    """Offsets of the reference points a table has, from ``{P}_x_m`` against ``x_m`` along the yaw."""
    out = {}
    x, y, yaw = (table[c].to_numpy(zero_copy_only=False).astype(float) for c in (T.X_M, T.Y_M, T.YAW_RAD))
    for p in T.reference_points_of(table.schema):
        px = table[T.point_column(p, T.X_M)].to_numpy(zero_copy_only=False).astype(float)
        py = table[T.point_column(p, T.Y_M)].to_numpy(zero_copy_only=False).astype(float)
        d = (px - x) * np.cos(yaw) + (py - y) * np.sin(yaw)
        out[p] = float(np.nanmedian(d)) if np.isfinite(d).any() else 0.0
    return out


def _needs_kinematics(table: pa.Table, refs: dict[str, float]) -> bool:
    need = [T.SPEED_MPS, T.YAW_RATE_RADPS, T.V_LON_MPS, T.HEADING_RAD]
    need += [T.point_column(p, c) for p in refs for c in (T.SPEED_MPS, T.V_LAT_MPS, T.HEADING_RAD)]
    return any(c not in table.column_names for c in need)


def build_report(
    table: pa.Table, out_dir: str | Path, inputs: ReportInputs = ReportInputs(), *, max_tracks: int = 50, dpi: int = 110
) -> dict:
    """Write the report of ``table`` under ``out_dir``; returns the summary (with the files written).

    Figures: ``trajectories.png``; per track (the ``max_tracks`` longest)
    ``tracks/track_{id:05d}_kinematics.png`` (Fig. 5 analog) and
    ``tracks/track_{id:05d}_raw_vs_smoothed.png``; ``gps.png`` (Fig. 6 analog) when a
    GPS log is given. Text: ``summary.json`` and ``summary.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    missing = [c for c in (T.TIME_S, T.TRACK_ID, T.X_M, T.Y_M, T.YAW_RAD) if c not in table.column_names]
    if missing:
        raise ValueError(f"tracks table: missing column(s) {', '.join(missing)}")
    refs = inputs.reference_points if inputs.reference_points is not None else reference_offsets_from_table(table)
    notes = list(inputs.notes)
    if inputs.recompute or _needs_kinematics(table, refs):
        kin = inputs.kinematics or KinematicsSpec()
        table = add_kinematics(table, kin, refs)
        notes.append(f"Motion columns computed here with the {kin.smoother} smoother.")
    summary = summarize_tracks(table)
    tracks = track_arrays(table)
    files: list[str] = []
    longest = sorted(tracks, key=lambda k: -(tracks[k][T.TIME_S][-1] - tracks[k][T.TIME_S][0]))[:max_tracks]
    if len(tracks) > max_tracks:
        notes.append(f"Per-track figures for the {max_tracks} longest of {len(tracks)} tracks.")
    for tid in sorted(longest):
        tr = tracks[tid]
        cls = str(tr[T.CLASS][0]) if T.CLASS in tr else ""
        name = f"track {tid} {cls}".strip()
        files.append(str(plot_track_kinematics(tr, refs, out / "tracks" / f"track_{tid:05d}_kinematics.png", title=f"{name}: kinematics", dpi=dpi)))
        files.append(str(plot_raw_vs_smoothed(tr, out / "tracks" / f"track_{tid:05d}_raw_vs_smoothed.png", title=f"{name}: raw vs smoothed", dpi=dpi)))
    gps_cmp = None
    if inputs.gps is not None and inputs.gps_point is not None and inputs.gps_origin is not None:
        from truebox.generator.gps import compare_gps

        try:
            gps_cmp = compare_gps(table, inputs.gps, inputs.gps_point, origin=tuple(inputs.gps_origin))
        except ValueError as exc:
            notes.append(f"GPS comparison not possible: {exc}")
        else:
            summary["gps"] = gps_cmp.summary()
            files.append(str(plot_gps_comparison(gps_cmp, out / "gps.png", dpi=dpi)))
    files.append(str(plot_trajectories(
        tracks, out / "trajectories.png", background=inputs.background, to_plate=inputs.to_plate,
        title=f"{inputs.title}: paths of C", highlight=gps_cmp.track_id if gps_cmp is not None else None, dpi=dpi,
    )))  # fmt: skip
    summary["reference_points"] = refs
    summary["notes"] = notes
    summary["files"] = [str(Path(f).relative_to(out)) for f in files] + ["summary.json", "summary.md"]
    write_text_atomic(out / "summary.json", json.dumps(_finite(summary), indent=2, allow_nan=False))
    extra = [f"- {n}" for n in notes]
    if extra:
        extra = ["## Notes", "", *extra, ""]
    figs = ["## Figures", ""] + [f"- [{f}]({f})" for f in summary["files"] if f.endswith(".png")]
    write_text_atomic(out / "summary.md", summary_markdown(summary, inputs.title, extra + figs))
    return summary


def _finite(x):
    """JSON-ready copy: numpy scalars to Python, NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    return x
