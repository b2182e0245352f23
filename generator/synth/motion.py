"""Analytic rigid-body motion of synthetic vehicles.

Two trajectory kinds, both evaluated in closed form (or by quadrature accurate
to ~1e-12 m), so the truth is exact and not a finite difference:

* :class:`BicycleTrajectory`: a kinematic bicycle whose rear-axle centre R
  follows a path of smoothly varying curvature ``kappa(s)`` at a smoothly
  varying speed ``v(t)``; the body axis is tangent to the path at R (no
  lateral slip at the rear axle), so ``yaw_rate = v * kappa``.
* :class:`SplineTrajectory`: C position and yaw as cubic splines through
  sampled states (real tracks); every derivative is the spline's.

Both return a :class:`BodyMotion` at the box centre C; :func:`point_motion`
moves it to any point on the body axis with the rigid-body relations
``v_P = v_C + w x r`` and ``a_P = a_C + w' x r - w^2 r``.

Frames and units: ground frame X east, Y north, metres, seconds; yaw CCW from
+X in radians (unwrapped here, wrapped only when written).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from truebox.generator.geometry import wrap_angle

__all__ = [
    "Ramp",
    "ramp_value",
    "ramp_integral",
    "ramp_slope",
    "BodyMotion",
    "PointMotion",
    "BicycleTrajectory",
    "SplineTrajectory",
    "point_motion",
]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True)
class Ramp:
    """A smooth step of height ``delta`` from ``start`` over ``duration`` (quintic smootherstep).

    Used along time (speed, seconds) and along arc length (curvature, metres).
    """

    start: float
    duration: float
    delta: float


def _smoother(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smootherstep S(x) = 6x^5 - 15x^4 + 10x^3 on [0, 1], its integral and derivative."""
    xc = np.clip(x, 0.0, 1.0)
    s = xc**3 * (xc * (6.0 * xc - 15.0) + 10.0)
    integ = np.where(x <= 0.0, 0.0, np.where(x >= 1.0, x - 0.5, xc**4 * (xc * (xc - 3.0) + 2.5)))
    ds = np.where((x > 0.0) & (x < 1.0), 30.0 * xc**2 * (xc - 1.0) ** 2, 0.0)
    return s, integ, ds


def ramp_value(ramps: tuple[Ramp, ...], base: float, x: np.ndarray) -> np.ndarray:
    """``base + sum(delta_i * S((x - start_i) / duration_i))``."""
    x = np.asarray(x, dtype=np.float64)
    out = np.full_like(x, base)
    for r in ramps:
        out = out + r.delta * _smoother((x - r.start) / r.duration)[0]
    return out


def ramp_integral(ramps: tuple[Ramp, ...], base: float, x: np.ndarray) -> np.ndarray:
    """Integral of :func:`ramp_value` from 0 to ``x`` (exact, piecewise polynomial)."""
    x = np.asarray(x, dtype=np.float64)
    out = base * x
    for r in ramps:
        out = out + r.delta * r.duration * (_smoother((x - r.start) / r.duration)[1] - _smoother(np.array(-r.start / r.duration))[1])
    return out


def ramp_slope(ramps: tuple[Ramp, ...], x: np.ndarray) -> np.ndarray:
    """Derivative of :func:`ramp_value` with respect to ``x``."""
    x = np.asarray(x, dtype=np.float64)
    out = np.zeros_like(x)
    for r in ramps:
        out = out + r.delta / r.duration * _smoother((x - r.start) / r.duration)[2]
    return out


@dataclass(frozen=True)
class BodyMotion:
    """Exact motion of a rigid body at its box centre C, at ``n`` times.

    Attributes:
        time_s: ``(n,)`` drone-clock times.
        xy_m: ``(n, 2)`` C position, ground frame.
        yaw_rad: ``(n,)`` unwrapped yaw.
        v_mps: ``(n, 2)`` C velocity, ground frame.
        a_mps2: ``(n, 2)`` C acceleration, ground frame.
        yaw_rate_radps: ``(n,)``.
        yaw_acc_radps2: ``(n,)``.
    """

    time_s: np.ndarray
    xy_m: np.ndarray
    yaw_rad: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    yaw_rate_radps: np.ndarray
    yaw_acc_radps2: np.ndarray


