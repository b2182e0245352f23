"""Smoothers for a rigid body's planar pose (C position and yaw) on real time stamps.

Every smoother takes the measured pose of one track, ``time_s (n,)``, ``x_m (n,)``,
``y_m (n,)`` and the *unwrapped* ``yaw_rad (n,)``, and returns a `SmoothedPose`:
the smoothed pose and its first and second time derivatives, all at the
measurement times. Derivatives are taken with respect to time, never per
frame, so uneven steps and dropped frames need no special case.

Windows are time spans. A window given in frames (``KinematicsSpec.window``) is
converted with the track's nominal frame period (median step), so a run of
dropped frames shortens the sample count inside a window instead of widening
it in time; ``window_s`` gives the span directly.

Smoothers (``KinematicsSpec.smoother``):

- ``moving_average``: the paper's centred average (21 points at 60 fps =
  1/3 s), then central differences. At the ends of a track the window shrinks
  symmetrically (half-width = distance to the nearer end), so the average
  never leans to one side; the first and last samples are thus the raw
  measurements. On uneven steps each mean is placed at the mean time of its
  samples (see `MovingAverageSmoother.average`). Acceleration: the same
  average on the velocity, then its derivative.
- ``causal_moving_average`` (or ``moving_average`` with ``causal: true``): the
  mean of the samples in the past window, backward differences, and the mean
  carried forward from its mean time to the newest sample with that slope
  (online use; no half-window lag in the position, the velocity still lags).
- ``savgol``: Savitzky-Golay as a local least-squares polynomial in time of
  degree ``polyorder`` over each window, evaluated (value, slope, curvature)
  at the sample time. At the ends the window keeps its span and slides
  inwards. With ``causal`` the window is the past only.
- ``rts``: an extended Kalman filter on a planar rigid-body model, forward,
  then a Rauch-Tung-Striebel pass backward (forward only with ``causal``).
  See `RtsSmoother`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from truebox.generator.spec import KinematicsSpec

__all__ = [
    "SmoothedPose",
    "MovingAverageSmoother",
    "SavgolSmoother",
    "RtsSmoother",
    "make_smoother",
    "window_half_width_s",
    "estimate_noise_std",
]


@dataclass(frozen=True)
class SmoothedPose:
    """Smoothed pose of the box centre C and its time derivatives, ground frame.

    All arrays have shape ``(n,)``, one value per input sample.

    Attributes:
        time_s: sample times, seconds.
        x_m, y_m: smoothed position of C, metres (X east, Y north).
        yaw_rad: smoothed yaw, radians, unwrapped (continuous).
        vx_mps, vy_mps: velocity of C, m/s.
        ax_mps2, ay_mps2: acceleration of C, m/s^2.
        yaw_rate_radps: d yaw / dt, rad/s.
        yaw_accel_radps2: d^2 yaw / dt^2, rad/s^2.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    yaw_rate_radps: np.ndarray
    yaw_accel_radps2: np.ndarray

    @classmethod
    def nan(cls, time_s: np.ndarray) -> "SmoothedPose":
        n = np.full(np.shape(time_s), np.nan)
        return cls(np.asarray(time_s, float), *(n.copy() for _ in range(9)))


def window_half_width_s(time_s: np.ndarray, spec: KinematicsSpec) -> float:
    """Half the smoothing window, seconds: ``window_s / 2`` or ``window * nominal_dt / 2``.

    The nominal frame period is the median step of ``time_s (n,)``.
    """
    if spec.window_s is not None:
        return 0.5 * float(spec.window_s)
    window = spec.window if spec.window is not None else 21
    steps = np.diff(np.asarray(time_s, float))
    dt = float(np.median(steps)) if steps.size else 0.0
    return 0.5 * window * dt


def _check_series(time_s: np.ndarray, *series: np.ndarray) -> tuple[np.ndarray, ...]:
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"time_s: expected shape (n,), got {t.shape}")
    out = [t]
    for i, s in enumerate(series):
        a = np.asarray(s, dtype=np.float64)
        if a.shape != t.shape:
            raise ValueError(f"series {i}: expected shape {t.shape} like time_s, got {a.shape}")
        out.append(a)
    steps = np.diff(t)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"time_s must be strictly increasing; sample {i + 1} ({t[i + 1]!r} s) follows {t[i]!r} s")
    return tuple(out)


