"""``truebox report EXTRACT_DIR [--spec SPEC] [--tracks FILE] [--out DIR]``: figures and summary.

EXTRACT_DIR is an extraction folder (``tracks.parquet`` and ``extract.json``,
which names the capture spec) or a synthetic capture folder (``truth.parquet``
and ``capture.json``). ``--tracks`` and ``--spec`` override what the folder
gives. The report goes to ``--out`` (default ``EXTRACT_DIR/report``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("extract_dir", nargs="?", help="extraction folder (tracks.parquet, extract.json) or synthetic capture folder")
    parser.add_argument("--tracks", help="tracks table to report on (default EXTRACT_DIR/tracks.parquet, else truth.parquet)")
    parser.add_argument("--spec", help="capture spec (default: the one extract.json names, else EXTRACT_DIR/capture.json)")
    parser.add_argument("--out", help="output folder (default EXTRACT_DIR/report)")
    parser.add_argument("--max-tracks", type=int, default=50, help="per-track figures for at most this many (longest) tracks")
    parser.add_argument("--recompute", action="store_true", help="recompute the motion columns with the spec's smoother")
    parser.add_argument("--no-gps", action="store_true", help="skip the GPS comparison even when the spec has a log")


def _spec_from_extract_json(folder: Path) -> Path | None:
    meta = folder / "extract.json"
    if not meta.is_file():
        return None
    try:
        doc = json.loads(meta.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta}: not valid JSON: {exc}") from exc
    for key in ("spec", "spec_path", "capture_spec"):
        val = doc.get(key) if isinstance(doc, dict) else None
        if isinstance(val, dict):
            val = val.get("path") or val.get("source")
        if isinstance(val, str) and val:
            p = Path(val)
            return p if p.is_absolute() else (folder / p).resolve()
    return None


def _load_background(path: Path):
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot read the background image")
    return img[:, :, ::-1].copy()


def run(args: argparse.Namespace) -> int:
    import pyarrow.parquet as pq

    from truebox.generator.report.build import ReportInputs, build_report
    from truebox.generator.spec import SpecError, load_spec

    folder = Path(args.extract_dir).resolve() if args.extract_dir else None
    if folder is None and not args.tracks:
        print("truebox report: give EXTRACT_DIR or --tracks FILE", file=sys.stderr)
        return 2
    if folder is not None and not folder.is_dir():
        print(f"truebox report: {folder} is not a folder", file=sys.stderr)
        return 1
    if args.tracks:
        tracks_path = Path(args.tracks).resolve()
    else:
        tracks_path = next((folder / n for n in ("tracks.parquet", "truth.parquet") if (folder / n).is_file()), folder / "tracks.parquet")
    if not tracks_path.is_file():
        print(f"truebox report: {tracks_path} does not exist (expected a tracks table)", file=sys.stderr)
        return 1
    try:
        spec_path = Path(args.spec).resolve() if args.spec else None
        if spec_path is None and folder is not None:
            spec_path = _spec_from_extract_json(folder)
            if spec_path is None and (folder / "capture.json").is_file():
                spec_path = folder / "capture.json"
        spec = load_spec(spec_path, check_files=False) if spec_path is not None else None
    except (SpecError, ValueError) as exc:
        print(f"truebox report: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out).resolve() if args.out else (folder or tracks_path.parent) / "report"
    table = pq.read_table(tracks_path)
    notes = [f"Tracks: {tracks_path}"]
    kw: dict = {"title": f"{spec.name if spec else tracks_path.stem}: track report"}
    if spec is not None:
        notes.append(f"Spec: {spec.source}")
        kw.update(reference_points=dict(spec.vehicles.reference_points), kinematics=spec.kinematics)
        bg = spec.drone.background
        if bg is not None and bg.is_file():
            try:
                kw["background"] = _load_background(bg)
                kw["to_plate"] = spec.ground.ground_map().to_plate
            except ValueError as exc:
                notes.append(f"No plate in the trajectory figure: {exc}")
        if spec.gps is not None and not args.no_gps:
            from truebox.generator.gps import GpsFormatError, read_gps

            try:
                kw["gps"] = read_gps(spec.gps.file)
                kw["gps_point"] = spec.gps.point
                kw["gps_origin"] = (spec.gps.origin_lat, spec.gps.origin_lon, spec.gps.origin_alt)
                notes.append(f"GPS: {spec.gps.file}")
            except GpsFormatError as exc:
                print(f"truebox report: {exc}", file=sys.stderr)
                return 1
    try:
        summary = build_report(table, out, ReportInputs(recompute=args.recompute, notes=notes, **kw), max_tracks=args.max_tracks)
    except ValueError as exc:
        print(f"truebox report: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {len(summary['files'])} files to {out}")
    if "gps" in summary:
        g = summary["gps"]
        print(f"GPS track {g['track_id']} at {g['point']}: offset {g['offset_s']:+.3f} s, drift mean {g['drift_mean_m']:.2f} m, noise std {g['noise_std_m']:.2f} m")
    return 0
