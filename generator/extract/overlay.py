"""Overlay video of an extraction: the plate view with oriented boxes, ids and front marks.

Drawn while the frames stream by, with each track's body estimate as it stands
at that frame (the final, whole-track body is in ``tracks.parquet``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["OverlayWriter", "draw_tracks"]

_COLOURS = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [220, 190, 255]],
    dtype=np.uint8,
)  # fmt: skip


def _import_av():
    try:
        import av
    except ImportError as exc:  # pragma: no cover - av is a core dependency
        raise ImportError("writing the overlay video needs PyAV: install truebox with its video extra (`pip install av`)") from exc
    return av


def draw_tracks(image: np.ndarray, states, fitter=None, scale: float = 1.0) -> np.ndarray:
    """Draw the confirmed, measured tracks of ``states`` on a BGR copy of ``image`` scaled by ``scale``.

    Boxes use the fitter's current body of each track when one is known. A line
    from the centre to the front marks the front; occluded boxes are dashed grey
    corners, truncated ones thin.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    else:
        img = img.copy()
    for i in range(len(states)):
        if not (states.confirmed[i] and states.measured[i]):
            continue
        tid = int(states.track_id[i])
        c = states.center_px[i].astype(np.float64)
        a = float(states.angle_rad[i])
        L, W = float(states.length_px[i]), float(states.width_px[i])
        body = fitter.body_preview(tid) if fitter is not None and fitter.has_template(tid) else None
        if body is not None:
            ca, sa = np.cos(a), np.sin(a)
            c = c + np.array([ca * body.offset_px[0] - sa * body.offset_px[1], sa * body.offset_px[0] + ca * body.offset_px[1]])
            a += body.angle_rad
            L, W = body.length_px, body.width_px
        f = np.array([np.cos(a), np.sin(a)])
        p = np.array([-f[1], f[0]])
        pts = np.array([c + f * L / 2 + p * W / 2, c + f * L / 2 - p * W / 2, c - f * L / 2 - p * W / 2, c - f * L / 2 + p * W / 2])
        colour = tuple(int(x) for x in _COLOURS[tid % len(_COLOURS)][::-1])
        if states.occluded[i]:
            colour = (160, 160, 160)
        thick = 1 if states.truncated[i] else 2
        q = np.round(pts * scale * 16).astype(np.int32)
        cv2.polylines(img, [q], True, colour, thick, cv2.LINE_AA, shift=4)
        tip = np.round((c + f * L / 2) * scale * 16).astype(np.int32)
        mid = np.round(c * scale * 16).astype(np.int32)
        cv2.line(img, tuple(mid), tuple(tip), colour, thick, cv2.LINE_AA, shift=4)
        org = tuple(int(v) for v in np.round((c - f * L / 2) * scale))
        cv2.putText(img, str(tid), org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return img


class OverlayWriter:
    """H.264 overlay sink: ``with OverlayWriter(path, fps) as w: w.on_frame(frame_input, states, fitter)``.

    Written to a temporary name and renamed on a clean exit; removed on an error.

    Args:
        path: the ``.mp4`` to write.
        fps: frame rate.
        max_width: frames wider than this are scaled down (a 4K plate encodes slowly).
    """

    def __init__(self, path, fps: float, max_width: int = 1920):
        self.path = Path(path)
        self.fps = float(fps)
        self.max_width = int(max_width)
        self._tmp = self.path.with_name(f".{self.path.name}.tmp.mp4")
        self._container = None
        self._stream = None
        self._scale = 1.0

    def __enter__(self) -> "OverlayWriter":
        return self

    def on_frame(self, frame_input, states, fitter=None) -> None:
        av = _import_av()
        image = np.asarray(frame_input.image)
        if self._container is None:
            h, w = image.shape[:2]
            self._scale = min(1.0, self.max_width / w)
            ow, oh = int(round(w * self._scale)) // 2 * 2, int(round(h * self._scale)) // 2 * 2
            from fractions import Fraction

            self._container = av.open(str(self._tmp), mode="w", format="mp4")
            self._stream = self._container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1001))
            self._stream.width, self._stream.height = ow, oh
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"preset": "veryfast", "crf": "23"}
        img = draw_tracks(image, states, fitter, self._scale)
        img = np.ascontiguousarray(img[: self._stream.height, : self._stream.width])
        frame = av.VideoFrame.from_ndarray(img, format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._container is not None:
            try:
                if exc_type is None:
                    for packet in self._stream.encode():
                        self._container.mux(packet)
            finally:
                self._container.close()
        if exc_type is None and self._container is not None:
            self._tmp.replace(self.path)
        else:
            self._tmp.unlink(missing_ok=True)
