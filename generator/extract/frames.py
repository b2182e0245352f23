"""FrameSource: decoded drone frames with container timestamps.

Frames come from a threaded PyAV decode. ``time_s`` is the presentation time
(PTS x time base, relative to the stream start), so a dropped frame leaves a gap
in time and in ``index`` (``round(time_s * fps)``) instead of shifting every
later frame.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from truebox.generator.extract.types import Frame

__all__ = ["FrameSource", "VideoError", "CorruptVideoError"]

ON_CORRUPT = ("raise", "stop")
_LIMITED_TO_FULL = np.clip(np.round((np.arange(256) - 16) * 255.0 / 219.0), 0, 255).astype(np.uint8)


class VideoError(ValueError):
    """A video cannot be opened or read."""


class CorruptVideoError(VideoError):
    """Decoding failed part-way; ``last_good_s`` is the time of the last decoded frame (None if none)."""

    def __init__(self, message: str, last_good_s: float | None):
        super().__init__(message)
        self.last_good_s = last_good_s


def _import_av():
    try:
        import av
    except ImportError as exc:  # pragma: no cover - av is a core dependency
        raise ImportError("decoding drone video needs PyAV: install truebox with its video extra (`pip install av`)") from exc
    return av


class FrameSource:
    """Iterable of :class:`Frame` decoded from a video file.

    Args:
        path: the video file.
        stride: keep every ``stride``-th frame by frame index (index % stride == 0).
        start_s, end_s: keep frames with ``start_s <= time_s < end_s`` (seconds from the
            stream start); decoding seeks to the key frame before ``start_s``.
        gray: yield ``(H, W)`` uint8 luma instead of ``(H, W, 3)`` uint8 BGR.
        on_corrupt: ``"raise"`` raises :class:`CorruptVideoError` naming the file and the
            last good time when decoding fails or the stream ends before its declared
            duration; ``"stop"`` ends the iteration cleanly at the last good frame and
            records that time in ``stopped_early_at_s``.
        threads: decoder threads (0 lets FFmpeg choose).
        fps: frames per second to use for ``index`` (default: the container's rate).

    Raises:
        FileNotFoundError: the file does not exist (named).
        VideoError: it cannot be opened or holds no video stream (named).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        stride: int = 1,
        start_s: float | None = None,
        end_s: float | None = None,
        gray: bool = False,
        on_corrupt: str = "raise",
        threads: int = 0,
        fps: float | None = None,
    ):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"drone video not found: {self.path}")
        if not isinstance(stride, int) or stride < 1:
            raise ValueError(f"stride: expected an integer >= 1, got {stride!r}")
        if on_corrupt not in ON_CORRUPT:
            raise ValueError(f"on_corrupt: expected one of {ON_CORRUPT}, got {on_corrupt!r}")
        if start_s is not None and end_s is not None and end_s <= start_s:
            raise ValueError(f"end_s ({end_s}) must be after start_s ({start_s})")
        self.stride = stride
        self.start_s = start_s
        self.end_s = end_s
        self.gray = gray
        self.on_corrupt = on_corrupt
        self.threads = int(threads)
        self.stopped_early_at_s: float | None = None
        av = _import_av()
        try:
            with av.open(str(self.path)) as container:
                if not container.streams.video:
                    raise VideoError(f"{self.path}: no video stream in the file")
                st = container.streams.video[0]
                # r_frame_rate (guessed) ignores dropped frames; the average rate does not
                rate = st.guessed_rate or st.average_rate or st.base_rate
                self._time_base = float(st.time_base)
                self._start_pts = int(st.start_time or 0)
                self._size = (int(st.codec_context.width), int(st.codec_context.height))
                dur = None
                if st.duration:
                    dur = float(st.duration * st.time_base)
                elif container.duration:
                    dur = container.duration / 1e6
                self.duration_s = dur
        except av.error.FFmpegError as exc:
            raise VideoError(f"{self.path}: cannot open the video ({exc}); is it truncated or not a video?") from exc
        if fps is not None:
            self._fps = float(fps)
        elif rate:
            self._fps = float(rate)
        else:
            raise VideoError(f"{self.path}: the container declares no frame rate; give fps")
        if self._size[0] <= 0 or self._size[1] <= 0:
            raise VideoError(f"{self.path}: the video stream has no frame size")

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the decoded frames, pixels."""
        return self._size

    def expected_frames(self) -> int | None:
        """Frames this source should yield (from the declared duration), or None if unknown."""
        if self.duration_s is None:
            return None
        t0 = self.start_s or 0.0
        t1 = self.duration_s if self.end_s is None else min(self.end_s, self.duration_s)
        n = max(0, int(math.ceil((t1 - t0) * self._fps - 1e-6)))
        return int(math.ceil(n / self.stride))

    def _image(self, frame) -> np.ndarray:
        if self.gray and frame.format.name in ("yuv420p", "yuvj420p", "yuv422p", "yuv444p", "nv12", "gray"):
            plane = frame.planes[0]
            w, h = frame.width, frame.height
            buf = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
            y = buf[:h, :w]
            if frame.format.name.startswith("yuvj") or frame.format.name == "gray" or int(getattr(frame, "color_range", 1) or 1) == 2:
                return np.ascontiguousarray(y)
            return cv2.LUT(y, _LIMITED_TO_FULL)  # studio-range luma -> 0..255, as the BGR path gives
        return frame.to_ndarray(format="gray" if self.gray else "bgr24")

    def _fail(self, why: str, last_good: float | None) -> None:
        at = "no frame decoded" if last_good is None else f"last good frame at {last_good:.3f} s"
        msg = f"{self.path}: {why} ({at})"
        if self.on_corrupt == "raise":
            raise CorruptVideoError(msg, last_good)
        self.stopped_early_at_s = last_good if last_good is not None else 0.0
        self.stop_reason = msg

    def __iter__(self) -> Iterator[Frame]:
        av = _import_av()
        self.stopped_early_at_s = None
        self.stop_reason = ""
        try:
            container = av.open(str(self.path))
        except av.error.FFmpegError as exc:
            raise VideoError(f"{self.path}: cannot open the video ({exc})") from exc
        last_good: float | None = None
        try:
            st = container.streams.video[0]
            st.thread_type = "AUTO"
            st.codec_context.thread_count = self.threads
            if self.start_s:
                container.seek(int(self.start_s / self._time_base) + self._start_pts, stream=st, backward=True, any_frame=False)
            frames = container.decode(st)
            while True:
                try:
                    f = next(frames)
                except StopIteration:
                    break
                except av.error.FFmpegError as exc:
                    self._fail(f"decoding failed: {exc}", last_good)
                    return
                if f.pts is None:
                    continue
                t = (f.pts - self._start_pts) * self._time_base
                last_good = t
                if self.start_s is not None and t < self.start_s - 1e-6:
                    continue
                if self.end_s is not None and t >= self.end_s - 1e-6:
                    return
                index = int(round(t * self._fps))
                if index % self.stride:
                    continue
                yield Frame(index=index, time_s=float(t), image=self._image(f))
            if self.duration_s is not None:
                want = self.duration_s if self.end_s is None else min(self.end_s, self.duration_s)
                if last_good is None or last_good < want - 2.5 / self._fps:
                    self._fail(f"the stream ends before its declared duration of {want:.3f} s (truncated?)", last_good)
        finally:
            container.close()
