"""The report writes its figures and summaries from a small table, and through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from truebox.generator.report import ReportInputs, build_report, reference_offsets_from_table, summarize_tracks
from truebox.schemas import tracks as T

PNG = b"\x89PNG\r\n\x1a\n"


def small_table(rng: np.random.Generator, with_motion: bool = True) -> pa.Table:
    from truebox.generator.kinematics import add_kinematics
    from truebox.generator.spec import KinematicsSpec

    t = np.arange(0, 6.0, 1 / 20)
    n = t.size
    psi = 0.2 + 0.15 * t
    v = 6.0 + 1.5 * np.sin(t)  # a varying speed makes a GPS clock offset observable
    x = np.cumsum(v * np.cos(psi)) / 20
    y = np.cumsum(v * np.sin(psi)) / 20
    moving = pa.table({
        T.FRAME: np.arange(n), T.TIME_S: t, T.TRACK_ID: np.full(n, 3), T.CLASS: ["car"] * n,
        T.LENGTH_M: np.full(n, 4.5), T.WIDTH_M: np.full(n, 1.8), T.X_M: x, T.Y_M: y, T.YAW_RAD: psi,
    })  # fmt: skip
    still = pa.table({
        T.FRAME: np.arange(n), T.TIME_S: t, T.TRACK_ID: np.full(n, 8), T.CLASS: ["truck"] * n,
        T.LENGTH_M: np.full(n, 9.0), T.WIDTH_M: np.full(n, 2.5), T.X_M: 3.0 + rng.normal(0, 0.02, n),
        T.Y_M: -1.0 + rng.normal(0, 0.02, n), T.YAW_RAD: 1.2 + rng.normal(0, 0.002, n),
    })  # fmt: skip
    table = pa.concat_tables([moving, still])
    if with_motion:
        table = add_kinematics(table, KinematicsSpec(smoother="savgol", window_s=0.6), {"T": 2.0, "R": -1.3})
    return table


def test_build_report_writes_figures_and_summaries(tmp_path) -> None:
    table = small_table(np.random.default_rng(0))
    bg = np.full((200, 300, 3), 90, np.uint8)
    summary = build_report(
        table, tmp_path, ReportInputs(background=bg, to_plate=lambda xy: np.asarray(xy) * 5.0 + [50.0, 100.0]),
        max_tracks=1, dpi=40,
    )  # fmt: skip
    for name in ("trajectories.png", "tracks/track_00003_kinematics.png", "tracks/track_00003_raw_vs_smoothed.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG, name
    assert not (tmp_path / "tracks/track_00008_kinematics.png").exists()
    doc = json.loads((tmp_path / "summary.json").read_text())
    by_id = {r["track_id"]: r for r in doc["tracks"]}
    assert by_id[3]["max_speed_mps"] == pytest.approx(7.5, abs=0.05)
    t_end = 6.0 - 1 / 20
    assert by_id[3]["path_length_m"] == pytest.approx(6.0 * t_end + 1.5 * (1 - np.cos(t_end)), rel=0.02)
    assert by_id[3]["duration_s"] == pytest.approx(5.95)
    assert not by_id[3]["standing"] and by_id[8]["standing"]
    st = doc["standing"]["8"]
    assert st["x_std_m"] == pytest.approx(0.02, rel=0.3) and st["yaw_std_rad"] == pytest.approx(0.002, rel=0.3)
    assert abs(st["yaw_rate_mean_radps"]) < 0.005 and st["speed_std_mps"] < 0.1
    assert doc["reference_points"] == pytest.approx({"T": 2.0, "R": -1.3})  # measured from the columns
    md = (tmp_path / "summary.md").read_text()
    assert "## Standing vehicles" in md and "| 8 |" in md and "trajectories.png" in md
    assert not list(tmp_path.rglob("*.tmp"))


def test_report_computes_missing_motion_and_compares_gps(tmp_path) -> None:
    from truebox.generator.gps import simulate_gps_log

    rng = np.random.default_rng(1)
    table = small_table(rng, with_motion=False)
    sel = table.filter(pa.compute.equal(table[T.TRACK_ID], 3))
    t = sel[T.TIME_S].to_numpy()
    xy = np.stack([sel[T.X_M].to_numpy(), sel[T.Y_M].to_numpy()], axis=1)
    origin = (42.3, -83.7)
    sim = simulate_gps_log(t, xy, origin=origin, rng=rng, offset_s=0.0, noise_m=0.05, drift_m=0.3)
    summary = build_report(
        table, tmp_path, ReportInputs(reference_points={}, gps=sim.track, gps_point="C", gps_origin=origin),
        max_tracks=0, dpi=40,
    )  # fmt: skip
    assert any("computed here" in n for n in summary["notes"])
    assert (tmp_path / "gps.png").read_bytes()[:8] == PNG
    assert summary["gps"]["track_id"] == 3 and abs(summary["gps"]["offset_s"]) < 0.05
    assert summary["gps"]["noise_std_m"] < 0.1


def test_cli_on_a_capture_folder(tmp_path) -> None:
    from truebox.generator.cli import main

    table = small_table(np.random.default_rng(2))
    cap = tmp_path / "cap"
    cap.mkdir()
    pq.write_table(table, cap / "truth.parquet")
    assert main(["report", str(cap), "--max-tracks", "0"]) == 0  # a capture folder: truth.parquet found
    doc = json.loads((cap / "report" / "summary.json").read_text())
    assert doc["n_tracks"] == 2 and doc["files"] == ["trajectories.png", "summary.json", "summary.md"]
    assert main(["report", str(tmp_path / "nothing")]) == 1
    assert main(["report", "--tracks", str(tmp_path / "missing.parquet")]) == 1


def test_summary_without_motion_columns() -> None:
    table = small_table(np.random.default_rng(3), with_motion=False)
    s = summarize_tracks(table)
    assert s["n_tracks"] == 2 and s["tracks"][0]["path_length_m"] > 30
    assert reference_offsets_from_table(table) == {}
