"""``truebox calibrate SPEC [--out DIR]``: fit the roadside camera and show how well the points agree."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, help="capture spec (YAML or JSON) with ground and roadside sections")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: next to the spec, roadside/)")
    parser.add_argument("--threshold-px", type=float, default=4.0, help="RANSAC inlier threshold, undistorted pixels")
    parser.add_argument("--magnify", type=float, default=10.0, help="residual vector magnification in the figure")
    parser.add_argument("--no-figure", action="store_true", help="skip the calibration figure")
    parser.add_argument("--overlay", type=Path, default=None, metavar="TRACKS",
                        help="also write DIR/overlay.mp4: the roadside video with these tracks' (tracks.parquet) footprints and cuboids")  # fmt: skip
    parser.add_argument("--rectified", action="store_true", help="draw the overlay on rectified frames")


def format_report(calib) -> str:
    """Human-readable residual table and camera pose."""
    a = calib.angles
    lines = ["row  residual_px  loo_px  pose_px  inlier"]
    for i in range(calib.residuals.shape[0]):
        loo = calib.loo_px[i]
        lines.append(
            f"{i:3d}  {calib.residuals[i]:11.3f}  {loo:6.2f}  {calib.pose_residuals_px[i]:7.3f}  {'yes' if calib.inliers[i] else 'NO'}"
        )
    inl = calib.inliers
    lines += [
        f"inliers {int(inl.sum())}/{inl.size}, outliers {np.flatnonzero(~inl).tolist()}",
        f"RMS residual {np.sqrt(np.mean(calib.residuals[inl] ** 2)):.3f} px, RMS leave-one-out {np.sqrt(np.nanmean(calib.loo_px[inl] ** 2)):.3f} px",
        f"condition number (normalised DLT) {calib.condition_number:.3g}",
        f"camera centre [{a.center_m[0]:.2f}, {a.center_m[1]:.2f}, {a.center_m[2]:.2f}] m, height {a.height_m:.2f} m"
        + (f" +- {calib.height_sigma_m:.2f} m" if np.isfinite(calib.height_sigma_m) else ""),
        f"pitch {np.degrees(a.pitch_rad):.2f} deg (down)"
        + (f" +- {np.degrees(calib.pitch_sigma_rad):.2f} deg" if np.isfinite(calib.pitch_sigma_rad) else "")
        + f", yaw {np.degrees(a.yaw_rad):.2f} deg (CCW from east), roll {np.degrees(a.roll_rad):.2f} deg",
    ]
    f_h = calib.focal_from_h_px
    if calib.focal_estimated:
        spread = f" +- {calib.focal_sigma_px:.1f} px (1 sigma;" if np.isfinite(calib.focal_sigma_px) else " px (not refined;"
        lines.append(
            f"estimated focal length {calib.K[0, 0]:.1f}{spread} closed form from the homography {f_h:.1f} px), "
            f"principal point at the image centre ({calib.K[0, 2]:.1f}, {calib.K[1, 2]:.1f}), no distortion"
        )
    else:
        lines.append(f"focal fx {calib.K[0, 0]:.1f} px; from the homography alone {f_h:.1f} px")
    pitch_deg = np.degrees(a.pitch_rad)
    if not (1.0 <= a.height_m <= 100.0) or not (0.0 < pitch_deg < 85.0):
        lines.append(
            f"warning: a camera {a.height_m:.2f} m above the ground pitched {pitch_deg:.1f} deg down is unusual for a roadside camera; "
            "check the ground map's scale and orientation and the correspondences"
        )
    if calib.focal_estimated and (inl.mean() < 0.8 or np.sqrt(np.mean(calib.pose_residuals_px[inl] ** 2)) > 3.0):
        lines.append(
            "warning: many points disagree with a distortion-free camera centred on the image; if the lens distorts, "
            "give roadside.intrinsics and roadside.distortion"
        )
    if not calib.focal_estimated and np.isfinite(f_h) and abs(f_h / calib.K[0, 0] - 1.0) > 0.1:
        lines.append(
            f"warning: the points imply a focal length {100 * (f_h / calib.K[0, 0] - 1):+.0f}% off roadside.intrinsics.fx; "
            "check the intrinsics, the distortion and the ground map"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from truebox.generator.roadside.calibration import calibrate
    from truebox.generator.spec import load_spec

    try:
        spec = load_spec(args.spec)
        calib = calibrate(spec, threshold_px=args.threshold_px)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    out = args.out or spec.root / "roadside"
    print(format_report(calib))
    path = calib.save(out / "calibration.json")
    print(f"wrote {path}")
    if not args.no_figure:
        from truebox.generator.roadside.figures import plot_calibration, read_first_frame

        plate_img = None
        if spec.drone is not None and spec.drone.background is not None:
            import cv2

            bgr = cv2.imread(str(spec.drone.background), cv2.IMREAD_COLOR)
            plate_img = None if bgr is None else bgr[..., ::-1]
        road_img = read_first_frame(spec.roadside.video)
        fig = plot_calibration(calib, out / "calibration.png", plate_image=plate_img, road_image=road_img, magnify=args.magnify)
        print(f"wrote {fig}")
    if args.overlay is not None:
        import pyarrow.parquet as pq

        from truebox.generator.roadside.overlay import write_overlay

        try:
            tracks = pq.read_table(args.overlay)
            video = write_overlay(spec, calib, tracks, out / "overlay.mp4", rectified=args.rectified)
        except (OSError, ValueError) as exc:
            print(f"error: {args.overlay}: {exc}", file=sys.stderr)
            return 1
        print(f"wrote {video}")
    return 0
