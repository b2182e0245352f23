"""Roadside projection: drone-plate -> roadside homography, lens, camera pose, per-frame labels.

``calibrate(spec) -> RoadsideCalibration`` and ``label_frames(tracks_table, calib, times, classes)``
are the entry points; ``write_overlay`` (``truebox.generator.roadside.overlay``) draws the labels
on the roadside video.
"""

from truebox.generator.roadside.calibration import CalibrationError, RoadsideCalibration, calibrate, calibrate_points
from truebox.generator.roadside.homography import CorrespondenceError, HomographyFit, fit_homography
from truebox.generator.roadside.labels import FrameLabels, LabelError, TrackSeries, TrackStates, label_frame, label_frames
from truebox.generator.roadside.lens import LensError, LensModel
from truebox.generator.roadside.pose import PoseError, camera_angles, focal_from_homography

__all__ = [
    "CalibrationError", "RoadsideCalibration", "calibrate", "calibrate_points",
    "CorrespondenceError", "HomographyFit", "fit_homography",
    "FrameLabels", "LabelError", "TrackSeries", "TrackStates", "label_frame", "label_frames",
    "LensError", "LensModel", "PoseError", "camera_angles", "focal_from_homography",
]  # fmt: skip
