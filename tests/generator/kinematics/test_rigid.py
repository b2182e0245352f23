"""Closed-form trajectories: every derived quantity against its formula, for every smoother."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from truebox.generator.geometry import wrap_angle
from truebox.generator.kinematics import add_kinematics, compute_kinematics, motion_columns
from truebox.generator.spec import KinematicsSpec
from truebox.schemas import tracks as T

REFS = {"T": 3.49, "R": -2.21}
SMOOTHERS = [
    KinematicsSpec(smoother="moving_average", window=21),
    KinematicsSpec(smoother="savgol", window_s=0.5, polyorder=2),
    KinematicsSpec(smoother="rts"),
]
IDS = ["moving_average", "savgol", "rts"]


def uneven_times(n: int, fps: float, rng: np.random.Generator, drop: slice | None = None) -> np.ndarray:
    """Frame times with +-20 % jitter and, optionally, a run of dropped frames."""
    t = (np.arange(n) + rng.uniform(-0.2, 0.2, n)) / fps
    keep = np.ones(n, bool)
    if drop is not None:
        keep[drop] = False
    return t[keep]


def circle(t: np.ndarray, v: float, omega: float, d_rear: float, psi0: float = 0.3):
    """Bicycle model on a circle: the rear axle R (at d_rear from C) moves along the yaw, C does not.

    Returns x_C, y_C, psi (all ``(n,)``).
    """
    psi = psi0 + omega * t
    rho = v / omega
    xr = 5.0 + rho * np.sin(psi)
    yr = -2.0 - rho * np.cos(psi)
    return xr - d_rear * np.cos(psi), yr - d_rear * np.sin(psi), psi


def inner(a: np.ndarray, t: np.ndarray, margin_s: float = 0.6) -> np.ndarray:
    return a[(t > t[0] + margin_s) & (t < t[-1] - margin_s)]


@pytest.mark.parametrize("spec", SMOOTHERS, ids=IDS)
def test_straight_line_constant_speed_uneven_steps(spec: KinematicsSpec) -> None:
    rng = np.random.default_rng(1)
    t = uneven_times(300, 30.0, rng, drop=slice(100, 108))
    psi = 2.5
    v = 7.0
    x, y = 1.0 + v * t * np.cos(psi), -4.0 + v * t * np.sin(psi)
    k = compute_kinematics(t, x, y, wrap_angle(np.full_like(t, psi)), reference_points=REFS, spec=spec)
    for p in ("", "T_", "R_"):
        np.testing.assert_allclose(inner(k[p + T.SPEED_MPS], t), v, atol=2e-3)
        np.testing.assert_allclose(inner(k[p + T.V_LAT_MPS], t), 0.0, atol=2e-3)
        np.testing.assert_allclose(inner(k[p + T.HEADING_RAD], t), psi, atol=1e-3)
        np.testing.assert_allclose(inner(k[p + T.SLIP_RAD], t), 0.0, atol=1e-3)
        np.testing.assert_allclose(inner(k[p + T.A_LON_MPS2], t), 0.0, atol=0.02)
    np.testing.assert_allclose(inner(k[T.YAW_RATE_RADPS], t), 0.0, atol=1e-6)
    np.testing.assert_allclose(k["T_x_m"], x + 3.49 * np.cos(psi))
    np.testing.assert_allclose(k["R_y_m"], y - 2.21 * np.sin(psi))


@pytest.mark.parametrize("spec", SMOOTHERS, ids=IDS)
def test_circle_constant_yaw_rate_bicycle_relations(spec: KinematicsSpec) -> None:
    rng = np.random.default_rng(2)
    t = uneven_times(400, 30.0, rng)
    v, om, d_r = 6.0, 0.35, REFS["R"]
    x, y, psi = circle(t, v, om, d_r)
    k = compute_kinematics(t, x, y, wrap_angle(psi), reference_points=REFS, spec=spec)
    tol = 0.02
    np.testing.assert_allclose(inner(k[T.YAW_RATE_RADPS], t), om, atol=2e-3)
    # Rear axle: no slip, heading is the yaw (paper: theta_R ~ psi).
    np.testing.assert_allclose(inner(k["R_v_lat_mps"], t), 0.0, atol=tol)
    np.testing.assert_allclose(inner(wrap_angle(k["R_heading_rad"] - psi), t), 0.0, atol=3e-3)
    np.testing.assert_allclose(inner(k["R_speed_mps"], t), v, atol=tol)
    # Every point: v_lat = omega * (d - d_R), speed from the rigid-body formula.
    for p, d in (("", 0.0), ("T_", REFS["T"])):
        np.testing.assert_allclose(inner(k[p + T.V_LAT_MPS], t), om * (d - d_r), atol=tol)
        np.testing.assert_allclose(inner(k[p + T.SPEED_MPS], t), np.hypot(v, om * (d - d_r)), atol=tol)
        beta = np.arctan2(om * (d - d_r), v)
        np.testing.assert_allclose(inner(k[p + T.SLIP_RAD], t), beta, atol=3e-3)
    # Left turn: the front point has the largest heading, the rear the smallest.
    th = {p: inner(np.unwrap(k[p + T.HEADING_RAD]), t) for p in ("T_", "", "R_")}
    assert np.all(th["T_"] > th[""]) and np.all(th[""] > th["R_"])
    # Centripetal acceleration of R is v * omega across the body; its along-body part is 0.
    np.testing.assert_allclose(inner(k["R_a_lat_mps2"], t, 1.0), v * om, atol=0.05)
    np.testing.assert_allclose(inner(k["R_a_lon_mps2"], t, 1.0), 0.0, atol=0.05)
    # Rigid body: v_lon identical at every point, v_lat differs by omega * d.
    np.testing.assert_array_equal(k["T_v_lon_mps"], k[T.V_LON_MPS])
    np.testing.assert_array_equal(k["R_v_lon_mps"], k[T.V_LON_MPS])
    np.testing.assert_allclose(k["T_v_lat_mps"] - k["R_v_lat_mps"], k[T.YAW_RATE_RADPS] * (REFS["T"] - d_r), atol=1e-12)


@pytest.mark.parametrize("spec", SMOOTHERS, ids=IDS)
def test_stop_gives_zero_speed_and_nan_heading(spec: KinematicsSpec) -> None:
    t = np.arange(0, 12.0, 1 / 30)
    v0, decel = 6.0, 2.0
    t_stop = v0 / decel
    tau = np.minimum(t, t_stop)
    s = v0 * tau - 0.5 * decel * tau**2
    psi = -1.0
    x, y = s * np.cos(psi), s * np.sin(psi)
    k = compute_kinematics(t, x, y, np.full_like(t, psi), reference_points=REFS, spec=spec)
    still = t > t_stop + 1.5
    np.testing.assert_allclose(k[T.SPEED_MPS][still], 0.0, atol=0.01)
    assert np.isnan(k[T.HEADING_RAD][still]).all() and np.isnan(k["T_slip_rad"][still]).all()
    braking = (t > 0.8) & (t < t_stop - 0.8)
    np.testing.assert_allclose(k[T.SPEED_MPS][braking], v0 - decel * t[braking], atol=0.03)
    np.testing.assert_allclose(k[T.A_LON_MPS2][braking], -decel, atol=0.15)
    np.testing.assert_allclose(k[T.HEADING_RAD][braking], psi, atol=1e-3)


def test_causal_moving_average_uses_only_the_past() -> None:
    t = np.arange(200) / 30.0
    x = np.where(t < 4.0, 0.0, (t - 4.0) * 5.0)
    spec = KinematicsSpec(smoother="causal_moving_average", window=21)
    k = compute_kinematics(t, x, np.zeros_like(t), np.zeros_like(t), reference_points={}, spec=spec)
    before = t < 4.0 - 1e-9
    np.testing.assert_array_equal(k[T.VX_MPS][before], 0.0)
    later = t > 4.0 + 21 / 30.0 + 0.05
    np.testing.assert_allclose(k[T.VX_MPS][later], 5.0, atol=1e-9)


def test_moving_average_is_the_papers_on_an_even_grid_and_shrinks_at_the_ends() -> None:
    from truebox.generator.kinematics import MovingAverageSmoother

    rng = np.random.default_rng(6)
    t = np.arange(60) / 60.0
    y = rng.normal(size=t.size)
    avg, _ = MovingAverageSmoother(window=21).average(t, y)
    np.testing.assert_allclose(avg[10:-10], np.convolve(y, np.ones(21) / 21, mode="valid"), atol=1e-12)
    # Sample 3 averages 7 samples (3 each side), the first and last are raw.
    assert avg[3] == pytest.approx(y[:7].mean()) and avg[0] == pytest.approx(y[0]) and avg[-1] == pytest.approx(y[-1])


def test_noise_is_reduced_and_rts_tracks_the_path() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(600) / 30.0
    v, om, d_r = 8.0, 0.25, -1.6
    x, y, psi = circle(t, v, om, d_r)
    xn, yn = x + rng.normal(0, 0.03, t.size), y + rng.normal(0, 0.03, t.size)
    pn = psi + rng.normal(0, 0.004, t.size)
    for spec in SMOOTHERS:
        k = compute_kinematics(t, xn, yn, wrap_angle(pn), reference_points={"R": d_r}, spec=spec)
        err = inner(k[T.SPEED_MPS], t) - np.hypot(v, -om * d_r)
        assert np.sqrt(np.mean(err**2)) < 0.06, spec.smoother
        assert np.sqrt(np.mean(inner(k[T.YAW_RATE_RADPS] - om, t) ** 2)) < 0.012, spec.smoother


def test_bad_time_stamps_are_named() -> None:
    t = np.array([0.0, 0.1, 0.1, 0.2])
    with pytest.raises(ValueError, match="strictly increasing"):
        compute_kinematics(t, t, t, t, reference_points={}, spec=KinematicsSpec())


def test_non_finite_rows_come_back_nan() -> None:
    t = np.arange(60) / 30.0
    x = 3.0 * t
    x[10] = np.nan
    k = compute_kinematics(t, x, np.zeros_like(t), np.zeros_like(t), reference_points={}, spec=KinematicsSpec())
    assert np.isnan(k[T.SPEED_MPS][10])
    np.testing.assert_allclose(inner(k[T.SPEED_MPS], t, 0.5), 3.0, atol=1e-6)


def _table(rng: np.random.Generator) -> tuple[pa.Table, dict]:
    parts = []
    truth = {}
    for tid, (v, om) in enumerate([(5.0, 0.3), (9.0, -0.2)]):
        t = np.arange(0, 6.0, 1 / 30) + 0.5 * tid
        x, y, psi = circle(t, v, om, -1.5)
        truth[tid] = (t, x, y, wrap_angle(psi))
        n = t.size
        parts.append({
            T.FRAME: np.arange(n), T.TIME_S: t, T.TRACK_ID: np.full(n, tid), T.CLASS: ["car"] * n,
            T.LENGTH_M: np.full(n, 4.5), T.WIDTH_M: np.full(n, 1.8), T.X_M: x, T.Y_M: y, T.YAW_RAD: wrap_angle(psi),
        })  # fmt: skip
    table = pa.concat_tables([pa.table(p) for p in parts])
    table = table.take(rng.permutation(table.num_rows))
    table = table.append_column("note", pa.array(["x"] * table.num_rows))
    return table, truth


def test_add_kinematics_per_track_in_input_order() -> None:
    rng = np.random.default_rng(4)
    table, truth = _table(rng)
    spec = KinematicsSpec(smoother="savgol", window_s=0.5)
    out = add_kinematics(table, spec, {"R": -1.5})
    schema = T.tracks_schema(["R"], with_drone_view=False)
    assert out.num_rows == table.num_rows
    assert out.column_names[-1] == "note"
    for f in schema:
        assert out.schema.field(f.name).type == f.type
    np.testing.assert_array_equal(out[T.TIME_S].to_numpy(), table[T.TIME_S].to_numpy())
    ids = out[T.TRACK_ID].to_numpy()
    for tid, (t, x, y, psi) in truth.items():
        sel = ids == tid
        order = np.argsort(out[T.TIME_S].to_numpy()[sel])
        ref = compute_kinematics(t, x, y, psi, reference_points={"R": -1.5}, spec=spec)
        for c in motion_columns({"R": -1.5}):
            np.testing.assert_allclose(out[c].to_numpy()[sel][order], ref[c], err_msg=c)


def test_add_kinematics_errors_name_the_problem() -> None:
    table, _ = _table(np.random.default_rng(5))
    with pytest.raises(ValueError, match="missing column.*yaw_rad"):
        add_kinematics(table.drop_columns([T.YAW_RAD]), KinematicsSpec(), {})
    dup = pa.concat_tables([table.slice(0, 3), table.slice(0, 3)])
    with pytest.raises(ValueError, match="repeated time_s"):
        add_kinematics(dup, KinematicsSpec(), {})


def test_spec_accepts_rts_noise_keys(tmp_path) -> None:
    from truebox.generator.spec import SpecError, parse_spec

    base = {"name": "x", "drone": {"video": "v.mp4", "background": "median"}, "ground": {"px_per_m": 10}}
    spec = parse_spec({**base, "kinematics": {"smoother": "rts", "rts_curvature_psd": 0.01}}, tmp_path / "s.json", check_files=False)
    assert spec.kinematics.rts_curvature_psd == 0.01 and spec.kinematics.rts_position_noise_m is None
    with pytest.raises(SpecError, match="rts_jerk_psd"):
        parse_spec({**base, "kinematics": {"rts_jerk_psd": -1}}, tmp_path / "s.json", check_files=False)


@pytest.mark.parametrize("smoother", ["causal_moving_average", "savgol", "rts"])
def test_causal_smoothers_ignore_the_future(smoother: str) -> None:
    rng = np.random.default_rng(7)
    t = np.arange(240) / 30.0
    x, y, psi = circle(t, 5.0, 0.2, -1.2)
    x = x + rng.normal(0, 0.02, t.size)
    spec = KinematicsSpec(smoother=smoother, causal=True, window_s=0.5)
    a = compute_kinematics(t, x, y, psi, reference_points={}, spec=spec)
    x2 = x.copy()
    x2[150:] += 3.0  # change only the future of sample 149
    b = compute_kinematics(t, x2, y, psi, reference_points={}, spec=spec)
    np.testing.assert_allclose(a[T.SPEED_MPS][:150], b[T.SPEED_MPS][:150], rtol=0, atol=1e-9)
    assert not np.allclose(a[T.SPEED_MPS][150:], b[T.SPEED_MPS][150:])


def test_rts_standstill_has_no_yaw_rate_and_finds_the_no_slip_point() -> None:
    from truebox.generator.kinematics import MovingAverageSmoother, RtsSmoother

    rng = np.random.default_rng(8)
    t = np.arange(0, 10, 1 / 30)
    n = t.size
    pose = (2.0 + rng.normal(0, 0.03, n), rng.normal(0, 0.03, n), 0.5 + rng.normal(0, 0.004, n))
    sm = RtsSmoother().smooth(t, *pose)
    ma = MovingAverageSmoother(window=21).smooth(t, *pose)
    # A vehicle that does not move does not turn: far below the paper's average.
    assert np.std(sm.yaw_rate_radps) < 0.004 and np.std(sm.yaw_rate_radps) < 0.2 * np.std(ma.yaw_rate_radps)
    x, y, psi = circle(t, 6.0, 0.3, -2.0)
    k = compute_kinematics(t, x + rng.normal(0, 0.02, n), y + rng.normal(0, 0.02, n), psi + rng.normal(0, 0.003, n),
                           reference_points={"R": -2.0}, spec=KinematicsSpec(smoother="rts"))  # fmt: skip
    np.testing.assert_allclose(inner(k[T.V_LAT_MPS], t, 1.5), 0.3 * 2.0, atol=0.03)  # w_C = omega * l, l = 2 m


def test_noise_estimate_from_third_differences() -> None:
    from truebox.generator.kinematics import estimate_noise_std

    rng = np.random.default_rng(9)
    t = np.arange(0, 20, 1 / 30)
    signal = 3.0 * np.sin(0.4 * t) + 0.5 * t
    assert estimate_noise_std(t, signal + rng.normal(0, 0.03, t.size)) == pytest.approx(0.03, rel=0.1)


@pytest.mark.parametrize("rate, ramp_s, held", [(-1.2, 0.3, 10), (-0.9, 0.1, 8)])
def test_rts_follows_a_sharp_turn_begun_while_the_box_lagged(rate: float, ramp_s: float, held: int) -> None:
    """A car turns into a side street at 6.9 m/s; its box kept the old angle for a third of a second.

    Every measurement of the turn is far from what a stiff model predicts: a
    smoother that took them for outliers would explain the curving path by
    slip and turn the body the wrong way.
    """
    from truebox.generator.kinematics import RtsSmoother

    t = np.arange(90) / 30.0
    om = rate * np.clip((t - t[47]) / ramp_s, 0.0, 1.0)
    psi = np.r_[0.0, np.cumsum(om[1:]) / 30.0]
    x, y = np.r_[0.0, np.cumsum(6.9 * np.cos(psi[1:])) / 30.0], np.r_[0.0, np.cumsum(6.9 * np.sin(psi[1:])) / 30.0]
    for seed in range(3):
        rng = np.random.default_rng(seed)
        meas = psi + rng.normal(0, 0.004, t.size)
        meas[47 : 47 + held] = psi[47] + rng.normal(0, 0.004, held)  # the lag
        sm = RtsSmoother().smooth(t, x + rng.normal(0, 0.007, t.size), y + rng.normal(0, 0.007, t.size), meas)
        err = np.sqrt(np.mean((sm.yaw_rad - psi) ** 2))
        assert err < np.sqrt(np.mean((meas - psi) ** 2)), seed  # never worse than the boxes themselves
        assert np.rad2deg(err) < 1.5, seed
        assert np.all(sm.yaw_rate_radps[70:] < 0.5 * rate), seed  # turning the right way, at about its rate
