"""The front half of extraction: capture spec -> registered frames with vehicle blobs.

:func:`iter_detections` streams one :class:`Detected` per decoded frame. Decoding,
registration and detection each run in a thread of their own, a few frames apart
(memory does not grow with the video): the stabiliser registers frame ``i`` while
the detector works on frame ``i - 1``, so it leaves out the moving objects of frame
``i - 2`` (grown by the distance a vehicle may travel meanwhile); which mask serves
which frame does not depend on timing, so every run gives the same registrations.
:func:`detect_to_dir` writes ``registration.parquet`` and ``detections.parquet``
(and optionally an overlay video) atomically: under temporary names first,
renamed only when everything succeeded.

Each registered frame goes to the detector as a :class:`_WorkWarp`, which
resamples the frame onto the detector's grid whole or only the parts it asks for
(the detector's tile path), from the planes reduced to about the work scale.
"""

from __future__ import annotations

import contextlib

import logging
import os
import queue
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from truebox.generator.extract.background import BackgroundModel
from truebox.generator.extract.detect import MotionDetector
from truebox.generator.extract.frames import FrameSource, PlanarFrame, area_reduce
from truebox.generator.extract.stabilize import Stabilizer, valid_mask_for, warp_to_plate
from truebox.generator.extract.types import Blobs, Frame, Registration
from truebox.generator.spec import CaptureSpec

__all__ = [
    "Detected",
    "PlateView",
    "DetectionStream",
    "RegistrationError",
    "iter_detections",
    "detect_to_dir",
    "load_plate",
    "check_plate_size",
    "median_background",
    "prefetch",
    "REGISTRATION_FILE",
    "DETECTIONS_FILE",
    "OVERLAY_FILE",
]

log = logging.getLogger(__name__)

REGISTRATION_FILE = "registration.parquet"
DETECTIONS_FILE = "detections.parquet"
OVERLAY_FILE = "detections_overlay.mp4"
# The stabiliser registers frame i with the moving mask of frame i - MASK_LAG (so it
# runs beside the detector of frame i - 1), grown by MASK_GROW_M a frame of lag.
MASK_LAG = 2
MASK_GROW_M = 0.5


class RegistrationError(ValueError):
    """Too many frames of a capture could not be registered to the plate."""


@dataclass(frozen=True, eq=False)
class Detected:
    """One frame after stabilisation and detection.

    Attributes:
        frame: the decoded frame; for 4:2:0 video a :class:`PlanarFrame` (``image`` is
            the luma as coded, colour comes from ``to_bgr()``), as no consumer of the
            front half needs full-resolution colour of every frame.
        registration: its frame -> plate registration.
        blobs: the vehicle blobs, plate pixels (empty when not registered).
        plate_size: ``(width, height)`` of the plate grid.
        plate_image: ``(Hp, Wp, 3)`` uint8 BGR, the frame resampled on the plate grid
            (``(0, 0, 3)`` when the frame is not registered). Resampled on first use:
            detection works on a downscaled grid, so a consumer that does not need
            the full-resolution image does not pay for it.
        plate_view: the same image as a :class:`PlateView`, resampled only where it
            is read (the box fitter reads around the vehicles alone).
        valid_mask: ``(Hp, Wp)`` bool, plate pixels the frame covers (``(0, 0)`` when
            not registered); computed on first use.
    """

    frame: Frame
    registration: Registration
    blobs: Blobs
    plate_size: tuple[int, int]

    @cached_property
    def plate_view(self) -> "PlateView":
        return PlateView(self.frame, self.registration, self.plate_size)

    @property
    def plate_image(self) -> np.ndarray:
        return self.plate_view.full()

    @cached_property
    def valid_mask(self) -> np.ndarray:
        if not self.registration.ok:
            return np.zeros((0, 0), bool)
        h, w = self.frame.image.shape[:2]
        return valid_mask_for(self.registration, (w, h), self.plate_size)


