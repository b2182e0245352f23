"""Roadside video with the drone-derived footprints and cuboids drawn on it (the paper's Fig. 9)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from truebox.generator.roadside.calibration import RoadsideCalibration
from truebox.generator.roadside.labels import FrameGeometry, FrameLabels, TrackSeries, label_states
from truebox.generator.roadside.lens import LensModel

__all__ = ["write_overlay", "draw_labels"]

_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def _edge_polyline(a: np.ndarray, b: np.ndarray, lens: LensModel, rectified: bool, samples: int = 24) -> np.ndarray:
    """A cuboid edge between two emitted-pixel corners: straight in rectified pixels, curved in raw ones."""
    if rectified:
        return np.stack([a, b])
    ia, ib = lens.undistort_pixels(np.stack([a, b]).astype(np.float64))
    f = np.linspace(0.0, 1.0, samples)[:, None]
    return lens.distort_pixels(ia + f * (ib - ia))


def draw_labels(image: np.ndarray, labels: FrameLabels, lens: LensModel, *, rectified: bool = False) -> np.ndarray:
    """Draw one frame's cuboids (green; front face red), footprints (yellow) and 2D boxes (cyan).

    ``image``: ``(H, W, 3)`` uint8 BGR, drawn on a copy which is returned.
    """
    import cv2

    out = image.copy()
    shift = 4  # sub-pixel drawing
    scale = float(1 << shift)
    for i in range(len(labels)):
        cub = labels.cuboid_px[i].astype(np.float64)
        for a, b in _EDGES:
            front = (a, b) in ((0, 1), (4, 5), (0, 4), (1, 5))
            line = _edge_polyline(cub[a], cub[b], lens, rectified)
            if not np.isfinite(line).all() or np.abs(line).max() > 1e5:
                continue
            pts = np.round(line * scale).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(out, [pts], False, (0, 0, 255) if front else (0, 255, 0), 2, cv2.LINE_AA, shift)
        quad = labels.quad_px[i].astype(np.float64)
        if np.isfinite(quad).all() and np.abs(quad).max() < 1e5:
            ring = np.concatenate([_edge_polyline(quad[k], quad[(k + 1) % 4], lens, rectified) for k in range(4)])
            cv2.polylines(out, [np.round(ring * scale).astype(np.int32).reshape(-1, 1, 2)], True, (0, 255, 255), 1, cv2.LINE_AA, shift)
        x0, y0, x1, y1 = labels.bbox_xyxy[i]
        cv2.rectangle(out, (int(x0), int(y0)), (int(np.ceil(x1)), int(np.ceil(y1))), (255, 255, 0), 1)
        cv2.putText(out, f"{labels.track_id[i]} {labels.class_name[i]}", (int(x0), max(int(y0) - 4, 10)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)  # fmt: skip
    return out


def write_overlay(spec, calib: RoadsideCalibration, tracks_table, out_path: Path | str, *, rectified: bool = False, crf: int = 20) -> Path:
    """Decode ``spec.roadside.video``, draw the labels of every frame, encode H.264 to ``out_path``.

    Frame times come from the container's presentation timestamps (roadside clock).
    ``tracks_table``: ``pyarrow.Table`` of the tracks (or a TrackSeries). Writes to a
    temporary name and renames, so no half-written video is left behind.
    """
    try:
        import av
    except ImportError as exc:  # pragma: no cover - av is a core dependency
        raise ImportError("write_overlay needs PyAV (`av`), a core dependency of truebox: reinstall truebox") from exc
    import cv2

    if spec.roadside is None:
        raise ValueError(f"{spec.source}: the capture spec has no roadside section")
    series = tracks_table if isinstance(tracks_table, TrackSeries) else TrackSeries.from_table(tracks_table)
    geom = FrameGeometry(calib, rectified=rectified)
    maps = calib.lens.rectify_maps(calib.image_size) if rectified else None
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(f".{out_path.stem}.part{out_path.suffix or '.mp4'}")
    # Classes the spec does not list (e.g. an unclassified "vehicle") get the spec's default body.
    classes = {**{str(c): spec.vehicle_class(str(c)) for c in set(series.class_name.tolist())}, **spec.vehicles.classes}
    try:
        with av.open(str(spec.roadside.video)) as src, av.open(str(tmp), "w", format="mp4") as dst:
            vin = src.streams.video[0]
            rate = vin.average_rate or Fraction(round(spec.roadside.fps or 30))
            vout = dst.add_stream("libx264", rate=rate)
            vout.width, vout.height = vin.codec_context.width, vin.codec_context.height
            if (vout.width, vout.height) != tuple(calib.image_size):
                raise ValueError(
                    f"{spec.roadside.video}: frames are {vout.width}x{vout.height}, the calibration expects "
                    f"{calib.image_size[0]}x{calib.image_size[1]} (roadside.image_size)"
                )
            vout.pix_fmt = "yuv420p"
            vout.options = {"crf": str(crf)}
            for frame in src.decode(vin):
                t_road = float(frame.time)
                img = frame.to_ndarray(format="bgr24")
                if maps is not None:
                    img = cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR)
                t_drone = t_road - calib.time_offset_s
                labels = label_states(series.states_at(np.array([t_drone]))[0], geom, t_road, t_drone, classes)
                drawn = draw_labels(img, labels, calib.lens, rectified=rectified)
                for packet in vout.encode(av.VideoFrame.from_ndarray(drawn, format="bgr24")):
                    dst.mux(packet)
            for packet in vout.encode():
                dst.mux(packet)
        tmp.replace(out_path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out_path
