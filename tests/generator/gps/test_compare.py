"""Clock offset, drift/noise split and track choice on simulated logs with known truth."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from truebox.generator.gps import compare_gps, estimate_clock_offset, low_pass, read_gps, simulate_gps_log, write_gps_csv
from truebox.generator.kinematics import add_kinematics
from truebox.generator.spec import KinematicsSpec
from truebox.schemas import tracks as T

ORIGIN = (42.2995, -83.6985)
D_T = 3.49


def drive(t: np.ndarray, v_max: float, turn_at: float, sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerate, slow for a turn, speed up again: C position and yaw (closed form sampled finely)."""
    v = np.minimum(1.0 + 0.9 * t, v_max) * (1.0 - 0.5 * np.exp(-(((t - turn_at) / 3.0) ** 2)))
    om = sign * 0.25 * np.exp(-(((t - turn_at) / 2.5) ** 2))
    dt = np.diff(t, prepend=t[0])
    psi = 0.4 + np.cumsum(om * dt)
    return np.cumsum(v * np.cos(psi) * dt), np.cumsum(v * np.sin(psi) * dt), psi


def tracks_table(rng: np.random.Generator) -> tuple[pa.Table, dict]:
    t = np.arange(0, 30.0, 1 / 30)
    parts, truth = [], {}
    for tid, (v_max, turn_at, sign) in enumerate([(9.0, 14.0, 1.0), (6.0, 8.0, -1.0)]):
        x, y, psi = drive(t, v_max, turn_at, sign)
        x, y = x + 20.0 * tid, y - 10.0 * tid
        truth[tid] = (x + D_T * np.cos(psi), y + D_T * np.sin(psi))
        n = t.size
        parts.append(pa.table({
            T.FRAME: np.arange(n), T.TIME_S: t, T.TRACK_ID: np.full(n, tid), T.CLASS: ["truck"] * n,
            T.X_M: x + rng.normal(0, 0.03, n), T.Y_M: y + rng.normal(0, 0.03, n), T.YAW_RAD: psi + rng.normal(0, 0.004, n),
        }))  # fmt: skip
    table = add_kinematics(pa.concat_tables(parts), KinematicsSpec(smoother="savgol", window_s=0.7), {"T": D_T})
    return table, {"t": t, "antenna": truth}


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(11)
    table, truth = tracks_table(rng)
    antenna = np.stack(truth["antenna"][0], axis=1)
    sim = simulate_gps_log(truth["t"], antenna, origin=ORIGIN, rng=rng, offset_s=-2.37, drift_m=2.5, noise_m=0.3)
    return table, sim


def test_offset_drift_and_noise_are_recovered(scene, tmp_path) -> None:
    table, sim = scene
    gps = read_gps(write_gps_csv(sim.track, tmp_path / "gps.csv"))  # through the file format too
    c = compare_gps(table, gps, "T", origin=ORIGIN)
    assert c.track_id == 0  # chosen by speed correlation, not told
    assert abs(c.offset_s - sim.offset_s) < 0.1  # within one 10 Hz sample
    assert abs(c.offset_s - sim.offset_s) < 0.02  # and in fact well below it
    assert c.offset_score > 0.99
    # The compared fixes are those whose drone time falls inside the track.
    idx = np.searchsorted(gps.time_s, c.time_s - c.offset_s - 1e-6)
    np.testing.assert_allclose(gps.time_s[idx], c.time_s - c.offset_s, atol=1e-6)
    true_drift, true_noise = sim.drift_m[idx], sim.noise_m[idx]
    drift_rms = np.sqrt(np.mean(np.sum(true_drift**2, axis=1)))
    assert np.sqrt(np.mean(np.sum((c.drift_m - true_drift) ** 2, axis=1))) < 0.1 * drift_rms
    s = c.summary()
    assert s["noise_std_m"] == pytest.approx(true_noise.std(), rel=0.1)
    assert s["speed_rmse_mps"] < 0.15 and s["heading_rmse_rad"] < 0.05
    assert s["drift_max_m"] > 1.0


def test_known_offset_and_explicit_track(scene) -> None:
    table, sim = scene
    c = compare_gps(table, sim.track, "T", origin=ORIGIN, track_id=0, offset_s=sim.offset_s)
    assert c.offset_s == sim.offset_s and c.track_id == 0
    np.testing.assert_allclose(c.gps_xy_m - c.drone_xy_m, c.position_error_m)
    np.testing.assert_allclose(c.drift_m + c.noise_m, c.position_error_m)


def test_missing_point_columns_are_named(scene) -> None:
    table, sim = scene
    with pytest.raises(ValueError, match="missing column.*Q_x_m"):
        compare_gps(table, sim.track, "Q", origin=ORIGIN, track_id=0)


def test_clock_offset_sub_sample_on_a_sine_speed() -> None:
    td = np.arange(0, 40, 1 / 60)
    tg = np.arange(0, 40, 0.1) + 0.013
    true = 1.234
    speed = lambda t: 5 + 2 * np.sin(0.5 * t) + np.sin(1.3 * t)  # noqa: E731
    off, score = estimate_clock_offset(td, speed(td), tg, speed(tg + true))
    assert off == pytest.approx(true, abs=0.005) and score > 0.999


def test_low_pass_keeps_a_line_and_removes_white_noise() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(0, 30, 0.1)
    line = np.stack([0.1 * t - 1.0, -0.05 * t], axis=1)
    out = low_pass(t, line, 8.0)
    np.testing.assert_allclose(out, line, atol=1e-9)  # ends included
    noisy = low_pass(t, line + rng.normal(0, 0.5, line.shape), 8.0)
    assert np.std(noisy - line) < 0.12


def test_clock_offset_in_a_long_log() -> None:
    """A 20 min log on an epoch clock against a 40 s capture starting at 0."""
    tg = 1.7e9 + np.arange(0, 1200, 0.1)
    rng = np.random.default_rng(3)
    # A speed history with structure on the scale of seconds.
    knots = rng.uniform(0, 12, 241)
    speed = lambda t: np.interp(t, np.arange(241) * 5.0, knots)  # noqa: E731
    true = -(1.7e9 + 613.37)  # the capture starts 613.37 s into the log
    td = np.arange(0, 40, 1 / 30)
    off, score = estimate_clock_offset(td, speed(td - true - 1.7e9), tg, speed(tg - 1.7e9))
    assert off == pytest.approx(true, abs=0.02) and score > 0.99