class PlateView:
    """One registered frame on the plate grid at full resolution, resampled where it is read.

    ``shape`` is ``(Hp, Wp, 3)``; :meth:`region` resamples one rectangle,
    :meth:`full` (or ``np.asarray``) the whole grid, once. The frame's colour
    conversion is made on first use and kept for later reads. An unregistered
    frame has shape ``(0, 0, 3)``.
    """

    def __init__(self, frame: Frame, registration: Registration, plate_size: tuple[int, int]):
        self.frame = frame
        self.registration = registration
        self.plate_size = (int(plate_size[0]), int(plate_size[1]))
        ok = registration.ok
        self.shape = (self.plate_size[1], self.plate_size[0], 3) if ok else (0, 0, 3)
        self._bgr: np.ndarray | None = None
        self._full: np.ndarray | None = None

    def _source(self) -> np.ndarray:
        if self._bgr is None:
            self._bgr = _bgr(self.frame)
        return self._bgr

    def region(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """``(y1 - y0, x1 - x0, 3)`` uint8 BGR: the plate rectangle ``(x0, y0, x1, y1)`` (x1, y1 exclusive)."""
        if not self.registration.ok:
            raise ValueError(f"frame {self.frame.index}: not registered ({self.registration.reason}), it has no plate image")
        if self._full is not None:
            x0, y0, x1, y1 = box
            return self._full[y0:y1, x0:x1]
        return warp_to_plate(self._source(), self.registration, self.plate_size, region=box)

    def release(self) -> None:
        """Let go of the frame's colour conversion (made again on the next read): for frames kept a while."""
        self._bgr = None

    def full(self) -> np.ndarray:
        """``(Hp, Wp, 3)`` uint8 BGR, the whole plate grid (made once)."""
        if self._full is None:
            if not self.registration.ok:
                self._full = np.zeros((0, 0, 3), np.uint8)
            else:
                self._full = warp_to_plate(self._source(), self.registration, self.plate_size)
            self._bgr = None
        return self._full

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        img = self.full()
        return img if dtype is None else img.astype(dtype)


def _bgr(frame: Frame) -> np.ndarray:
    """The frame as ``(H, W, 3)`` uint8 BGR, whatever form it was decoded in."""
    if isinstance(frame, PlanarFrame):
        return frame.to_bgr()
    return frame.image if frame.image.ndim == 3 else cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR)


# -- inputs -------------------------------------------------------------------


def load_plate(path: Path) -> np.ndarray:
    """Read a background plate as ``(H, W, 3)`` uint8 BGR; ValueError naming the file if unreadable."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"background plate not found: {p}")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{p}: cannot read the background plate as an image")
    return img


def check_plate_size(plate_size: tuple[int, int], video_size: tuple[int, int], plate_name: str, video_name: str) -> None:
    """Raise ValueError naming both files unless the plate is within half to twice the frame size."""
    (pw, ph), (vw, vh) = plate_size, video_size
    rw, rh = pw / float(vw), ph / float(vh)
    if not (0.5 <= rw <= 2.0 and 0.5 <= rh <= 2.0) or not (0.67 <= rw / rh <= 1.5):
        raise ValueError(
            f"plate {plate_name} is {pw}x{ph} px but video {video_name} is {vw}x{vh} px: a plate must be the drone "
            f"view at about the video's resolution (0.5x to 2x each side, similar aspect); is it the plate of this video?"
        )


def median_background(
    video: Path, *, n_samples: int = 25, fps: float | None = None, stabilizer_options: dict | None = None
) -> BackgroundModel:
    """Temporal-median background on the grid of the video's first frame.

    Frames spread evenly over the video are registered to the first frame and the
    per-pixel median is taken; vehicles that move at some point during the video vanish.
    """
    src = FrameSource(video, fps=fps)
    first = next(iter(FrameSource(video, fps=fps, end_s=1.5 / src.fps)), None)
    if first is None:
        raise ValueError(f"{video}: no frame could be decoded for the median background")
    stab = Stabilizer(first.image, use_prior=False, **(stabilizer_options or {}))
    dur = src.duration_s or 0.0
    times = np.linspace(0.0, max(0.0, dur - 1.0 / src.fps), n_samples) if dur > 0 else np.zeros(1)

    def samples() -> Iterator[tuple[Frame, Registration]]:
        for t in times:
            f = next(iter(FrameSource(video, fps=fps, start_s=float(t), end_s=float(t) + 1.5 / src.fps, on_corrupt="stop")), None)
            if f is not None:
                yield f, stab.estimate(f)

    return BackgroundModel.from_median(samples(), plate_size=(first.image.shape[1], first.image.shape[0]), min_samples=min(5, len(times)))


# -- streaming ------------------------------------------------------------------


def prefetch(items: Iterable, depth: int, name: str = "truebox-decode") -> Iterator:
    """Iterate ``items`` in a background thread, at most ``depth`` ahead; its errors re-raise here.

    Closing the returned iterator (or leaving it early) stops the thread, which
    then closes the iterator of ``items`` it was running (a generator's
    ``finally`` runs there).
    """
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    done = object()
    stop = threading.Event()

    def work() -> None:
        it = iter(items)
        try:
            for x in it:
                while not stop.is_set():
                    try:
                        q.put(x, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(done)
        except BaseException as exc:  # handed to the consumer, which re-raises it
            q.put(exc)
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                try:
                    close()
                except Exception:  # a failure while closing must not hide the stream's own outcome
                    log.exception("closing %s", name)

    t = threading.Thread(target=work, name=name, daemon=True)
    t.start()
    try:
        while True:
            x = q.get()
            if x is done:
                return
            if isinstance(x, BaseException):
                raise x
            yield x
    finally:
        stop.set()
        while t.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                t.join(timeout=0.05)


def _moving_mask(blobs: Blobs, det: MotionDetector, grow_px: int) -> np.ndarray | None:
    """Boxes of the blobs grown by ``grow_px`` plate pixels, on the detector's work grid."""
    if len(blobs) == 0:
        return None
    w, h = det.work_size
    sx, sy = w / det.plate_size[0], h / det.plate_size[1]
    m = np.zeros((h, w), bool)
    for u0, v0, u1, v1 in blobs.boxes_xyxy:
        a0, b0 = max(0, int((u0 - grow_px) * sx)), max(0, int((v0 - grow_px) * sy))
        a1, b1 = min(w, int(np.ceil((u1 + grow_px) * sx))), min(h, int(np.ceil((v1 + grow_px) * sy)))
        m[b0:b1, a0:a1] = True
    return m


