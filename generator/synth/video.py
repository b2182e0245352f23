"""H.264 video sink with exact presentation timestamps (PyAV).

``with VideoSink(path, size, fps) as sink: sink.write(image, frame_index)``.
The time base is one frame period, so a skipped index leaves a PTS gap and
never shifts later frames. Written to a temporary name, renamed on success.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

__all__ = ["VideoSink", "fps_fraction"]


def fps_fraction(fps: float) -> Fraction:
    """A frame rate as an exact fraction (23.976... -> 24000/1001, 60.0 -> 60)."""
    f = Fraction(fps).limit_denominator(1001)
    if abs(float(f) - fps) > 1e-6:
        f = Fraction(fps).limit_denominator(100000)
    return f


class VideoSink:
    """Context-managed H.264 (libx264, yuv420p) writer.

    Args:
        path: output ``.mp4``.
        size: ``(width, height)``, even numbers.
        fps: nominal frame rate; frame ``i`` has PTS ``i`` in units of ``1 / fps``.
        crf: x264 constant rate factor (18 is visually near-lossless, like a drone's high bitrate).
        preset: x264 preset.
        threads: encoder threads (None: x264's choice).
    """

    def __init__(self, path: Path | str, size: tuple[int, int], fps: float, crf: int = 18, preset: str = "medium", threads: int | None = None):
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        if self.size[0] % 2 or self.size[1] % 2:
            raise ValueError(f"{self.path}: H.264 yuv420p needs an even frame size, got {self.size[0]}x{self.size[1]}")
        self.rate = fps_fraction(fps)
        self.crf = crf
        self.preset = preset
        self.threads = threads
        self._tmp = self.path.with_name(f".{self.path.name}.part")
        self._container = None
        self._stream = None
        self._last = -1
        self.frames_written = 0

    def __enter__(self) -> "VideoSink":
        try:
            import av
        except ImportError as exc:  # pragma: no cover - av is a core dependency
            raise ImportError("writing video needs PyAV: install truebox with its video extra (`pip install av`)") from exc
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        s = self._container.add_stream("libx264", rate=self.rate)
        s.width, s.height = self.size
        s.pix_fmt = "yuv420p"
        s.time_base = 1 / self.rate
        s.options = {"crf": str(self.crf), "preset": self.preset}
        if self.threads:
            s.options = {**s.options, "threads": str(int(self.threads))}
        self._stream = s
        return self

    def write(self, image: np.ndarray, index: int) -> None:
        """Encode one ``(h, w, 3)`` uint8 BGR frame as frame ``index`` (strictly increasing)."""
        import av

        if image.shape != (self.size[1], self.size[0], 3) or image.dtype != np.uint8:
            raise ValueError(f"{self.path}: expected a ({self.size[1]}, {self.size[0]}, 3) uint8 frame, got {image.shape} {image.dtype}")
        if index <= self._last:
            raise ValueError(f"{self.path}: frame indices must increase, got {index} after {self._last}")
        f = av.VideoFrame.from_ndarray(image, format="bgr24")
        f.pts = int(index)
        f.time_base = 1 / self.rate
        for pkt in self._stream.encode(f):
            self._container.mux(pkt)
        self._last = index
        self.frames_written += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                for pkt in self._stream.encode():
                    self._container.mux(pkt)
            self._container.close()
        finally:
            if exc_type is None:
                os.replace(self._tmp, self.path)
            elif self._tmp.exists():
                self._tmp.unlink()