@dataclass(frozen=True)
class PointMotion:
    """Motion of one point of the body axis (offset from C, metres, + ahead), at ``n`` times.

    ``heading_rad`` and ``slip_rad`` are NaN where ``speed_mps`` is below the
    standstill speed; ``a_lon``/``a_lat`` are the acceleration's components
    along / across the body axis (+ ahead, + left).
    """

    xy_m: np.ndarray
    v_mps: np.ndarray
    speed_mps: np.ndarray
    v_lon_mps: np.ndarray
    v_lat_mps: np.ndarray
    heading_rad: np.ndarray
    slip_rad: np.ndarray
    a_lon_mps2: np.ndarray
    a_lat_mps2: np.ndarray


def point_motion(m: BodyMotion, offset_m: float, standstill_speed_mps: float = 0.2) -> PointMotion:
    """Rigid-body transfer of :class:`BodyMotion` from C to ``C + offset_m * forward``."""
    c, s = np.cos(m.yaw_rad), np.sin(m.yaw_rad)
    fwd = np.stack([c, s], axis=-1)
    left = np.stack([-s, c], axis=-1)
    w, dw = m.yaw_rate_radps[:, None], m.yaw_acc_radps2[:, None]
    xy = m.xy_m + offset_m * fwd
    v = m.v_mps + w * offset_m * left
    a = m.a_mps2 + dw * offset_m * left - w**2 * offset_m * fwd
    speed = np.hypot(v[:, 0], v[:, 1])
    v_lon = (v * fwd).sum(axis=1)
    v_lat = (v * left).sum(axis=1)
    moving = speed >= standstill_speed_mps
    heading = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), np.nan)
    slip = np.where(moving, wrap_angle(heading - m.yaw_rad), np.nan)
    return PointMotion(
        xy_m=xy, v_mps=v, speed_mps=speed, v_lon_mps=v_lon, v_lat_mps=v_lat,
        heading_rad=np.where(moving, wrap_angle(heading), np.nan), slip_rad=slip,
        a_lon_mps2=(a * fwd).sum(axis=1), a_lat_mps2=(a * left).sum(axis=1),
    )  # fmt: skip


