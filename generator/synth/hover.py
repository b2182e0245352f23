"""Hovering-drone camera motion: a smooth homography per frame.

The drone holds its position only roughly: the view drifts by tens of pixels,
yaws by up to a couple of degrees, breathes in scale by about a percent, and the
gimbal tilts slightly (the perspective terms of a full homography).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HoverMotion", "hover_homographies"]


@dataclass(frozen=True)
class HoverMotion:
    """Amplitudes of the hover, relative to the frame so a smaller render keeps the look.

    Attributes:
        drift_frac: translation amplitude as a fraction of the frame width.
        rotation_deg: peak yaw of the view.
        scale_frac: peak relative scale change.
        tilt: peak perspective coefficient times the frame width (dimensionless).
        period_s: typical period of the slow components.
    """

    drift_frac: float = 0.012
    rotation_deg: float = 1.5
    scale_frac: float = 0.008
    tilt: float = 0.015
    period_s: float = 9.0


def _smooth_signal(rng: np.random.Generator, t: np.ndarray, period_s: float, n: int = 3) -> np.ndarray:
    """Sum of ``n`` sinusoids of random phase around ``period_s``, peak magnitude <= 1, value 0 at t = 0."""
    out = np.zeros_like(t)
    amps = rng.uniform(0.3, 1.0, n)
    amps /= amps.sum()
    for amp in amps:
        f = 1.0 / (period_s * rng.uniform(0.5, 1.6))
        ph = rng.uniform(0, 2 * np.pi)
        out += amp * (np.sin(2 * np.pi * f * t + ph) - np.sin(ph))
    return out / 2.0


def hover_homographies(
    rng: np.random.Generator, time_s: np.ndarray, size: tuple[int, int], motion: HoverMotion = HoverMotion()
) -> np.ndarray:
    """``(n, 3, 3)`` H_frame_from_plate for each time; the identity at t = 0 (frame 0 is the plate).

    Args:
        time_s: ``(n,)`` frame times, seconds.
        size: ``(width, height)`` of frames and plate, pixels.
    """
    w, h = size
    t = np.asarray(time_s, dtype=np.float64)
    dx = motion.drift_frac * w * _smooth_signal(rng, t, motion.period_s)
    dy = motion.drift_frac * w * _smooth_signal(rng, t, motion.period_s)
    rot = np.deg2rad(motion.rotation_deg) * _smooth_signal(rng, t, motion.period_s * 1.3)
    sc = 1.0 + motion.scale_frac * _smooth_signal(rng, t, motion.period_s * 0.8)
    gx = motion.tilt / w * _smooth_signal(rng, t, motion.period_s * 1.1)
    gy = motion.tilt / w * _smooth_signal(rng, t, motion.period_s * 1.1)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    to_c = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    from_c = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]])
    out = np.empty((t.shape[0], 3, 3))
    for i in range(t.shape[0]):
        c, s = np.cos(rot[i]) * sc[i], np.sin(rot[i]) * sc[i]
        A = np.array([[c, -s, dx[i]], [s, c, dy[i]], [gx[i], gy[i], 1.0]])
        H = from_c @ A @ to_c
        out[i] = H / H[2, 2]
    return out