def _derivative(t: np.ndarray, y: np.ndarray, causal: bool) -> np.ndarray:
    """dy/dt on an uneven grid: second-order central differences, or backward ones when causal."""
    if t.size < 2:
        return np.full_like(y, np.nan)
    if causal:
        d = np.empty_like(y)
        d[1:] = np.diff(y) / np.diff(t)
        d[0] = d[1]
        return d
    return np.gradient(y, t, edge_order=1)


# -- moving average -------------------------------------------------------------


class MovingAverageSmoother:
    """The paper's moving average, centred (shrinking symmetric ends) or causal.

    Args:
        half_width_s: half the window span, seconds (``None``: from ``window``
            frames and the track's median step at call time).
        window: window in frames, used when ``half_width_s`` is None.
        causal: average over the past ``2 * half_width_s`` only.
    """

    def __init__(self, half_width_s: float | None = None, window: int = 21, causal: bool = False):
        self.half_width_s = half_width_s
        self.window = window
        self.causal = causal

    def _half(self, t: np.ndarray) -> float:
        if self.half_width_s is not None:
            return float(self.half_width_s)
        return window_half_width_s(t, KinematicsSpec(window=self.window))

    def window_means(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample means of ``t`` and ``y (n,)`` over each sample's window: ``(t_mean, y_mean)``."""
        h = self._half(t)
        eps = 1e-9 * max(1.0, abs(t[-1]))
        if self.causal:
            lo = np.searchsorted(t, t - 2.0 * h - eps, side="left")
            hi = np.arange(1, t.size + 1)
        else:
            half = np.minimum(h, np.minimum(t - t[0], t[-1] - t))
            lo = np.searchsorted(t, t - half - eps, side="left")
            hi = np.searchsorted(t, t + half + eps, side="right")
        count = hi - lo
        ct = np.concatenate([[0.0], np.cumsum(t - t[0])])
        cy = np.concatenate([[0.0], np.cumsum(y)])
        return t[0] + (ct[hi] - ct[lo]) / count, (cy[hi] - cy[lo]) / count

    def average(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Moving average of ``y (n,)`` and its time derivative, both at the sample times ``t (n,)``.

        The mean of the samples in a window is the value of the signal at the
        mean time of those samples, which is the window centre only on an even
        grid. So the means are differentiated against their mean times and
        placed back at ``t``: interpolated (centred) or extrapolated from the
        past (causal). On an even grid this is exactly the paper's average and
        central difference; on an uneven one a straight line stays exact.
        """
        tm, ym = self.window_means(t, y)
        if self.causal:
            d = np.zeros_like(ym)
            step = np.diff(tm)
            ok = step > 1e-12 * max(1.0, abs(t[-1]))
            d[1:][ok] = np.diff(ym)[ok] / step[ok]
            for i in np.flatnonzero(~ok) + 1:  # a repeated window keeps the last slope
                d[i] = d[i - 1]
            d[0] = d[1] if t.size > 1 else 0.0
            return ym + d * (t - tm), d
        tu, first = np.unique(tm, return_index=True)
        yu = ym[first]
        if tu.size < 2:
            return ym, np.zeros_like(ym)
        du = np.gradient(yu, tu, edge_order=1)
        return np.interp(t, tu, yu), np.interp(t, tu, du)

    def smooth(self, time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray) -> SmoothedPose:
        """Smooth one track. Inputs ``(n,)``; ``yaw_rad`` unwrapped. Returns a `SmoothedPose`."""
        t, x, y, yaw = _check_series(time_s, x_m, y_m, yaw_rad)
        if t.size < 2:
            return SmoothedPose.nan(t)
        (xs, vx), (ys, vy), (ps, w) = (self.average(t, s) for s in (x, y, yaw))
        # Acceleration: the same average on the velocity, then its derivative.
        (_, ax), (_, ay), (_, al) = (self.average(t, s) for s in (vx, vy, w))
        return SmoothedPose(t, xs, ys, ps, vx, vy, ax, ay, w, al)


# -- Savitzky-Golay on uneven time ---------------------------------------------------


class SavgolSmoother:
    """Local polynomial least squares in time (Savitzky-Golay generalised to uneven steps).

    Args:
        half_width_s: half the window span, seconds (``None``: from ``window`` frames).
        window: window in frames, used when ``half_width_s`` is None.
        polyorder: polynomial degree (>= 2 gives an acceleration, else it is 0).
        causal: fit on the past window and evaluate at its newest sample.
    """

    def __init__(self, half_width_s: float | None = None, window: int = 21, polyorder: int = 2, causal: bool = False):
        if polyorder < 1:
            raise ValueError(f"savgol polyorder must be >= 1 to give a velocity, got {polyorder}")
        self.half_width_s = half_width_s
        self.window = window
        self.polyorder = polyorder
        self.causal = causal

    def _windows(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.half_width_s if self.half_width_s is not None else window_half_width_s(t, KinematicsSpec(window=self.window))
        span = 2.0 * h
        eps = 1e-9 * max(1.0, abs(t[-1]))
        if self.causal:
            start = t - span
        else:
            # Keep the full span at the ends by sliding the window inwards.
            start = np.clip(t - h, t[0], max(t[0], t[-1] - span))
        lo = np.searchsorted(t, start - eps, side="left")
        hi = np.searchsorted(t, start + span + eps, side="right")
        hi = np.maximum(hi, np.arange(t.size) + 1)
        return lo, hi

    def fit(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Local fits of ``values (n, k)`` at ``t (n,)``.

        Returns ``(3, n, k)``: value, first and second derivative at each sample
        (the second is 0 for ``polyorder`` 1). Windows with fewer samples than
        ``polyorder + 1`` use the highest degree they support.
        """
        n = t.size
        lo, hi = self._windows(t)
        width = int((hi - lo).max())
        idx = lo[:, None] + np.arange(width)[None, :]
        mask = idx < hi[:, None]
        idx = np.minimum(idx, n - 1)
        scale = np.maximum(t[hi - 1] - t[lo], 1e-12)[:, None]
        tau = (t[idx] - t[:, None]) / scale  # (n, width), dimensionless
        order = np.minimum(self.polyorder, (hi - lo) - 1)
        deg = self.polyorder
        powers = tau[..., None] ** np.arange(deg + 1)  # (n, width, deg+1)
        # Columns above a short window's supported degree are switched off.
        active = (np.arange(deg + 1)[None, :] <= order[:, None]).astype(float)
        A = powers * mask[..., None] * active[:, None, :]
        ata = np.einsum("nwi,nwj->nij", A, A) + np.eye(deg + 1)[None] * (1.0 - active)[:, :, None]
        vals = values[idx]  # (n, width, k)
        atb = np.einsum("nwi,nwk->nik", A, vals * mask[..., None])
        coef = np.linalg.solve(ata, atb)  # (n, deg+1, k)
        s = scale[:, 0][:, None]
        out = np.zeros((3, n, values.shape[1]))
        out[0] = coef[:, 0]
        out[1] = coef[:, 1] / s
        if deg >= 2:
            out[2] = 2.0 * coef[:, 2] / s**2
        return out

    def smooth(self, time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray) -> SmoothedPose:
        """Smooth one track. Inputs ``(n,)``; ``yaw_rad`` unwrapped. Returns a `SmoothedPose`."""
        t, x, y, yaw = _check_series(time_s, x_m, y_m, yaw_rad)
        if t.size < 2:
            return SmoothedPose.nan(t)
        f = self.fit(t, np.stack([x, y, yaw], axis=1))
        return SmoothedPose(t, f[0, :, 0], f[0, :, 1], f[0, :, 2], f[1, :, 0], f[1, :, 1],
                            f[2, :, 0], f[2, :, 1], f[1, :, 2], f[2, :, 2])  # fmt: skip


# -- Rauch-Tung-Striebel on a planar rigid-body model ------------------------------------

# State: x, y (C, ground), psi (yaw), u (velocity of C along the body axis),
# e (lateral velocity of C beyond the bicycle model), kappa (curvature: yaw rate
# = u * kappa), a (du/dt), l (distance from the no-slip point to C along the
# axis, so the lateral velocity of C is w = u * kappa * l + e).
_NX = 8
_X, _Y, _PSI, _U, _W, _K, _A, _L = range(_NX)
_EYE = np.eye(_NX)
_GATE = 16.0  # squared Mahalanobis distance above which a measurement counts as an outlier (3 dof)


def _inv_sym3(S: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverse and log-determinant of a symmetric positive 3x3 matrix (closed form, no LAPACK call)."""
    (a, b, c), (_, d, e), (_, _, f) = S.tolist()
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    inv = np.array([[A, B, C], [B, D, E], [C, E, F]]) / det
    return inv, math.log(det)


def _outliers(t: np.ndarray, z: np.ndarray, sigma: np.ndarray, k: float = 6.0) -> np.ndarray:
    """``(n, 3)`` bool: samples of ``z (n, 3)`` more than ``k`` robust std from a local quadratic.

    The fit (0.5 s windows) is repeated once without the flagged samples; the
    std is the larger of ``sigma (3,)`` and the residuals' MAD.
    """
    fitter = SavgolSmoother(half_width_s=0.25, polyorder=2)
    bad = np.zeros(z.shape, bool)
    for _ in range(2):
        fit = np.empty_like(z)
        for j in range(3):
            ok = ~bad[:, j]
            if ok.sum() < 8:
                return np.zeros(z.shape, bool)
            f = fitter.fit(t[ok], z[ok, j : j + 1])[0, :, 0]
            fit[:, j] = np.interp(t, t[ok], f)
        res = z - fit
        mad = 1.4826 * np.median(np.abs(res - np.median(res, axis=0)), axis=0)
        bad = np.abs(res) > k * np.maximum(sigma, mad)
    return bad


def _measurement_noise(t: np.ndarray, v: np.ndarray) -> float:
    """Noise std for the filter: the white part (third differences) or, when the
    errors are correlated from frame to frame (a box that wanders slowly), the
    robust spread around a 1 s local quadratic, whichever is larger."""
    white = estimate_noise_std(t, v)
    if v.size < 8:
        return white
    res = v - SavgolSmoother(half_width_s=0.5, polyorder=2).fit(t, v[:, None])[0, :, 0]
    slow = 1.4826 * float(np.median(np.abs(res - np.median(res))))
    return float(np.nanmax([white, slow]))


def estimate_noise_std(time_s: np.ndarray, values: np.ndarray) -> float:
    """Robust white-noise std of a smooth signal from its third differences.

    For white noise of std s, the third difference of consecutive samples has
    std ``s * sqrt(20)``; a motion that is smooth at the sampling rate adds
    little to it. The median absolute deviation keeps outliers out.
    ``time_s`` is only used to drop samples across gaps longer than 3 median steps.
    """
    t = np.asarray(time_s, float)
    v = np.asarray(values, float)
    if v.size < 8:
        return float("nan")
    dt = np.diff(t)
    med = np.median(dt)
    ok = dt <= 3.0 * med
    d3 = np.diff(v, 3)
    ok3 = ok[:-2] & ok[1:-1] & ok[2:]
    d3 = d3[ok3]
    if d3.size < 4:
        return float("nan")
    mad = np.median(np.abs(d3 - np.median(d3)))
    return float(1.4826 * mad / np.sqrt(20.0))


class RtsSmoother:
    """EKF forward + Rauch-Tung-Striebel backward on a planar rigid-body model.

    The state is ``[x, y, psi, u, e, kappa, a, l]``: the position of C, the
    yaw, the velocity of C along the body axis, a lateral velocity beyond the
    bicycle model, the curvature of the motion, ``du/dt``, and the distance
    ``l`` from the body's no-slip point (a bicycle model's rear axle) to C.
    The yaw rate is ``u * kappa`` and the lateral velocity of C is
    ``w = u * kappa * l + e``; the path follows from the yaw and the body
    velocity, ``d(x, y)/dt = R(psi) (u, w)``. So position and yaw are
    estimated jointly, the yaw rate agrees with the curvature of the path, a
    vehicle that does not move does not turn (a road vehicle cannot yaw on the
    spot), and the no-slip point is found from the data, not assumed to be a
    given reference point; ``e`` leaves room for slip the model does not have.

    Process noise, continuous white noise: ``da/dt`` (``jerk_psd``,
    (m/s^3)^2/Hz); ``de/dt`` (``lat_accel_psd``, (m/s^2)^2/Hz); curvature as a
    random walk in travelled distance (``curvature_psd``, (1/m)^2 per metre);
    ``l`` (``axle_psd``, m^2/s); a small direct yaw noise (``yaw_psd``,
    rad^2/s) for what the model leaves out. The ``e`` and curvature noises
    scale with ``|u| + 0.2 m/s``, so both freeze at standstill. Measurement
    noise (``position_noise_m``, ``yaw_noise_rad``) is estimated per track from
    the data (`estimate_noise_std`) when not given, with a floor of 2 mm and
    0.3 mrad. Samples far from a robust local quadratic (a box fitted on a
    partial view, a wrong template) have their noise inflated before the
    passes, so a mis-fitted box bends the estimate little while a turn, which
    the quadratic follows, is kept. A measurement whose innovation is an
    outlier (squared Mahalanobis distance above 16) has its noise inflated in
    proportion too.

    With ``adapt`` the curvature and lateral noises are scaled per track by
    the factor in ``scales`` with the least leave-one-out error of the
    smoothed yaw (`_choose_scale`), so one setting serves a creeping car and a
    sharp turn. Where the chosen one leaves the smoothed yaw more than
    ``consistency`` times the yaw noise (rms) from the measurements, the track
    is smoothed again without the innovation gate: a sharp turn begun while
    the boxes lagged gives a run of outlying innovations, and a filter that
    discounted them all would explain the curving path by slip and turn the
    body the wrong way. While it stays that far, the looser ``escalation``
    factors are tried in turn.

    Args:
        causal: forward filter only (online estimate at each time): the noise
            is then estimated on the first 2 s and the scale is not adapted.
        scales: the noise scales scored by leave-one-out error.
        escalation: looser scales, tried in order while the chosen one leaves
            the smoothed yaw more than ``consistency`` yaw-noise std (rms) from
            the measurements.
    """

    def __init__(
        self,
        position_noise_m: float | None = None,
        yaw_noise_rad: float | None = None,
        jerk_psd: float = 1.0,
        lat_accel_psd: float = 2e-4,
        curvature_psd: float = 2e-5,
        yaw_psd: float = 1e-6,
        axle_psd: float = 1e-4,
        causal: bool = False,
        adapt: bool = True,
        scales: tuple[float, ...] = (0.3, 1.0, 3.0),
        escalation: tuple[float, ...] = (10.0, 30.0, 100.0),
        consistency: float = 3.0,
    ):
        self.position_noise_m = position_noise_m
        self.yaw_noise_rad = yaw_noise_rad
        self.jerk_psd = jerk_psd
        self.lat_accel_psd = lat_accel_psd
        self.curvature_psd = curvature_psd
        self.yaw_psd = yaw_psd
        self.axle_psd = axle_psd
        self.causal = causal
        self.adapt = adapt
        self.scales = tuple(scales)
        self.escalation = tuple(escalation)
        self.consistency = float(consistency)
        self.last_scale = 1.0
        self._gate = True  # the forward pass's outlier gate (see smooth)
        self._prefit = None  # (key of the grid, pose pre-fit) reused across noise scales

    @staticmethod
    def _predict(s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Midpoint propagation of the state over ``dt``; returns the new state and its Jacobian."""
        x, y, psi, u, e, k, a, ell = s.tolist()
        um = u + 0.5 * a * dt
        wm = um * k * ell + e
        pm = psi + 0.5 * dt * um * k
        c, sn = math.cos(pm), math.sin(pm)
        out = np.array([x + dt * (um * c - wm * sn), y + dt * (um * sn + wm * c), psi + dt * um * k, u + a * dt, e, k, a, ell])
        F = _EYE.copy()
        ax = dt * (-um * sn - wm * c)  # d x' / d pm
        ay = dt * (um * c - wm * sn)
        hk, hk2, hu = 0.5 * dt * k, 0.25 * dt * dt * k, 0.5 * dt * um  # d pm / d (u, a, kappa)
        bx, by = -dt * sn, dt * c  # d (x', y') / d wm
        kl, ul, uk = k * ell, um * ell, um * k  # d wm / d (um, kappa, l)
        F[_X, _PSI], F[_Y, _PSI] = ax, ay
        F[_X, _U], F[_Y, _U] = dt * c + ax * hk + bx * kl, dt * sn + ay * hk + by * kl
        F[_X, _A], F[_Y, _A] = 0.5 * dt * dt * c + ax * hk2 + bx * kl * 0.5 * dt, 0.5 * dt * dt * sn + ay * hk2 + by * kl * 0.5 * dt
        F[_X, _K], F[_Y, _K] = ax * hu + bx * ul, ay * hu + by * ul
        F[_X, _L], F[_Y, _L] = bx * uk, by * uk
        F[_X, _W], F[_Y, _W] = bx, by
        F[_PSI, _U], F[_PSI, _K], F[_PSI, _A] = dt * k, dt * um, 0.5 * dt * dt * k
        F[_U, _A] = dt
        return out, F

    def _process_noise(self, t: np.ndarray, z: np.ndarray, scale: float) -> np.ndarray:
        """``(n, 7, 7)`` process noise of the step into each sample (the first is unused).

        It is evaluated on a rough pre-fit of the pose (a 0.5 s local quadratic)
        rather than on the filter state, so it is computed once, vectorised.
        """
        key = (t.size, float(t[0]), float(t[-1]))
        if self._prefit is None or self._prefit[0] != key:
            self._prefit = (key, SavgolSmoother(half_width_s=0.25, polyorder=2, causal=self.causal).fit(t, z))
        pre = self._prefit[1]
        psi = pre[0, :, 2]
        c, sn = np.cos(psi), np.sin(psi)
        u = np.abs(pre[1, :, 0] * c + pre[1, :, 1] * sn)
        dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
        speed = u + 0.2
        qj = self.jerk_psd * np.ones_like(dt)
        ql = scale * self.lat_accel_psd * speed
        qk = scale * self.curvature_psd * speed
        d2, d3, d4, d5 = dt**2, dt**3, dt**4, dt**5
        e1 = np.stack([c, sn], axis=1)
        e2 = np.stack([-sn, c], axis=1)
        Q = np.zeros((t.size, _NX, _NX))
        # Jerk drives (along, u, a) as a triple integrator; lateral noise drives (across, w);
        # curvature noise drives (psi, kappa) through psi' = u kappa.
        Q[:, :2, :2] = (qj * d5 / 20.0)[:, None, None] * e1[:, :, None] * e1[:, None, :] + (ql * d3 / 3.0)[:, None, None] * e2[:, :, None] * e2[:, None, :]
        Q[:, :2, _U] = Q[:, _U, :2] = (qj * d4 / 8.0)[:, None] * e1
        Q[:, :2, _A] = Q[:, _A, :2] = (qj * d3 / 6.0)[:, None] * e1
        Q[:, :2, _W] = Q[:, _W, :2] = (ql * d2 / 2.0)[:, None] * e2
        Q[:, _U, _U], Q[:, _A, _A] = qj * d3 / 3.0, qj * dt
        Q[:, _U, _A] = Q[:, _A, _U] = qj * d2 / 2.0
        Q[:, _W, _W] = ql * dt
        Q[:, _PSI, _PSI] = qk * u * u * d3 / 3.0 + self.yaw_psd * dt
        Q[:, _PSI, _K] = Q[:, _K, _PSI] = qk * u * d2 / 2.0
        Q[:, _K, _K] = qk * dt
        Q[:, _L, _L] = self.axle_psd * dt
        return Q

    def _forward(self, t, z, R, Q, s, P, store: bool):
        """EKF pass; returns the log-likelihood of the measurements and, with ``store``, its history.

        ``R`` is ``(3, 3)`` or per sample ``(n, 3, 3)``.
        """
        n = t.size
        hist = (np.empty((n, _NX)), np.empty((n, _NX, _NX)), np.empty((n, _NX)), np.empty((n, _NX, _NX)), np.empty((n, _NX, _NX))) if store else None
        loglik = 0.0
        for k in range(n):
            if k > 0:
                s, F = self._predict(s, t[k] - t[k - 1])
                P = F @ P @ F.T + Q[k]
                if store:
                    hist[4][k] = F
            if store:
                hist[2][k], hist[3][k] = s, P
            Rk = R[k] if R.ndim == 3 else R
            Si, logdet = _inv_sym3(P[:3, :3] + Rk)
            r = z[k] - s[:3]
            d2 = float(r @ Si @ r)
            if self._gate and d2 > _GATE:
                # An outlier (a mis-fitted box): inflate its noise instead of following it.
                Si, logdet = _inv_sym3(P[:3, :3] + Rk * (d2 / _GATE))
                d2 = float(r @ Si @ r)
            loglik -= 0.5 * (d2 + logdet)
            K = P[:, :3] @ Si  # P H^T S^-1 with H selecting (x, y, psi)
            s = s + K @ r
            P = P - K @ P[:3, :]
            P = 0.5 * (P + P.T)
            if store:
                hist[0][k], hist[1][k] = s, P
        return loglik, hist

    def _initial(self, t: np.ndarray, z: np.ndarray, r_pos: float, r_yaw: float) -> tuple[np.ndarray, np.ndarray]:
        k = int(np.searchsorted(t, t[0] + 0.5, side="right"))
        k = max(min(k, t.size), 2) if not self.causal else min(t.size, 3)
        tt = t[:k] - t[0]
        s = np.zeros(_NX)
        if k >= 3:
            fits = [np.polyfit(tt, z[:k, j], 1) for j in range(3)]
            s[_X], s[_Y], s[_PSI] = fits[0][1], fits[1][1], fits[2][1]
            vx, vy, om = fits[0][0], fits[1][0], fits[2][0]
        else:
            s[_X], s[_Y], s[_PSI] = z[0]
            vx, vy = (z[1, :2] - z[0, :2]) / (t[1] - t[0])
            om = (z[1, 2] - z[0, 2]) / (t[1] - t[0])
        c, sn = np.cos(s[_PSI]), np.sin(s[_PSI])
        s[_U] = vx * c + vy * sn
        s[_W] = 0.0
        s[_K] = om / s[_U] if abs(s[_U]) > 1.0 else 0.0
        s[_K] = float(np.clip(s[_K], -0.3, 0.3))
        P = np.diag([r_pos**2 * 4, r_pos**2 * 4, r_yaw**2 * 4, 4.0, 0.25, 0.01, 4.0, 4.0])
        return s, P

    @staticmethod
    def _backward(xf, Pf, xp, Pp, Fs, with_cov: bool = False):
        """RTS pass: smoothed states ``(n, 7)`` and, with ``with_cov``, the yaw variances ``(n,)``."""
        n = xf.shape[0]
        xs = xf.copy()
        var_psi = np.empty(n) if with_cov else None
        if n < 2:
            return xs, (Pf[:, _PSI, _PSI].copy() if with_cov else None)
        # All gains at once: G_k = Pf_k F_{k+1}^T Pp_{k+1}^-1, i.e. G_k^T = Pp^-1 F Pf_k (both symmetric).
        G = np.linalg.solve(Pp[1:], Fs[1:] @ Pf[:-1]).transpose(0, 2, 1)
        Ps = Pf[-1]
        if with_cov:
            var_psi[-1] = Ps[_PSI, _PSI]
        for k in range(n - 2, -1, -1):
            xs[k] = xf[k] + G[k] @ (xs[k + 1] - xp[k + 1])
            if with_cov:
                Ps = Pf[k] + G[k] @ (Ps - Pp[k + 1]) @ G[k].T
                var_psi[k] = Ps[_PSI, _PSI]
        return xs, var_psi

    def _choose_scale(self, t, z, R, s0, P0, escalate: bool = True) -> tuple[float, bool]:
        """Process-noise scale with the least leave-one-out error of the smoothed yaw (loosened where it stays inconsistent).

        For a linear smoother the leave-one-out residual of a sample is its
        smoothed residual over ``1 - leverage``, the leverage of the yaw being
        its smoothed variance over the measurement variance. Scored causally
        (forward filter) the likelihood would prefer a filter that reacts
        fast; the smoothed yaw is what the yaw rate comes from. Scored on a
        grid of about 10 Hz: cheaper, and box errors that are correlated from
        frame to frame (which leave-one-out would mistake for motion) are
        much less so 0.1 s apart.
        """
        step = max(1, int(round(0.1 / float(np.median(np.diff(t))))))
        td, zd, Rd = t[::step], z[::step], R[::step]
        keep = Rd[:, 2, 2] <= Rd[:, 2, 2].min() * 1.0001  # outliers do not score

        def score(m: float) -> tuple[float, float]:
            """Leave-one-out mean square and plain rms of the yaw residuals at scale ``m``."""
            _, (xf, Pf, xp, Pp, Fs) = self._forward(td, zd, Rd, self._process_noise(td, zd, m), s0, P0, True)
            xs, var = self._backward(xf, Pf, xp, Pp, Fs, with_cov=True)
            lev = np.clip(var / Rd[:, 2, 2], 0.0, 0.99)
            res = (zd[:, 2] - xs[:, _PSI])[keep]
            return float(np.mean((res / (1.0 - lev[keep])) ** 2)), float(np.sqrt(np.mean(res**2)))

        scores = {m: score(m) for m in self.scales}
        best = min(scores, key=lambda m: scores[m][0])
        if not np.isfinite(scores[best][0]):
            return 1.0, True
        # A model too stiff for the track (a sharp turn begun in a second) leaves residuals far
        # beyond the measurement noise, however it is scored: loosen it until they are not.
        limit = self.consistency * float(np.sqrt(Rd[keep, 2, 2].min()))
        for m in self.escalation if escalate else ():
            if scores[best][1] <= limit:
                break
            scores[m] = score(m)
            best = m
        return best, scores[best][1] <= limit

    def smooth(self, time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray) -> SmoothedPose:
        """Smooth one track. Inputs ``(n,)``; ``yaw_rad`` unwrapped. Returns a `SmoothedPose`."""
        t, x, y, yaw = _check_series(time_s, x_m, y_m, yaw_rad)
        n = t.size
        if n < 2:
            return SmoothedPose.nan(t)
        z = np.stack([x, y, yaw], axis=1)
        # Causal: noise from the first 2 s only, and no look-ahead choice of the noise scale.
        head = slice(None) if not self.causal else slice(0, int(np.searchsorted(t, t[0] + 2.0, side="right")))
        r_pos = self.position_noise_m
        if r_pos is None:
            r_pos = np.nanmean([_measurement_noise(t[head], x[head]), _measurement_noise(t[head], y[head])])
            r_pos = 0.02 if not np.isfinite(r_pos) else r_pos
        r_yaw = self.yaw_noise_rad
        if r_yaw is None:
            r_yaw = _measurement_noise(t[head], yaw[head])
            r_yaw = 0.003 if not np.isfinite(r_yaw) else r_yaw
        r_pos, r_yaw = max(r_pos, 2e-3), max(r_yaw, 3e-4)
        R = np.broadcast_to(np.diag([r_pos**2, r_pos**2, r_yaw**2]), (n, 3, 3)).copy()
        if not self.causal and n >= 8:
            # Samples far from a robust local fit (a box fitted on a partial
            # view, a wrong template) are outliers: their noise is inflated so
            # they are all but ignored, even at the start where no gate works.
            bad = _outliers(t, z, np.array([r_pos, r_pos, r_yaw]))
            R[bad[:, 0] | bad[:, 1], :2, :2] *= 1e4
            R[bad[:, 2], 2, 2] *= 1e4
        start = self._initial(t, z, r_pos, r_yaw)

        def first_state() -> tuple[np.ndarray, np.ndarray]:
            if self.causal or n < 20:
                return start
            # Start from a smoothed first state (one pass on a ~20 Hz grid): the
            # curvature and no-slip point are poorly known from the first samples
            # alone, and a confident filter would carry that start-up error.
            step = max(1, int(round(0.05 / float(np.median(np.diff(t))))))
            td, zd = t[::step], z[::step]
            _, hist = self._forward(td, zd, R[::step], self._process_noise(td, zd, 1.0), *start, True)
            return self._backward(*hist)[0][0], start[1] * 0.25

        self._gate = True
        s0, P0 = first_state()
        scale = 1.0
        if self.adapt and n >= 20 and not self.causal:
            scale, consistent = self._choose_scale(t, z, R, s0, P0, escalate=False)
            if not consistent:
                # Far from the measurements even at the loosest scale: the outlier gate has taken a
                # run of them (a sharp turn begun while the boxes lagged) for outliers, and the path
                # was explained by slip. Without the gate (the outliers found beforehand stay out)
                # the turn is followed; looser scales are tried only then.
                self._gate = False
                s0, P0 = first_state()
                scale, _ = self._choose_scale(t, z, R, s0, P0)
        self.last_scale = scale
        _, (xf, Pf, xp, Pp, Fs) = self._forward(t, z, R, self._process_noise(t, z, scale), s0, P0, True)
        xs = xf if self.causal else self._backward(xf, Pf, xp, Pp, Fs)[0]
        psi, u, kap, a = xs[:, _PSI], xs[:, _U], xs[:, _K], xs[:, _A]
        w = u * kap * xs[:, _L] + xs[:, _W]
        om = u * kap
        c, sn = np.cos(psi), np.sin(psi)
        wdot = _derivative(t, w, self.causal)
        alpha = _derivative(t, om, self.causal)
        a_lon = a - om * w
        a_lat = wdot + om * u
        return SmoothedPose(
            t, xs[:, _X], xs[:, _Y], psi, u * c - w * sn, u * sn + w * c,
            a_lon * c - a_lat * sn, a_lon * sn + a_lat * c, om, alpha,
        )  # fmt: skip


def make_smoother(spec: KinematicsSpec) -> "MovingAverageSmoother | SavgolSmoother | RtsSmoother":
    """The smoother ``spec`` names, configured from it (``window_s`` wins over ``window``).

    Windows given in frames are converted to seconds per track, at call time.
    """
    half = 0.5 * spec.window_s if spec.window_s is not None else None
    window = spec.window if spec.window is not None else 21
    name = spec.smoother
    if name == "moving_average":
        return MovingAverageSmoother(half, window, causal=spec.causal)
    if name == "causal_moving_average":
        return MovingAverageSmoother(half, window, causal=True)
    if name == "savgol":
        return SavgolSmoother(half, window, polyorder=spec.polyorder, causal=spec.causal)
    if name == "rts":
        return RtsSmoother(
            position_noise_m=spec.rts_position_noise_m,
            yaw_noise_rad=spec.rts_yaw_noise_rad,
            jerk_psd=spec.rts_jerk_psd,
            lat_accel_psd=spec.rts_lat_accel_psd,
            curvature_psd=spec.rts_curvature_psd,
            causal=spec.causal,
        )
    raise ValueError(f"kinematics.smoother: unknown smoother {name!r} (expected moving_average, causal_moving_average, savgol or rts)")
