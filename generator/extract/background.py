"""BackgroundModel: the empty road on the plate grid, and illumination normalisation.

The background is either the given plate (parked vehicles stay in it) or the
per-pixel temporal median of registered frames sampled across the capture, which
needs no clean frame: a vehicle covers any one road pixel in fewer than half of
the samples. :func:`local_gain` estimates the slowly varying illumination ratio
between a frame and the background (sun, moving cloud shadow) with a median filter
wider than any vehicle, so vehicles do not bias it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from truebox.generator.extract.channels import channel_max
from truebox.generator.extract.stabilize import valid_mask_for, warp_to_plate
from truebox.generator.extract.types import Frame, Registration

__all__ = ["BackgroundModel", "local_gain", "gain_code", "ratio_code", "GAIN_CODE_SCALE", "neutral_fill", "neutral_median", "nearest_fill"]


@dataclass(frozen=True)
class BackgroundModel:
    """The background of a capture on the plate grid.

    Attributes:
        image: ``(Hp, Wp, 3)`` uint8 BGR background.
        valid: ``(Hp, Wp)`` bool, pixels with a known background value.
        source: ``"plate"`` or ``"median"``.
        n_samples: frames the median was taken over (0 for a plate).
    """

    image: np.ndarray
    valid: np.ndarray
    source: str = "plate"
    n_samples: int = 0

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the plate grid, pixels."""
        return (int(self.image.shape[1]), int(self.image.shape[0]))

    @classmethod
    def from_plate(cls, plate_bgr: np.ndarray) -> "BackgroundModel":
        """Use a background plate as is (``(Hp, Wp, 3)`` uint8 BGR, or grey, expanded to BGR)."""
        img = np.asarray(plate_bgr)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
            raise ValueError(f"plate: expected a uint8 (H, W, 3) BGR image, got {img.dtype} {img.shape}")
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        return cls(image=np.ascontiguousarray(img), valid=np.ones(img.shape[:2], bool), source="plate")

    @classmethod
    def from_median(
        cls,
        frames_and_registrations_sample: Iterable[tuple[Frame, Registration]],
        plate_size: tuple[int, int] | None = None,
        min_samples: int = 5,
        max_samples: int = 41,
    ) -> "BackgroundModel":
        """Per-pixel temporal median of registered frames, on the plate grid.

        Args:
            frames_and_registrations_sample: ``(Frame, Registration)`` pairs sampled over
                the capture (spread in time, so that stopped vehicles are covered by
                fewer than half the samples). Unregistered pairs are skipped.
            plate_size: ``(width, height)`` of the plate grid (default: the first frame's).
            min_samples: fewer registered frames than this is an error.
            max_samples: at most this many are kept (memory: samples x plate size x 3 bytes).

        Raises:
            ValueError: fewer than ``min_samples`` registered frames.
        """
        stack: list[np.ndarray] = []
        masks: list[np.ndarray] = []
        for frame, reg in frames_and_registrations_sample:
            if not reg.ok:
                continue
            img = np.asarray(frame.image)
            if img.ndim == 2:
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            if plate_size is None:
                plate_size = (img.shape[1], img.shape[0])
            stack.append(warp_to_plate(img, reg, plate_size))
            masks.append(valid_mask_for(reg, (img.shape[1], img.shape[0]), plate_size))
            if len(stack) >= max_samples:
                break
        if len(stack) < min_samples:
            raise ValueError(f"background median: only {len(stack)} registered frames in the sample, need at least {min_samples}")
        w, h = plate_size
        image = np.zeros((h, w, 3), np.uint8)
        valid = np.zeros((h, w), bool)
        # Row strips keep the sort's working memory small. Unknown samples sort last
        # (255), so the lower median of the k known values is at index (k - 1) // 2.
        step = max(1, (1 << 22) // max(1, w * len(stack)))
        for v0 in range(0, h, step):
            v1 = min(h, v0 + step)
            block = np.stack([s[v0:v1] for s in stack])  # (n, rows, w, 3)
            known = np.stack([m[v0:v1] for m in masks])  # (n, rows, w)
            block[~known] = 255
            block.sort(axis=0)
            k = known.sum(axis=0)
            idx = np.clip((k - 1) // 2, 0, None)
            med = np.take_along_axis(block, idx[None, :, :, None].repeat(3, axis=3), axis=0)[0]
            med[k == 0] = 0
            image[v0:v1] = med
            valid[v0:v1] = k > 0
        return cls(image=image, valid=valid, source="median", n_samples=len(stack))


GAIN_CODE_SCALE = 64.0
""":func:`gain_code` stores ``128 + GAIN_CODE_SCALE * ln(gain)`` (1.6 % a step, gains 0.14 to 7.3)."""

_LOG_PLUS_8 = np.log(np.arange(256, dtype=np.float64) + 8.0).astype(np.float32)


def local_gain(
    frame: np.ndarray, background: np.ndarray, valid: np.ndarray, window_px: int, fine_window_px: int | None = None
) -> np.ndarray:
    """Per-pixel, per-channel illumination ratio frame / background.

    The log ratio is median filtered over a square of ``window_px`` (choose it wider
    than twice any vehicle: a vehicle then covers less than half of every window and
    does not move the median), which keeps the sharp edge of a cloud shadow. With
    ``fine_window_px``, a second, finer median follows smaller shadow structure:
    pixels that disagree with the coarse gain (vehicles) are replaced by it first,
    so they cannot bias the finer window.

    Args:
        frame: ``(h, w, 3)`` float32 or uint8 frame on the plate grid (any scale).
        background: ``(h, w, 3)`` same grid.
        valid: ``(h, w)`` bool, pixels to trust; the others take their nearest trusted value.
        window_px: median window side, pixels of this grid.
        fine_window_px: optional second, smaller window.

    Returns:
        ``(h, w, 3)`` float32 gain, so that ``frame / gain`` matches the background's lighting.
    """
    code = gain_code(frame, background, valid, window_px, fine_window_px)
    return np.exp((code.astype(np.float32) - 128.0) / GAIN_CODE_SCALE)


def gain_code(
    frame: np.ndarray,
    background: np.ndarray,
    valid: np.ndarray,
    window_px: int,
    fine_window_px: int | None = None,
) -> np.ndarray:
    """The median-filtered log illumination ratio of :func:`local_gain`, coded as uint8.

    Args:
        frame, background, valid, window_px, fine_window_px: as for :func:`local_gain`;
            with both images uint8 the log ratio comes from a table.

    Returns:
        ``(h, w, 3)`` uint8 ``128 + 64 ln(gain)``, clipped to 0..255.
    """
    code = ratio_code(frame, background)
    nearest_fill(code, valid)
    med = _median(code, window_px)
    if fine_window_px:
        off = channel_max(cv2.absdiff(code, med)) > 10  # > ~15 % off the coarse gain
        off = cv2.dilate(off.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & valid
        code[off] = med[off]
        med = _median(code, fine_window_px)
    return med


def ratio_code(frame: np.ndarray, background: np.ndarray) -> np.ndarray:
    """``(h, w, 3)`` uint8 ``128 + 64 ln((frame + 8) / (background + 8))`` per pixel, unfiltered.

    Both ``(h, w, 3)``, uint8 (the log comes from a table) or float.
    """
    frame, background = np.asarray(frame), np.asarray(background)
    if frame.shape != background.shape or frame.ndim != 3:
        raise ValueError(f"frame and background: expected equal (h, w, 3) shapes, got {frame.shape} and {background.shape}")
    if frame.dtype == np.uint8 and background.dtype == np.uint8:
        lr = cv2.subtract(cv2.LUT(frame, _LOG_PLUS_8), cv2.LUT(background, _LOG_PLUS_8))
    else:
        lr = np.log((np.asarray(frame, np.float32) + 8.0) / (np.asarray(background, np.float32) + 8.0))
    return np.clip(128.0 + GAIN_CODE_SCALE * lr, 0, 255).astype(np.uint8)


def neutral_fill(code: np.ndarray, valid: np.ndarray) -> None:
    """Set the unknown pixels of a uint8 image to 0 and 255 on a checkerboard, in place.

    A median over any window then stays the median of the known pixels in it (the
    unknown ones add as many values above as below), so borders do not pull it.
    """
    bad = ~valid
    if bad.any():
        yy, xx = np.nonzero(bad)
        code[yy, xx] = np.where((yy + xx) % 2 == 0, 0, 255).astype(np.uint8)[:, None] if code.ndim == 3 else np.where((yy + xx) % 2 == 0, 0, 255)


def neutral_median(code: np.ndarray, valid: np.ndarray, window_px: int) -> np.ndarray:
    """Median of the known pixels of a uint8 image over a square of ``window_px`` (odd, >= 3), same shape.

    The unknown pixels are made neutral first (:func:`neutral_fill`). Within half a
    window of the image's edge the square is moved inside the image instead of
    crossing it (``cv2.medianBlur`` would count the edge rows and columns again for
    the part outside, and a truncated square holds half the pixels): the median there
    is that of the nearest square lying wholly inside, so a vehicle at the edge still
    covers no more of its window than it would inside. ``code`` is left as it is.
    """
    k = int(window_px)
    h, w = code.shape[:2]
    if k < 3 or k % 2 == 0 or k > min(h, w):
        raise ValueError(f"window_px: expected an odd integer from 3 to {min(h, w)} (the image's smaller side), got {window_px!r}")
    p = k // 2
    filled = code.copy()
    neutral_fill(filled, valid)
    med = cv2.medianBlur(filled, k)
    # the edge bands take the median of the square whose centre is p pixels in
    med[:p] = med[p]
    med[h - p :] = med[h - 1 - p]
    med[:, :p] = med[:, p : p + 1]
    med[:, w - p :] = med[:, w - 1 - p : w - p]
    return med


def nearest_fill(img: np.ndarray, valid: np.ndarray) -> None:
    """Give every unknown pixel the value of its nearest known pixel, in place.

    Near the edge of a frame's coverage a window median then follows the trend at
    the edge (vignetting, a shadow reaching the border) instead of the interior's.
    """
    bad = ~valid
    if not bad.any() or not valid.any():
        return
    _, lab = cv2.distanceTransformWithLabels(bad.astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    known = np.flatnonzero(valid.ravel())  # DIST_LABEL_PIXEL numbers the known pixels in raster order
    src = known[lab[bad] - 1]
    flat = img.reshape(-1, *img.shape[2:])
    flat[np.flatnonzero(bad.ravel())] = flat[src]


def _median(code: np.ndarray, window_px: int) -> np.ndarray:
    k = max(3, int(window_px) | 1)
    k = min(k, 255, (min(code.shape[:2]) // 2) * 2 - 1) if min(code.shape[:2]) > 3 else 1
    return cv2.medianBlur(code, k) if k >= 3 else code
