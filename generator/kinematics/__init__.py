"""Rigid-body kinematics from smoothed poses: reference points, velocity, heading, slip, yaw rate.

``compute_kinematics`` works on one track's arrays; ``add_kinematics`` fills the
motion columns of a whole tracks table.
"""

from truebox.generator.kinematics.rigid import (
    add_kinematics,
    compute_kinematics,
    motion_columns,
    reference_positions,
    smooth_pose,
)
from truebox.generator.kinematics.smoothing import (
    MovingAverageSmoother,
    RtsSmoother,
    SavgolSmoother,
    SmoothedPose,
    estimate_noise_std,
    make_smoother,
)

__all__ = [
    "add_kinematics",
    "compute_kinematics",
    "motion_columns",
    "reference_positions",
    "smooth_pose",
    "MovingAverageSmoother",
    "RtsSmoother",
    "SavgolSmoother",
    "SmoothedPose",
    "estimate_noise_std",
    "make_smoother",
]
