"""FrameSource: decoded drone frames with container timestamps.

Frames come from a threaded PyAV decode. ``time_s`` is the presentation time
(PTS x time base, relative to the stream start), so a dropped frame leaves a gap
in time and in ``index`` (``round(time_s * fps)``) instead of shifting every
later frame.

With ``planes=True`` a 4:2:0 stream yields :class:`PlanarFrame`: the decoder's
luma and chroma planes as they are, with no colour conversion on the decode
path (a full-resolution BGR conversion costs about a tenth of a 4K H.264
decode). Colour is made on demand, at full resolution or straight at a reduced
one from the reduced planes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from truebox.generator.extract.types import Frame

__all__ = ["FrameSource", "PlanarFrame", "VideoError", "CorruptVideoError", "area_reduce"]

ON_CORRUPT = ("raise", "stop")
_LIMITED_TO_FULL = np.clip(np.round((np.arange(256) - 16) * 255.0 / 219.0), 0, 255).astype(np.uint8)
_CHROMA_TO_FULL = np.clip(np.round((np.arange(256) - 128) * 255.0 / 224.0 + 128), 0, 255).astype(np.uint8)


_PLANAR_FORMATS = ("yuv420p", "yuvj420p")


def area_reduce(image: np.ndarray, k: int) -> np.ndarray:
    """``(H, W[, C])`` -> ``(H // k, W // k[, C])``, each output pixel the mean of a ``k x k`` block.

    Even factors go by repeated halving: OpenCV's 2x area reduction is several
    times faster than its general integer-factor path (0.2 vs 1.3 ns a pixel).
    """
    k = int(k)
    if k < 1:
        raise ValueError(f"area_reduce: expected an integer factor >= 1, got {k}")
    h, w = image.shape[:2]
    out = image[: h // k * k, : w // k * k]
    while k > 1 and k % 2 == 0:
        out = cv2.resize(out, (out.shape[1] // 2, out.shape[0] // 2), interpolation=cv2.INTER_AREA)
        k //= 2
    if k > 1:
        out = cv2.resize(out, (out.shape[1] // k, out.shape[0] // k), interpolation=cv2.INTER_AREA)
    return out


@dataclass(frozen=True, eq=False)
class PlanarFrame(Frame):
    """A decoded 4:2:0 frame kept in its coded planes.

    Attributes:
        image: ``(H, W)`` uint8 luma Y as coded: studio range (16-235) unless
            ``full_range``. Fine for anything insensitive to gain and offset
            (patch correlation, features); :meth:`gray` gives 0-255 grey.
        chroma: ``(2, H/2, W/2)``-shaped pair of uint8 planes ``(U, V)`` (views of the
            decoder's buffers; rows may be padded, so each is an array of its own).
        full_range: the planes use the full 0-255 range (JPEG-style ``yuvj``).
    """

    chroma: tuple[np.ndarray, np.ndarray] = field(default=(), repr=False)
    full_range: bool = False
    source: Any = field(default=None, repr=False)

    def gray(self) -> np.ndarray:
        """``(H, W)`` uint8 grey on 0-255 (the luma a BGR decode would give)."""
        return np.ascontiguousarray(self.image) if self.full_range else cv2.LUT(self.image, _LIMITED_TO_FULL)

    def to_bgr(self) -> np.ndarray:
        """``(H, W, 3)`` uint8 BGR at full resolution (the decoder's own conversion when it is still at hand)."""
        if self.source is not None:
            return self.source.to_ndarray(format="bgr24")
        h, w = self.image.shape
        u, v = (_fit(cv2.resize(c, (c.shape[1] * 2, c.shape[0] * 2), interpolation=cv2.INTER_LINEAR), h, w) for c in self.chroma)
        return _ycc_to_bgr(self.image, u, v, self.full_range)

    def reduced_bgr(self, k: int, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """``(H // k, W // k, 3)`` uint8 BGR, area-averaged over ``k x k`` blocks.

        The planes are reduced first (luma by ``k``, the half-size chroma by
        ``k / 2``, so both land on the reduced grid) and then converted, which equals
        converting and then reducing up to rounding (the conversion is affine) at a
        fraction of the cost. ``k`` must be 1 or even.

        With ``region`` ``(x0, y0, x1, y1)`` on the reduced grid (x1, y1 exclusive) only
        that part is made: the same pixels as that crop of the whole reduction, as
        every block and every conversion is local.
        """
        if k == 1:
            whole = self.to_bgr()
            if region is None:
                return whole
            x0, y0, x1, y1 = self._check_region(1, region)
            return np.ascontiguousarray(whole[y0:y1, x0:x1])
        return self.planes_to_bgr(*self.reduced_planes(k, region))

    def reduced_planes(self, k: int, region: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The planes of :meth:`reduced_bgr` before the conversion: ``(Y, U, V)``, each ``(H // k, W // k)`` uint8 (``k`` even)."""
        if k < 2 or k % 2:
            raise ValueError(f"frame {self.index}: reduced_planes needs an even k, got {k}")
        x0, y0, x1, y1 = self._check_region(k, region)
        y = area_reduce(self.image[y0 * k : y1 * k, x0 * k : x1 * k], k)
        m = k // 2
        u, v = (_fit(area_reduce(c[y0 * m : y1 * m, x0 * m : x1 * m], m), y1 - y0, x1 - x0) for c in self.chroma)
        return y, u, v

    def planes_to_bgr(self, y: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Planes of one size in this frame's coding (studio or full range) -> ``(h, w, 3)`` uint8 BGR."""
        return _ycc_to_bgr(y, u, v, self.full_range)

    def _check_region(self, k: int, region: tuple[int, int, int, int] | None) -> tuple[int, int, int, int]:
        if k < 1 or (k > 1 and k % 2):
            raise ValueError(f"frame {self.index}: reduced_bgr needs k = 1 or an even k, got {k}")
        hs, ws = self.image.shape[0] // k, self.image.shape[1] // k
        if region is None:
            return 0, 0, ws, hs
        x0, y0, x1, y1 = (int(v) for v in region)
        if not (0 <= x0 < x1 <= ws and 0 <= y0 < y1 <= hs):
            raise ValueError(f"frame {self.index}: region {region} is not inside the {ws}x{hs} reduced grid")
        return x0, y0, x1, y1


def _fit(plane: np.ndarray, h: int, w: int) -> np.ndarray:
    """Crop or edge-extend a plane to ``(h, w)`` (a chroma plane of an odd-sized frame is a pixel short)."""
    plane = plane[:h, :w]
    if plane.shape != (h, w):
        plane = cv2.copyMakeBorder(plane, 0, h - plane.shape[0], 0, w - plane.shape[1], cv2.BORDER_REPLICATE)
    return plane


def _ycc_to_bgr(y: np.ndarray, u: np.ndarray, v: np.ndarray, full_range: bool) -> np.ndarray:
    """BT.601 Y'CbCr planes of one size -> ``(h, w, 3)`` uint8 BGR (studio range unless ``full_range``)."""
    if not full_range:
        y, u, v = cv2.LUT(y, _LIMITED_TO_FULL), cv2.LUT(u, _CHROMA_TO_FULL), cv2.LUT(v, _CHROMA_TO_FULL)
    return cv2.cvtColor(cv2.merge([y, v, u]), cv2.COLOR_YCrCb2BGR)  # OpenCV's YCrCb is full-range BT.601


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
        planes: yield :class:`PlanarFrame` (coded luma and chroma planes, no colour
            conversion) for 4:2:0 streams; other pixel formats still give BGR frames.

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
        planes: bool = False,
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
        self.planes = bool(planes)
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

    @staticmethod
    def _planar(frame, index: int, time_s: float) -> PlanarFrame:
        w, h = frame.width, frame.height
        out = []
        for i, (pw, ph) in enumerate(((w, h), ((w + 1) // 2, (h + 1) // 2), ((w + 1) // 2, (h + 1) // 2))):
            plane = frame.planes[i]
            out.append(np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[:ph, :pw])
        full = frame.format.name.startswith("yuvj") or int(getattr(frame, "color_range", 1) or 1) == 2
        return PlanarFrame(index=index, time_s=time_s, image=out[0], chroma=(out[1], out[2]), full_range=full, source=frame)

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
                if self.planes and f.format.name in _PLANAR_FORMATS:
                    yield self._planar(f, index, float(t))
                else:
                    yield Frame(index=index, time_s=float(t), image=self._image(f))
            if self.duration_s is not None:
                want = self.duration_s if self.end_s is None else min(self.end_s, self.duration_s)
                if last_good is None or last_good < want - 2.5 / self._fps:
                    self._fail(f"the stream ends before its declared duration of {want:.3f} s (truncated?)", last_good)
        finally:
            container.close()