class _WorkWarp:
    """One registered frame, resampled on request onto the detector's work grid or parts of it.

    The frame is first reduced by area averaging to about the work scale (no
    aliasing; for planar frames the planes are reduced before the colour
    conversion), then warped; both are far cheaper than a full-resolution warp.
    A part is reduced and warped from the part of the frame it needs only (the
    homography composed with the two translations): the same pixels as that crop
    of the whole warp, up to a grey level where OpenCV rounds a coordinate the
    other way.
    """

    def __init__(self, frame: Frame, reg: Registration, det: MotionDetector):
        self.frame = frame
        h, w = frame.image.shape[:2]
        self.work_size = ww, wh = det.work_size
        S_work = np.diag([ww / det.plate_size[0], wh / det.plate_size[1], 1.0])
        # an integer reduction (fast area averaging) to no less than the work scale
        k = max(1, int(np.floor(1.0 / max(S_work[0, 0], S_work[1, 1]))))
        self.k = k
        self.small_size = (w // k, h // k)
        # pixel centres: full = k * small + (k - 1) / 2
        S_frame = np.array([[1.0 / k, 0, -(k - 1) / (2.0 * k)], [0, 1.0 / k, -(k - 1) / (2.0 * k)], [0, 0, 1.0]])
        self.H = S_work @ reg.H_plate_from_frame @ np.linalg.inv(S_frame)  # work <- reduced frame
        self._small: np.ndarray | None = None
        self._planes_k: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _planar(self) -> bool:
        return isinstance(self.frame, PlanarFrame) and self.k % 2 == 0

    def _planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The planes reduced by ``k`` (planar frames, even ``k``), made once."""
        if self._planes_k is None:
            self._planes_k = self.frame.reduced_planes(self.k)
        return self._planes_k

    def _reduced(self, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The frame area-reduced by ``k`` (BGR), or the part ``region`` ``(x0, y0, x1, y1)`` of it."""
        f, k = self.frame, self.k
        if self._small is None:
            if self._planar():
                if region is not None:
                    if self._planes_k is None:
                        return f.reduced_bgr(k, region)
                    x0, y0, x1, y1 = region
                    return f.planes_to_bgr(*(p[y0:y1, x0:x1] for p in self._planes_k))
                self._small = f.planes_to_bgr(*self._planes())
            else:
                self._small = area_reduce(_bgr(f), k)
        if region is None:
            return self._small
        x0, y0, x1, y1 = region
        return self._small[y0:y1, x0:x1]

    def full(self) -> tuple[np.ndarray, np.ndarray]:
        """``(work image (wh, ww, 3) uint8, its coverage (wh, ww) bool)`` of the whole grid."""
        small = self._reduced()
        work = cv2.warpPerspective(small, self.H, self.work_size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return work, self.valid()

    def valid(self) -> np.ndarray:
        """``(wh, ww)`` bool, the work pixels the frame covers (off its blended border)."""
        sw, sh = self.small_size
        ww, wh = self.work_size
        corners = np.array([[2, 2], [sw - 3, 2], [sw - 3, sh - 3], [2, sh - 3]], float)
        q = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), self.H).reshape(-1, 2)
        valid = np.zeros((wh, ww), np.uint8)
        cv2.fillConvexPoly(valid, np.round(q * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
        return valid.view(bool)

    def warp(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """``(y1 - y0, x1 - x0, 3)`` uint8: the work-grid rectangle ``(x0, y0, x1, y1)`` (x1, y1 exclusive)."""
        x0, y0, x1, y1 = box
        sw, sh = self.small_size
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float).reshape(-1, 1, 2)
        q = cv2.perspectiveTransform(corners, np.linalg.inv(self.H)).reshape(-1, 2)
        # the frame pixels the bilinear samples read, and 2 more
        a0, b0 = max(0, int(np.floor(q[:, 0].min())) - 2), max(0, int(np.floor(q[:, 1].min())) - 2)
        a1, b1 = min(sw, int(np.ceil(q[:, 0].max())) + 3), min(sh, int(np.ceil(q[:, 1].max())) + 3)
        if a1 <= a0 or b1 <= b0:
            return np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
        src = self._reduced((a0, b0, a1, b1))
        Ht = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]]) @ self.H @ np.array([[1.0, 0, a0], [0, 1.0, b0], [0, 0, 1.0]])
        return cv2.warpPerspective(src, Ht, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def coarse(self) -> np.ndarray:
        """``(ceil(wh / 2), ceil(ww / 2), 3)`` uint8: the frame at half the work resolution, pixel ``i`` over work pixels ``2i, 2i + 1``."""
        ww, wh = self.work_size
        if self._planar():
            # the planes of the work image halved, then converted: the same whether the
            # whole frame was warped or not
            small2 = self.frame.planes_to_bgr(*(area_reduce(p, 2) for p in self._planes()))
        else:
            # the colour conversion of the whole-frame path (the decoder's for k = 1)
            small2 = area_reduce(self._reduced(), 2)
        # reduced-frame pixel = 2 * halved pixel + 0.5; work pixel = 2 * coarse pixel + 0.5
        B = np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1.0]])
        Hc = np.linalg.inv(B) @ self.H @ B
        return cv2.warpPerspective(small2, Hc, ((ww + 1) // 2, (wh + 1) // 2), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def _register(frame: Frame, stab: Stabilizer, moving: np.ndarray | None) -> Registration:
    """One frame's registration (the stabiliser works on luma: planar frames hand theirs over as decoded)."""
    k = stab.refine_downscale
    reduced = None if k == 1 else area_reduce(frame.image, k)
    return stab.estimate(frame, moving, reduced=reduced)


class _Closed(Exception):
    """The stream was closed while the stabiliser waited for a detection."""


class _Masks:
    """The detections' moving masks, handed back to the stabiliser's thread in frame order.

    The stabiliser registers frame ``i`` with the mask of frame ``i - lag``; it runs
    ahead of the detector by up to ``lag - 1`` frames, and which mask a frame gets
    does not depend on timing (the same registrations every run).
    """

    def __init__(self) -> None:
        self._q: queue.Queue = queue.Queue()
        self._closed = threading.Event()

    def put(self, mask: np.ndarray | None) -> None:
        self._q.put(mask)

    def take(self) -> np.ndarray | None:
        while True:
            try:
                return self._q.get(timeout=0.1)
            except queue.Empty:
                if self._closed.is_set():
                    raise _Closed() from None

    def close(self) -> None:
        self._closed.set()


def _registered(src: FrameSource, stab: Stabilizer, masks: _Masks, lag: int) -> Iterator[tuple[Frame, Registration]]:
    """``(frame, registration)`` of each decoded frame, the mask of the frame ``lag`` before leaving moving objects out."""
    frames = prefetch(src, depth=3)
    try:
        for i, frame in enumerate(frames):
            moving = masks.take() if i >= lag else None
            yield frame, _register(frame, stab, moving)
    finally:
        frames.close()


def _check_bad(bad: list[tuple[int, float, str]], limit: float, video: Path, seen: int) -> None:
    if len(bad) > limit:
        shown = ", ".join(f"{i} ({t:.2f} s: {r})" for i, t, r in bad[:5])
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise RegistrationError(
            f"{video}: {len(bad)} of {seen} frames could not be registered to the plate (allowed {limit:.0f}): "
            f"frames {shown}{more}. Check the background plate, the ROI and the video."
        )


class DetectionStream(Iterator[Detected]):
    """The iterator :func:`iter_detections` returns.

    Attributes:
        source: the FrameSource being read (``source.stopped_early_at_s`` is set when a
            corrupt video ended the stream early with ``on_corrupt="stop"``).
        bad_frames: ``(index, time_s, reason)`` of every frame that could not be registered.
    """

    def __init__(self, source: FrameSource, gen: Iterator[Detected], bad: list[tuple[int, float, str]]):
        self.source = source
        self.bad_frames = bad
        self._gen = gen

    @property
    def stopped_early_at_s(self) -> float | None:
        return self.source.stopped_early_at_s

    def __next__(self) -> Detected:
        return next(self._gen)

    def close(self) -> None:
        self._gen.close()


def iter_detections(
    spec: CaptureSpec,
    *,
    stride: int = 1,
    start_s: float | None = None,
    end_s: float | None = None,
    on_corrupt: str = "raise",
    max_bad_fraction: float = 0.05,
    progress: bool = True,
    threads: int = 0,
    stabilizer_options: dict[str, Any] | None = None,
    detector_options: dict[str, Any] | None = None,
    background: BackgroundModel | None = None,
    opencv_threads: int | None = 1,
) -> DetectionStream:
    """Stream registered, detected frames of a capture.

    Args:
        spec: the capture spec (``drone.video``, ``drone.background`` or median,
            ``drone.roi``, ``ground``, ``vehicles.classes``, ``fps``).
        stride, start_s, end_s, on_corrupt, threads: passed to :class:`FrameSource`.
        max_bad_fraction: more unregistrable frames than this fraction of the frames
            raises :class:`RegistrationError` naming them (raised as soon as the
            fraction of the expected frame count is exceeded).
        progress: show a progress bar (tqdm) on stderr.
        stabilizer_options, detector_options: keyword settings of the stages.
        background: use this background instead of the spec's.
        opencv_threads: OpenCV's thread count while a frame is detected (restored before
            the frame is handed on; the setting is the process's, so the stabiliser's
            thread works under it meanwhile too). 1 by default: the decoder's threads
            already keep the other cores busy, and OpenCV's own splitting of every call
            then costs a quarter more CPU for the same work. None leaves OpenCV's setting.

    Returns:
        A :class:`DetectionStream` yielding one :class:`Detected` per decoded frame, in
        order; frames that could not be registered come with ``registration.ok ==
        False`` and no blobs. Inputs are checked before it is returned.

    Raises:
        FileNotFoundError, VideoError: the video is missing or unreadable.
        ValueError: the plate's size does not fit the video's.
        RegistrationError: too many frames could not be registered.
    """
    video = spec.drone.video
    src = FrameSource(video, stride=stride, start_s=start_s, end_s=end_s, on_corrupt=on_corrupt, threads=threads, fps=spec.fps, planes=True)
    if background is None:
        if spec.drone.background is not None:
            plate = load_plate(spec.drone.background)
            check_plate_size((plate.shape[1], plate.shape[0]), src.size, str(spec.drone.background), str(video))
            background = BackgroundModel.from_plate(plate)
        else:
            background = median_background(video, fps=spec.fps, stabilizer_options=stabilizer_options)
    else:
        check_plate_size(background.size, src.size, str(spec.drone.background or "(median background)"), str(video))
    plate_size = background.size
    stab = Stabilizer(background.image, roi=spec.drone.roi, **(stabilizer_options or {}))
    det = MotionDetector(background, spec.ground.ground_map(), spec.vehicles.classes, roi=spec.drone.roi, **(detector_options or {}))
    # half a metre around each blob for every frame the mask is older than the frame it serves
    grow = int(np.ceil(MASK_GROW_M * MASK_LAG / det.plate_m_per_px))
    bad: list[tuple[int, float, str]] = []
    if opencv_threads is not None and int(opencv_threads) < 1:
        raise ValueError(f"opencv_threads: expected None or an integer >= 1, got {opencv_threads!r}")
    stages = _OpenCVThreads(opencv_threads)
    return DetectionStream(src, _stream(src, stab, det, plate_size, grow, bad, max_bad_fraction, progress, stages), bad)


class _OpenCVThreads:
    """Context manager: OpenCV's thread count set to ``n`` inside, the previous one restored on exit (None: untouched)."""

    def __init__(self, n: int | None):
        self.n = None if n is None else int(n)
        self._old: int | None = None

    def __enter__(self) -> None:
        if self.n is not None:
            self._old = cv2.getNumThreads()
            cv2.setNumThreads(self.n)

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            cv2.setNumThreads(self._old)
            self._old = None


def _stream(src, stab, det, plate_size, grow, bad, max_bad_fraction, progress, stages, lag=MASK_LAG) -> Iterator[Detected]:
    """Decode (one thread), register (another) and detect (here), each a few frames ahead of the next."""
    video = src.path
    expected = src.expected_frames()
    seen = 0
    masks = _Masks()
    registered = prefetch(_registered(src, stab, masks, lag), depth=lag, name="truebox-register")
    pairs: Iterable[tuple[Frame, Registration]] = registered
    if progress:
        from tqdm import tqdm

        pairs = tqdm(pairs, total=expected, unit="frame", desc=f"detect {video.name}", leave=False)
    try:
        for frame, reg in pairs:
            seen += 1
            if not reg.ok:
                masks.put(None)
                bad.append((frame.index, frame.time_s, reg.reason))
                if expected:
                    _check_bad(bad, max_bad_fraction * expected, video, seen)
                yield Detected(frame, reg, Blobs.empty(frame.index, frame.time_s), plate_size)
                continue
            with stages:
                # the detector warps the whole frame or only the parts around candidates
                blobs = det.detect(_WorkWarp(frame, reg, det), frame.index, frame.time_s)
            masks.put(_moving_mask(blobs, det, grow))
            yield Detected(frame, reg, blobs, plate_size)
    finally:
        masks.close()
        registered.close()
    _check_bad(bad, max_bad_fraction * max(seen, 1), video, seen)
    if src.stopped_early_at_s is not None:
        log.warning("%s; stopped there", src.stop_reason)


# -- writing ----------------------------------------------------------------------


def _schemas():
    from truebox.schemas.drone import detections_schema, registration_schema

    return registration_schema(), detections_schema()


class _Overlay:
    """Stabilised frames with blob boxes, as H.264 mp4 (long side at most 1920 px)."""

    def __init__(self, path: Path, plate_size: tuple[int, int], fps: float):
        import av
        from fractions import Fraction

        s = min(1.0, 1920.0 / max(plate_size))
        self.scale = s
        self.size = (int(plate_size[0] * s) // 2 * 2, int(plate_size[1] * s) // 2 * 2)
        self.container = av.open(str(path), "w", format="mp4")
        self.stream = self.container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        self.stream.width, self.stream.height = self.size
        self.stream.pix_fmt = "yuv420p"
        self.stream.options = {"preset": "veryfast", "crf": "23"}
        self._av = av

    def add(self, d: Detected) -> None:
        if d.plate_image.size:
            img = cv2.resize(d.plate_image, self.size, interpolation=cv2.INTER_AREA)
        else:
            img = np.zeros((self.size[1], self.size[0], 3), np.uint8)
            cv2.putText(img, f"frame {d.frame.index}: not registered", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 255), 2)
        for (u0, v0, u1, v1), edge in zip(d.blobs.boxes_xyxy, d.blobs.touches_edge):
            p0 = (int(u0 * self.scale), int(v0 * self.scale))
            p1 = (int(u1 * self.scale), int(v1 * self.scale))
            cv2.rectangle(img, p0, p1, (0, 165, 255) if edge else (0, 255, 0), 2)
        frame = self._av.VideoFrame.from_ndarray(img, format="bgr24")
        for pkt in self.stream.encode(frame):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode():
            self.container.mux(pkt)
        self.container.close()


def detect_to_dir(spec: CaptureSpec, out_dir: str | os.PathLike, overlay: bool = False, **options: Any) -> dict[str, Any]:
    """Run the front half on a capture and write its outputs into ``out_dir``.

    Writes ``registration.parquet`` (per frame: frame, time_s, ok, inliers,
    residual_px, H_plate_from_frame as 9 floats row-major, reason) and
    ``detections.parquet`` (per blob: frame, time_s, blob, box_xyxy_px, centroid_px,
    area_m2, length_m, width_m, touches_edge), plus ``detections_overlay.mp4`` with
    ``overlay``. Files appear only when everything succeeded; on failure nothing new
    is left in ``out_dir``.

    Args:
        spec: the capture spec.
        out_dir: output folder (created if missing).
        overlay: also write the overlay video.
        **options: passed to :func:`iter_detections`.

    Returns:
        Summary: frames, registered, blobs, stopped_early_at_s, and the paths written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    reg_schema, det_schema = _schemas()
    tag = f".tmp-{os.getpid()}-{threading.get_ident()}"
    targets = {REGISTRATION_FILE: out / REGISTRATION_FILE, DETECTIONS_FILE: out / DETECTIONS_FILE}
    if overlay:
        targets[OVERLAY_FILE] = out / OVERLAY_FILE
    temps = {k: v.with_name(f".{v.name}{tag}") for k, v in targets.items()}
    writers: list[Any] = []
    ov = None
    summary: dict[str, Any] = {"frames": 0, "registered": 0, "blobs": 0, "stopped_early_at_s": None}
    reg_rows: dict[str, list] = {n: [] for n in reg_schema.names}
    det_rows: dict[str, list] = {n: [] for n in det_schema.names}

    def flush(force: bool = False) -> None:
        if force or len(reg_rows[reg_schema.names[0]]) >= 512:
            reg_w.write_table(pa.Table.from_pydict(reg_rows, schema=reg_schema))
            for v in reg_rows.values():
                v.clear()
            det_w.write_table(pa.Table.from_pydict(det_rows, schema=det_schema))
            for v in det_rows.values():
                v.clear()

    try:
        reg_w = pq.ParquetWriter(temps[REGISTRATION_FILE], reg_schema)
        writers.append(reg_w)
        det_w = pq.ParquetWriter(temps[DETECTIONS_FILE], det_schema)
        writers.append(det_w)
        fps = spec.fps
        stream = iter_detections(spec, **options)
        for d in stream:
            if overlay and ov is None:
                ov = _Overlay(temps[OVERLAY_FILE], d.plate_size, fps or stream.source.fps)
            r = d.registration
            summary["frames"] += 1
            summary["registered"] += int(r.ok)
            reg_rows["frame"].append(d.frame.index)
            reg_rows["time_s"].append(d.frame.time_s)
            reg_rows["ok"].append(bool(r.ok))
            reg_rows["inliers"].append(int(r.inliers))
            reg_rows["residual_px"].append(float(r.residual_px))
            reg_rows["H_plate_from_frame"].append(np.asarray(r.H_plate_from_frame, float).ravel().tolist())
            reg_rows["reason"].append(r.reason)
            b = d.blobs
            for i in range(len(b)):
                det_rows["frame"].append(d.frame.index)
                det_rows["time_s"].append(d.frame.time_s)
                det_rows["blob"].append(i)
                det_rows["box_xyxy_px"].append(b.boxes_xyxy[i].tolist())
                det_rows["centroid_px"].append(b.centroid_px[i].tolist())
                det_rows["area_m2"].append(float(b.area_m2[i]))
                det_rows["length_m"].append(float(b.length_m[i]))
                det_rows["width_m"].append(float(b.width_m[i]))
                det_rows["touches_edge"].append(bool(b.touches_edge[i]))
            summary["blobs"] += len(b)
            if ov is not None:
                ov.add(d)
            flush()
        flush(force=True)
        stopped = stream.stopped_early_at_s
        summary["stopped_early_at_s"] = stopped
        meta = {b"truebox.stopped_early_at_s": str(stopped).encode(), b"truebox.video": str(spec.drone.video).encode()}
        for w in writers:
            w.add_key_value_metadata(meta)
            w.close()
        writers.clear()
        if ov is not None:
            ov.close()
            ov = None
        for k in temps:
            if k == OVERLAY_FILE and not temps[k].exists():
                continue
            os.replace(temps[k], targets[k])
        summary["paths"] = {k: str(v) for k, v in targets.items()}
        return summary
    except BaseException:
        # Nothing half-written may stay behind: close what is open, drop the temporaries.
        for w in writers:
            with contextlib.suppress(Exception):
                w.close()
        if ov is not None:
            with contextlib.suppress(Exception):
                ov.container.close()
        for p in temps.values():
            p.unlink(missing_ok=True)
        raise