@dataclass(frozen=True)
class BicycleTrajectory:
    """Kinematic bicycle: rear axle R on a path of curvature ``kappa(s)``, speed ``v(t)``.

    Attributes:
        start_xy_m: ``(2,)`` position of R at arc length 0.
        start_yaw_rad: path direction at arc length 0.
        start_s_m: arc length of R at t = 0 (negative: still upstream).
        speed_mps: speed of R at t = 0; ``speed_ramps`` change it (along time, s).
        curvature_ramps: changes of curvature (1/m) along arc length (m); 0 at s = 0.
        rear_axle_m: offset of R from C along the body axis (negative: behind C).
    """

    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    start_s_m: float
    speed_mps: float
    speed_ramps: tuple[Ramp, ...]
    curvature_ramps: tuple[Ramp, ...]
    rear_axle_m: float

    def speed(self, t: np.ndarray) -> np.ndarray:
        return ramp_value(self.speed_ramps, self.speed_mps, t)

    def shifted(self, t0: float) -> "BicycleTrajectory":
        """The same motion with time origin moved to ``t0``: ``new.motion(t) == old.motion(t + t0)``."""
        s0 = float(self.arc_length(np.array([t0]))[0])
        ramps = tuple(Ramp(r.start - t0, r.duration, r.delta) for r in self.speed_ramps)
        return dataclasses.replace(self, start_s_m=s0, speed_ramps=ramps)

    def arc_length(self, t: np.ndarray) -> np.ndarray:
        return self.start_s_m + ramp_integral(self.speed_ramps, self.speed_mps, t)

    def path_yaw(self, s: np.ndarray) -> np.ndarray:
        return self.start_yaw_rad + ramp_integral(self.curvature_ramps, 0.0, s)

    def path_xy(self, s: np.ndarray) -> np.ndarray:
        """``(n, 2)`` position of R at arc lengths ``s``, by 8-point Gauss-Legendre per 0.5 m piece."""
        s = np.asarray(s, dtype=np.float64)
        out = np.zeros(s.shape + (2,))
        pieces = np.maximum(1, np.ceil(np.abs(s) / 0.5)).astype(int)
        for i, (si, ni) in enumerate(zip(s.ravel(), pieces.ravel())):
            edges = np.linspace(0.0, si, ni + 1)
            a, b = edges[:-1, None], edges[1:, None]
            nodes = 0.5 * (b - a) * _GL_X[None, :] + 0.5 * (a + b)
            psi = self.path_yaw(nodes)
            wts = 0.5 * (b - a) * _GL_W[None, :]
            out.reshape(-1, 2)[i] = [(wts * np.cos(psi)).sum(), (wts * np.sin(psi)).sum()]
        return out + np.asarray(self.start_xy_m)

    def motion(self, t: np.ndarray) -> BodyMotion:
        """Exact :class:`BodyMotion` at C for drone-clock times ``t`` (n,)."""
        t = np.asarray(t, dtype=np.float64)
        s = self.arc_length(t)
        v = self.speed(t)
        dv = ramp_slope(self.speed_ramps, t)
        kappa = ramp_value(self.curvature_ramps, 0.0, s)
        dkappa = ramp_slope(self.curvature_ramps, s)
        yaw = self.path_yaw(s)
        r_xy = self.path_xy(s)
        w = v * kappa
        dw = dv * kappa + v * v * dkappa
        e = -self.rear_axle_m  # C is e metres ahead of R
        fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)
        xy = r_xy + e * fwd
        vel = v[:, None] * fwd + (w * e)[:, None] * left
        acc = (dv - w * w * e)[:, None] * fwd + (v * w + dw * e)[:, None] * left
        return BodyMotion(t, xy, yaw, vel, acc, w, dw)


@dataclass(frozen=True)
class SplineTrajectory:
    """C position and unwrapped yaw as C2 cubic splines of time (real sampled tracks).

    Attributes:
        knots_s: ``(k,)`` increasing sample times.
        xy_m: ``(k, 2)`` C positions at the knots.
        yaw_rad: ``(k,)`` unwrapped yaw at the knots.
    """

    knots_s: np.ndarray
    xy_m: np.ndarray
    yaw_rad: np.ndarray

    @property
    def t_start(self) -> float:
        return float(self.knots_s[0])

    @property
    def t_end(self) -> float:
        return float(self.knots_s[-1])

    def motion(self, t: np.ndarray) -> BodyMotion:
        """Motion at ``t`` (n,), clamped to the knot range (a held pose outside it)."""
        from scipy.interpolate import CubicSpline

        t = np.clip(np.asarray(t, dtype=np.float64), self.t_start, self.t_end)
        if self.knots_s.shape[0] < 2:
            n = t.shape[0]
            z = np.zeros((n, 2))
            return BodyMotion(t, np.repeat(self.xy_m[:1], n, 0), np.repeat(self.yaw_rad[:1], n), z, z, z[:, 0], z[:, 0])
        bc = "natural" if self.knots_s.shape[0] > 2 else "not-a-knot"
        sx = CubicSpline(self.knots_s, self.xy_m, axis=0, bc_type=bc)
        sy = CubicSpline(self.knots_s, self.yaw_rad, bc_type=bc)
        return BodyMotion(t, sx(t), sy(t), sx(t, 1), sx(t, 2), sy(t, 1), sy(t, 2))
