import numpy as np
import pytest

from truebox.generator.synth.motion import (
    BicycleTrajectory,
    Ramp,
    SplineTrajectory,
    point_motion,
    ramp_integral,
    ramp_slope,
    ramp_value,
)


def _fd(f, t, h=1e-4):
    return (f(t + h) - f(t - h)) / (2 * h)


def test_ramp_integral_and_slope_match_numerics():
    ramps = (Ramp(1.0, 2.0, 3.0), Ramp(4.0, 1.5, -2.0))
    x = np.linspace(-1.0, 7.0, 81)
    fine = np.linspace(0.0, 7.0, 70001)
    vals = ramp_value(ramps, 0.5, fine)
    cum = np.concatenate([[0.0], np.cumsum((vals[1:] + vals[:-1]) / 2 * np.diff(fine))])
    xi = x[x >= 0]
    np.testing.assert_allclose(ramp_integral(ramps, 0.5, xi), np.interp(xi, fine, cum), atol=1e-7)
    np.testing.assert_allclose(ramp_slope(ramps, x), _fd(lambda z: ramp_value(ramps, 0.5, z), x), atol=1e-6)
    assert ramp_value(ramps, 0.5, np.array([10.0]))[0] == pytest.approx(1.5)


def _turning_truck():
    return BicycleTrajectory(
        start_xy_m=(40.0, 1.8), start_yaw_rad=np.pi, start_s_m=-3.0, speed_mps=7.0,
        speed_ramps=(Ramp(1.0, 2.0, -3.0), Ramp(5.0, 2.0, 2.5)),
        curvature_ramps=(Ramp(25.0, 4.0, 1 / 11.0), Ramp(25.0 + np.pi / 2 * 11.0, 4.0, -1 / 11.0)),
        rear_axle_m=-2.21,
    )  # fmt: skip


def test_bicycle_derivatives_are_exact():
    traj = _turning_truck()
    t = np.linspace(0.0, 9.0, 37)
    m = traj.motion(t)
    np.testing.assert_allclose(m.v_mps, _fd(lambda z: traj.motion(z).xy_m, t), atol=1e-5)
    np.testing.assert_allclose(m.a_mps2, _fd(lambda z: traj.motion(z).v_mps, t), atol=1e-5)
    np.testing.assert_allclose(m.yaw_rate_radps, _fd(lambda z: traj.motion(z).yaw_rad, t), atol=1e-7)
    np.testing.assert_allclose(m.yaw_acc_radps2, _fd(lambda z: traj.motion(z).yaw_rate_radps, t), atol=1e-5)
    # the whole turn is a quarter turn to the left
    end = traj.motion(np.array([30.0]))
    assert end.yaw_rad[0] == pytest.approx(1.5 * np.pi, abs=1e-9)


def test_rear_axle_has_no_lateral_slip_and_front_is_faster_in_a_turn():
    traj = _turning_truck()
    m = traj.motion(np.linspace(3.0, 6.0, 20))
    rear = point_motion(m, -2.21)
    front = point_motion(m, 3.49)
    np.testing.assert_allclose(rear.v_lat_mps, 0.0, atol=1e-9)
    np.testing.assert_allclose(front.v_lon_mps, rear.v_lon_mps, atol=1e-12)
    turning = np.abs(m.yaw_rate_radps) > 0.05
    assert turning.any() and (front.speed_mps[turning] > rear.speed_mps[turning]).all()


def test_shifted_trajectory_is_the_same_motion_later():
    traj = _turning_truck()
    t = np.linspace(0.0, 4.0, 9)
    a, b = traj.motion(t + 2.5), traj.shifted(2.5).motion(t)
    np.testing.assert_allclose(a.xy_m, b.xy_m, atol=1e-9)
    np.testing.assert_allclose(a.v_mps, b.v_mps, atol=1e-12)


def test_standstill_gives_nan_heading_and_slip():
    parked = BicycleTrajectory((0.0, 0.0), 0.3, 0.0, 0.0, (), (), -1.3)
    p = point_motion(parked.motion(np.arange(3.0)), 1.0, standstill_speed_mps=0.2)
    assert np.isnan(p.heading_rad).all() and np.isnan(p.slip_rad).all()
    np.testing.assert_allclose(p.speed_mps, 0.0)


def test_spline_trajectory_derivatives():
    knots = np.linspace(0.0, 4.0, 41)
    xy = np.stack([3 * knots + 0.2 * knots**2, np.sin(knots)], axis=-1)
    yaw = 0.3 * knots
    tr = SplineTrajectory(knots, xy, yaw)
    t = np.linspace(0.5, 3.5, 13)
    m = tr.motion(t)
    np.testing.assert_allclose(m.v_mps, _fd(lambda z: tr.motion(z).xy_m, t), atol=1e-6)
    np.testing.assert_allclose(m.yaw_rate_radps, 0.3, atol=1e-6)
