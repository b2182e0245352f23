"""RoadsideCalibration: everything needed to draw drone-derived boxes on roadside frames.

``calibrate(spec)`` fits the plate -> roadside homography on the undistorted
correspondences, composes it with the ground map, decomposes it with K into the
camera pose and refines the pose by PnP on the correspondences lifted to the ground.

When the spec gives no intrinsics, the focal length is estimated: square pixels, the
principal point at the image centre and no distortion (distortion coefficients are
relative to a focal length, so a spec that gives them must give the intrinsics too).
f comes in closed form from the homography, then f and the pose are refined together
on the inliers' reprojection errors; the calibration records f's standard deviation.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from truebox.generator.geometry import apply_homography
from truebox.generator.roadside.homography import HomographyFit, check_correspondences, fit_homography
from truebox.generator.roadside.lens import LensModel
from truebox.generator.roadside.pose import (
    CameraAngles, PoseError, camera_angles, focal_from_homography, pose_from_homography, pose_spread, refine_focal_pose,
    refine_pose,
)  # fmt: skip

__all__ = ["RoadsideCalibration", "CalibrationError", "calibrate", "calibrate_points", "image_centre"]


class CalibrationError(ValueError):
    """The capture spec cannot give a roadside calibration."""


@dataclass(frozen=True)
class RoadsideCalibration:
    """Roadside camera model (frames: DESIGN.md; pose maps ground/world -> camera).

    Attributes:
        K: ``(3, 3)`` intrinsics.
        dist: OpenCV distortion coefficients (k1, k2, p1, p2[, k3...]) or fisheye k1..k4.
        R: ``(3, 3)``, t: ``(3,)``: ``X_cam = R @ X_ground + t``, metres.
        H_road_from_plate: ``(3, 3)`` plate px -> ideal (undistorted) roadside px.
        H_ground_from_plate: ``(3, 3)`` plate px -> ground m (the ground map used).
        image_size: ``(width, height)`` of the roadside frames.
        fisheye: distortion model.
        time_offset_s: roadside time = drone time + offset.
        residuals: ``(n,)`` transfer error of each correspondence under H, undistorted px.
        loo_px: ``(n,)`` leave-one-out transfer errors, undistorted px.
        inliers: ``(n,)`` bool.
        pose_residuals_px: ``(n,)`` raw-pixel reprojection error of each correspondence
            through the refined pose.
        condition_number: of the normalised DLT system.
        focal_from_h_px: focal length estimated from H alone (square pixels, principal
            point from K), NaN where not observable; compare with K to sanity-check. With
            ``focal_estimated`` it is the closed-form start of the joint refinement.
        correspondences: ``(n, 4)`` the rows used, [u_plate, v_plate, u_road_raw, v_road_raw].
        focal_estimated: K was not given: ``K[0, 0] = K[1, 1]`` is the estimated focal
            length, the principal point the image centre, no distortion.
        focal_sigma_px: standard deviation of the estimated focal length, pixels (NaN
            when K was given).
        height_sigma_m, pitch_sigma_rad: standard deviations of the camera height and
            pitch (:class:`CameraAngles`) from the inliers' reprojection Jacobian (NaN
            when not computed).
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    H_road_from_plate: np.ndarray
    H_ground_from_plate: np.ndarray
    image_size: tuple[int, int]
    fisheye: bool
    time_offset_s: float
    residuals: np.ndarray
    loo_px: np.ndarray
    inliers: np.ndarray
    pose_residuals_px: np.ndarray
    condition_number: float
    focal_from_h_px: float
    correspondences: np.ndarray
    focal_estimated: bool = False
    focal_sigma_px: float = float("nan")
    height_sigma_m: float = float("nan")
    pitch_sigma_rad: float = float("nan")

    @property
    def lens(self) -> LensModel:
        return LensModel(self.K, self.dist, self.fisheye)

    @property
    def camera_center_m(self) -> np.ndarray:
        """``(3,)`` camera centre in the ground frame, metres."""
        return -self.R.T @ self.t

    @property
    def angles(self) -> CameraAngles:
        return camera_angles(self.R, self.t)

    @property
    def H_road_from_ground(self) -> np.ndarray:
        """``(3, 3)`` ground m (Z = 0) -> ideal roadside px, from the pose: ``K [r1 r2 t]``."""
        H = self.K @ np.column_stack([self.R[:, 0], self.R[:, 1], self.t])
        return H / H[2, 2]

    def ground_to_camera(self, xyz_m: np.ndarray) -> np.ndarray:
        """``(..., 3)`` ground-frame points -> ``(..., 3)`` camera-frame points, metres."""
        return np.asarray(xyz_m, dtype=np.float64) @ self.R.T + self.t

    def to_dict(self) -> dict[str, Any]:
        a = self.angles
        return {
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "fisheye": self.fisheye,
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "H_road_from_plate": self.H_road_from_plate.tolist(),
            "H_ground_from_plate": self.H_ground_from_plate.tolist(),
            "image_size": list(self.image_size),
            "time_offset_s": self.time_offset_s,
            "residuals_px": self.residuals.tolist(),
            "loo_px": [None if not np.isfinite(x) else float(x) for x in self.loo_px],
            "inliers": self.inliers.tolist(),
            "pose_residuals_px": self.pose_residuals_px.tolist(),
            "condition_number": self.condition_number,
            "focal_from_h_px": None if not np.isfinite(self.focal_from_h_px) else self.focal_from_h_px,
            "correspondences": self.correspondences.tolist(),
            "focal_estimated": self.focal_estimated,
            "focal_sigma_px": None if not np.isfinite(self.focal_sigma_px) else self.focal_sigma_px,
            "camera": {
                "center_m": a.center_m.tolist(),
                "height_m": a.height_m,
                "height_sigma_m": None if not np.isfinite(self.height_sigma_m) else self.height_sigma_m,
                "pitch_deg": float(np.degrees(a.pitch_rad)),
                "pitch_sigma_deg": None if not np.isfinite(self.pitch_sigma_rad) else float(np.degrees(self.pitch_sigma_rad)),
                "yaw_deg": float(np.degrees(a.yaw_rad)),
                "roll_deg": float(np.degrees(a.roll_rad)),
            },
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RoadsideCalibration":
        f = np.asarray
        return cls(
            K=f(d["K"], float), dist=f(d["dist"], float), R=f(d["R"], float), t=f(d["t"], float),
            H_road_from_plate=f(d["H_road_from_plate"], float), H_ground_from_plate=f(d["H_ground_from_plate"], float),
            image_size=tuple(int(x) for x in d["image_size"]), fisheye=bool(d["fisheye"]),
            time_offset_s=float(d["time_offset_s"]), residuals=f(d["residuals_px"], float),
            loo_px=f([np.nan if x is None else x for x in d["loo_px"]], float), inliers=f(d["inliers"], bool),
            pose_residuals_px=f(d["pose_residuals_px"], float), condition_number=float(d["condition_number"]),
            focal_from_h_px=float("nan") if d.get("focal_from_h_px") is None else float(d["focal_from_h_px"]),
            correspondences=f(d["correspondences"], float).reshape(-1, 4),
            focal_estimated=bool(d.get("focal_estimated", False)),
            focal_sigma_px=float("nan") if d.get("focal_sigma_px") is None else float(d["focal_sigma_px"]),
            height_sigma_m=_float_or_nan(d.get("camera", {}).get("height_sigma_m")),
            pitch_sigma_rad=float(np.radians(_float_or_nan(d.get("camera", {}).get("pitch_sigma_deg")))),
        )  # fmt: skip

    def save(self, path: Path | str) -> Path:
        """Write ``calibration.json`` atomically (temporary name, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(self.to_dict(), fh, indent=2)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: Path | str) -> "RoadsideCalibration":
        path = Path(path)
        try:
            return cls.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{path}: not a roadside calibration file ({exc})") from exc


def _float_or_nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


def image_centre(image_size: tuple[int, int]) -> tuple[float, float]:
    """Principal point assumed when K is unknown: the centre of a ``(width, height)`` image,
    in OpenCV pixel coordinates (pixel centres at integers)."""
    return ((image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0)


def calibrate_points(
    correspondences: np.ndarray,
    H_ground_from_plate: np.ndarray,
    lens: LensModel | None,
    image_size: tuple[int, int],
    *,
    time_offset_s: float = 0.0,
    threshold_px: float = 4.0,
    ransac: bool = True,
    refine: bool = True,
    pnp: bool = True,
    plate_noise_ratio: float = 1.0,
    max_focal_rel_sigma: float = 0.1,
    rng: np.random.Generator | None = None,
    source: str = "roadside.correspondences",
) -> RoadsideCalibration:
    """Calibrate from ``(n, 4)`` rows [u_plate, v_plate, u_road_raw, v_road_raw].

    Both views' points are clicked, so both are noisy: ``plate_noise_ratio`` is the plate
    click noise relative to the roadside's (1: alike). Errors are weighed accordingly
    (a plate pixel near the roadside camera spans many roadside pixels). ``threshold_px``
    is in roadside click-noise pixels. ``ransac``/``refine``/``pnp`` switch off the robust
    steps (for comparisons with the paper's plain fit). ``rng`` draws the RANSAC subsets
    when there are too many to try them all (default: seeded with 0, so runs repeat).

    ``lens=None``: K unknown. The camera is taken as a distortion-free pinhole with square
    pixels and the principal point at :func:`image_centre`; f comes from the homography
    (:func:`~truebox.generator.roadside.pose.focal_from_homography`) and, with ``pnp``, is
    refined together with the pose on the inliers. A focal length whose standard deviation
    exceeds ``max_focal_rel_sigma`` of itself is refused.

    Raises CorrespondenceError, LensError, PoseError or CalibrationError naming the problem.
    """
    corr = np.asarray(correspondences, dtype=np.float64)
    if corr.ndim != 2 or corr.shape[1] != 4:
        raise CalibrationError(f"{source}: expected rows [u_plate, v_plate, u_road, v_road], got shape {corr.shape}")
    if lens is not None:
        lens.check_image(image_size)
    plate, raw = corr[:, :2], corr[:, 2:]
    check_correspondences(plate, raw, dst_size=image_size, source=source)
    h = 0.5
    if lens is not None:
        ideal = lens.undistort_pixels(raw)
        d_du = (lens.undistort_pixels(raw + [h, 0.0]) - lens.undistort_pixels(raw - [h, 0.0])) / (2 * h)
        d_dv = (lens.undistort_pixels(raw + [0.0, h]) - lens.undistort_pixels(raw - [0.0, h])) / (2 * h)
        undist_jac = np.stack([d_du, d_dv], axis=-1)  # (n, 2, 2): d(ideal px)/d(raw px)
    else:
        ideal, undist_jac = raw, None
    ratio = plate_noise_ratio if refine else 0.0
    fit: HomographyFit = fit_homography(
        plate, ideal, threshold_px=threshold_px, ransac=ransac, refine=refine, source=source,
        src_noise_ratio=ratio, dst_jacobians=undist_jac, rng=rng if rng is not None else np.random.default_rng(0),
    )  # fmt: skip
    Hg = np.asarray(H_ground_from_plate, dtype=np.float64)
    ground = apply_homography(Hg, plate)
    g_du = (apply_homography(Hg, plate + [h, 0.0]) - apply_homography(Hg, plate - [h, 0.0])) / (2 * h)
    g_dv = (apply_homography(Hg, plate + [0.0, h]) - apply_homography(Hg, plate - [0.0, h])) / (2 * h)
    ground_jac = np.stack([g_du, g_dv], axis=-1)  # (n, 2, 2): d(ground m)/d(plate px)
    H_img_from_ground = fit.H @ np.linalg.inv(Hg)
    inl = fit.inliers
    sigma = float("nan")
    estimated = lens is None
    if estimated:
        pp = image_centre(image_size)
        try:
            focal = focal_from_homography(H_img_from_ground, pp)
        except PoseError as exc:
            raise PoseError(f"{source}: {exc}") from exc
        K = np.array([[focal, 0.0, pp[0]], [0.0, focal, pp[1]], [0.0, 0.0, 1.0]])
        R, t = pose_from_homography(H_img_from_ground, K, ground[inl])
        if pnp:
            est = refine_focal_pose(
                focal, R, t, ground[inl], ideal[inl], pp, ground_jacobians=ground_jac[inl], src_noise_ratio=plate_noise_ratio
            )  # fmt: skip
            R, t, sigma = est.R, est.t, est.focal_sigma_px
            K = np.array([[est.focal_px, 0.0, pp[0]], [0.0, est.focal_px, pp[1]], [0.0, 0.0, 1.0]])
            if not sigma <= max_focal_rel_sigma * est.focal_px:
                a = camera_angles(R, t)
                raise CalibrationError(
                    f"{source}: the points do not pin down the focal length: f = {est.focal_px:.0f} +- {sigma:.0f} px "
                    f"(more than {100 * max_focal_rel_sigma:g}%), camera pitch {np.degrees(a.pitch_rad):.1f} deg; "
                    "give roadside.intrinsics, or click points spread farther in depth and across the image"
                )
        lens = LensModel(K, np.zeros(5))
    else:
        R, t = pose_from_homography(H_img_from_ground, lens.K, ground[inl])
        if pnp:
            R, t = refine_pose(R, t, ground[inl], raw[inl], lens, ground_jacobians=ground_jac[inl], src_noise_ratio=plate_noise_ratio)
        try:
            focal = focal_from_homography(H_img_from_ground, (lens.K[0, 2], lens.K[1, 2]))
        except PoseError:
            focal = float("nan")
    cam = np.column_stack([ground, np.zeros(len(ground))]) @ R.T + t
    pose_res = np.linalg.norm(lens.project(cam) - raw, axis=1)
    spread = pose_spread(
        R, t, ground[inl], raw[inl], lens, focal_free=estimated and pnp, ground_jacobians=ground_jac[inl], src_noise_ratio=plate_noise_ratio
    )  # fmt: skip
    return RoadsideCalibration(
        K=lens.K, dist=lens.dist, R=R, t=t, H_road_from_plate=fit.H, H_ground_from_plate=Hg,
        image_size=(int(image_size[0]), int(image_size[1])), fisheye=lens.fisheye, time_offset_s=float(time_offset_s),
        residuals=fit.residuals_px, loo_px=fit.loo_px, inliers=fit.inliers, pose_residuals_px=pose_res,
        condition_number=fit.condition_number, focal_from_h_px=focal, correspondences=corr,
        focal_estimated=estimated, focal_sigma_px=sigma, height_sigma_m=spread.height_sigma_m, pitch_sigma_rad=spread.pitch_sigma_rad,
    )  # fmt: skip


def calibrate(
    spec, *, threshold_px: float = 4.0, ransac: bool = True, refine: bool = True, pnp: bool = True, rng: np.random.Generator | None = None
) -> RoadsideCalibration:
    """Roadside calibration of a ``CaptureSpec`` (its ``roadside`` and ``ground`` sections).

    Without ``roadside.intrinsics`` the focal length is estimated (see :func:`calibrate_points`).

    ``rng`` (default: seeded with the spec's ``seed``, else 0) draws RANSAC subsets when
    there are too many correspondences to try every 4-subset.
    """
    rs = spec.roadside
    if rs is None:
        raise CalibrationError(f"{spec.source}: the capture spec has no roadside section")
    if spec.ground is None:
        raise CalibrationError(f"{spec.source}: the capture spec has no ground section (needed for the camera pose)")
    lens = None if rs.intrinsics is None else LensModel(rs.K, np.asarray(rs.distortion, dtype=np.float64), rs.fisheye)
    gm = spec.ground.ground_map()
    return calibrate_points(
        rs.correspondences, gm.H_ground_from_plate, lens, rs.image_size, time_offset_s=rs.time_offset_s,
        threshold_px=threshold_px, ransac=ransac, refine=refine, pnp=pnp, source=f"{spec.source}: roadside.correspondences",
        rng=rng if rng is not None else np.random.default_rng(spec.seed or 0),
    )  # fmt: skip
