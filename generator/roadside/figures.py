"""Calibration figure (the paper's Fig. 8): picked points vs their projections on both views."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from truebox.generator.geometry import apply_homography
from truebox.generator.roadside.calibration import RoadsideCalibration

__all__ = ["plot_calibration", "read_first_frame"]


def read_first_frame(video: Path) -> np.ndarray | None:
    """First frame of a video as ``(H, W, 3)`` uint8 RGB, or None when it cannot be decoded."""
    try:
        import av
    except ImportError as exc:  # pragma: no cover - av is a core dependency
        raise ImportError("reading the roadside video needs PyAV: install truebox with its video extra (`av`)") from exc
    try:
        with av.open(str(video)) as container:
            for frame in container.decode(video=0):
                return frame.to_ndarray(format="rgb24")
    except (OSError, av.error.FFmpegError):
        return None
    return None


def plot_calibration(
    calib: RoadsideCalibration,
    out_path: Path,
    *,
    plate_image: np.ndarray | None = None,
    road_image: np.ndarray | None = None,
    magnify: float = 10.0,
) -> Path:
    """Write a two-panel PNG: plate view (top) and raw roadside view (bottom).

    Yellow circles: picked points. Red crosses: the other view's picked point mapped
    through H (and the lens, on the roadside view). Lines: residual vectors times
    ``magnify``. Outliers are magenta and every point carries its row index.
    Images are ``(H, W, 3)`` uint8 RGB; either may be None (blank panel).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ImportError("the calibration figure needs matplotlib: install truebox with its `report` extra") from exc
    corr = calib.correspondences
    plate, raw = corr[:, :2], corr[:, 2:]
    lens = calib.lens
    road_from_plate = lens.distort_pixels(apply_homography(calib.H_road_from_plate, plate))
    plate_from_road = apply_homography(np.linalg.inv(calib.H_road_from_plate), lens.undistort_pixels(raw))
    fig, axes = plt.subplots(2, 1, figsize=(10, 11))
    w, h = calib.image_size
    panels = (
        (axes[0], plate_image, plate, plate_from_road, "drone plate (px)", None),
        (axes[1], road_image, raw, road_from_plate, f"roadside raw frame (px), residuals x{magnify:g}", (w, h)),
    )
    for ax, img, picked, mapped, title, size in panels:
        if img is not None:
            ax.imshow(img)
            ih, iw = img.shape[:2]
            ax.set_xlim(-0.03 * iw, 1.03 * iw)  # keep the view on the image; long vectors are clipped
            ax.set_ylim(1.03 * ih, -0.03 * ih)
        else:
            lo, hi = picked.min(0) - 50, picked.max(0) + 50
            if size is not None:
                lo, hi = np.minimum(lo, 0), np.maximum(hi, size)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(hi[1], lo[1])
            ax.set_aspect("equal")
        for i in range(picked.shape[0]):
            col = "yellow" if calib.inliers[i] else "magenta"
            ax.plot(*picked[i], "o", mfc="none", mec=col, ms=9, mew=2)
            ax.plot(*mapped[i], "x", color="red", ms=7, mew=2)
            tip = picked[i] + magnify * (mapped[i] - picked[i])
            ax.plot([picked[i, 0], tip[0]], [picked[i, 1], tip[1]], "-", color="cyan", lw=1)
            ax.annotate(str(i), picked[i], xytext=(6, -6), textcoords="offset points", color=col, fontsize=8)
        ax.set_title(title)
    a = calib.angles
    focal = f"f {calib.K[0, 0]:.0f} +- {calib.focal_sigma_px:.0f} px (estimated)" if calib.focal_estimated else f"f {calib.K[0, 0]:.0f} px"
    axes[1].text(
        0.01, 0.02,
        f"RMS {np.sqrt(np.mean(calib.residuals[calib.inliers] ** 2)):.2f} px, outliers {np.flatnonzero(~calib.inliers).tolist()}; "
        f"camera height {a.height_m:.2f} m, pitch {np.degrees(a.pitch_rad):.1f} deg, {focal}",
        transform=axes[1].transAxes, color="white", backgroundcolor="black", fontsize=9,
    )  # fmt: skip
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(f".{out_path.stem}.tmp{out_path.suffix}")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out_path)
    return out_path
