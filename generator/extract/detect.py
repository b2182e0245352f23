"""MotionDetector: stabilised frame - background -> vehicle blobs in plate pixels.

Per frame, on a downscaled copy of the plate grid (about ``work_px_per_m`` pixels
per metre; from step 3 on only in padded tiles around the seeded components):

1. the frame's illumination is normalised to the background's (:func:`gain_code`, the
   coded :func:`local_gain`);
2. the colour difference (largest channel, two-way 3x3 range distance so that
   resampling blur at paint edges does not count) is thresholded with hysteresis
   at multiples of the local noise level (a median over a window wider than any
   vehicle, so textured ground gets a higher threshold than asphalt; at the plate's
   edge the window is moved inside it, not cut, so a vehicle coming in there does not
   fill most of it);
3. small closing and hole filling join a vehicle's parts; an opening with a disc a
   little narrower than the narrowest vehicle removes pedestrians, bicycles, thin
   shadows, swaying foliage edges, paint glints and compression noise, and parts of
   a blob are restored only near what survived; a blob holding two vehicle-sized
   cores of strong difference (side by side, nose to tail) is cut between them,
   unless the cut line runs over strong difference (through one vehicle) or along
   an edge between brighter and darker than the ground (a vehicle against its own
   shadow);
4. connected components are measured in metres through the ground map and kept
   when they could be a vehicle (area, length, width, fill of their oriented box)
   and when the ground does not explain them: a smooth re-fit of the illumination
   around the blob (a gain ramp, a cloud's soft edge), a dimmed copy of the ground's
   texture (a cast shadow on textured ground) or, at the edge of the view and for
   pieces cut off a larger blob or lying just beside one, even grey dimming (the
   shadow of a vehicle still outside, a shadow cut off or parted from its vehicle)
   leave no vehicle-sized part; a blob that had a body in the last frame in nearly
   the same box (IoU at least 0.7, as for reusing a verdict) keeps it when tested
   again (a standing car whose mask wavers over the markings it covers);
5. a blob whose outline has edges in the background but not in the frame is a
   ghost: the plate shows an object that has left. Ghosts are never reported, and
   one seen in ``ghost_frames`` consecutive frames is written into this detector's
   copy of the background.

Given a :class:`WorkSource` (a frame that warps itself onto the work grid on
request, as the front half hands it over), frames between lighting estimates take
the tile path: a coarse difference at half the work resolution finds candidates
(the smaller of the two one-way range distances, above half the growing
threshold: a thin line blurred differently in frame and plate leaves one, a body
both), boxes around them and around last frame's seeded components, blobs and
ghosts are warped and differenced, and steps 3 to 5 run as before on a difference
that is 0 elsewhere. Every seeded component must lie, with what steps 3 to 5 read
around it, inside one box (one reaching past gets a box of its own and the frame
is segmented again); the lighting's shift is taken from the coarse image only when
its samples leave a clear margin from rounding the other way (else the whole frame
is warped and its own samples decide); a frame whose boxes would cover too much of
the grid is warped whole. What remains different is a part warped on its own
(a grey level now and then, where OpenCV rounds a coordinate the other way): on
the bench's 15 captures and 15 pinned 720p captures every blob came out as on the
whole grid.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import cv2
import numpy as np

from truebox.generator.extract.background import _LOG_PLUS_8, GAIN_CODE_SCALE, BackgroundModel, gain_code, neutral_fill, neutral_median, ratio_code
from truebox.generator.extract.channels import channel_max, channel_mean
from truebox.generator.extract.types import Blobs, Frame
from truebox.generator.groundmap import GroundMap
from truebox.generator.spec import VehicleClass

__all__ = ["MotionDetector", "WorkSource"]

# gain code (see gain_code) -> 1 / gain
_INV_GAIN = np.exp(-(np.arange(256, dtype=np.float64) - 128.0) / GAIN_CODE_SCALE).astype(np.float32)


class WorkSource(Protocol):
    """A registered frame that resamples itself onto a detector's work grid on request.

    ``full()`` gives ``(image (h, w, 3) uint8, coverage (h, w) bool)`` of the whole
    grid, ``valid()`` the coverage alone, ``warp((x0, y0, x1, y1))`` the image of one
    rectangle (x1, y1 exclusive) and ``coarse()`` the image at half the resolution
    (``(ceil(h / 2), ceil(w / 2), 3)``, pixel ``i`` over work pixels ``2i, 2i + 1``).
    """

    def full(self) -> tuple[np.ndarray, np.ndarray]: ...

    def valid(self) -> np.ndarray: ...

    def warp(self, box: tuple[int, int, int, int]) -> np.ndarray: ...

    def coarse(self) -> np.ndarray: ...


def _disc(diameter_px: float) -> np.ndarray:
    d = max(1, int(round(diameter_px)))
    if d <= 2:
        return np.ones((d, d), np.uint8)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """uint8 0/1 mask with every hole (background not connected to the border) filled."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask
    flood = pad.copy()
    ff = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(flood, ff, (0, 0), 2)
    return ((flood[1:-1, 1:-1] != 2)).astype(np.uint8)


def _two_way(fn: np.ndarray, bg: np.ndarray, bg_min: np.ndarray, bg_max: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(h, w)`` uint8 two-way 3x3 range distance of a normalised frame from the background, 0 where not ``valid``.

    The frame against the background's 3x3 range and the background against the
    frame's, the larger per pixel, the largest channel.
    """
    k3 = np.ones((3, 3), np.uint8)
    over = cv2.max(cv2.subtract(fn, bg_max), cv2.subtract(bg_min, fn))
    over = cv2.max(over, cv2.max(cv2.subtract(bg, cv2.dilate(fn, k3)), cv2.subtract(cv2.erode(fn, k3), bg)))
    c0, c1, c2 = cv2.split(over)
    return cv2.bitwise_and(cv2.max(cv2.max(c0, c1), c2), valid.view(np.uint8) * np.uint8(255))


def _rect_size(mask: np.ndarray) -> tuple[float, float]:
    """Side lengths of the smallest rotated rectangle around the pixel centres of a connected bool mask.

    From the outline's pixels only: the rectangle depends on the convex hull alone,
    whose corners are outline pixels, and OpenCV sorts the points before taking the
    hull, so it is the rectangle of all the pixels, a third of the points or fewer.
    """
    cs, _ = cv2.findContours(mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    (_, _), (rw, rh), _ = cv2.minAreaRect(np.concatenate(cs).reshape(-1, 2).astype(np.float32))
    return rw, rh


def _rounded_median(d: np.ndarray) -> tuple[np.ndarray, float]:
    """Per row of ``(c, n)`` small integers: ``round(median)`` (as ``np.round(np.median)``) and the smallest margin.

    The margin is how far, over the rows, the share of values at or below the
    rounded median and the share below it stay from a half (0 when the median sits
    between two values); with no values the median is 0 and the margin 0.5.
    """
    c, n = d.shape
    out = np.zeros(c, np.int16)
    if n == 0:
        return out, 0.5
    margin = 0.5
    for i in range(c):
        lo = int(d[i].min())
        cum = np.cumsum(np.bincount(d[i] - lo))
        a = int(np.searchsorted(cum, (n - 1) // 2, side="right"))  # the values at ranks (n - 1) // 2 and n // 2
        b = int(np.searchsorted(cum, n // 2, side="right"))
        m = int(np.round((a + b + 2 * lo) / 2.0)) - lo if a != b else a  # rounded on the values (half to even)
        out[i] = m + lo
        upto = cum[m] / n if m < cum.size else 1.0
        below = cum[m - 1] / n if m >= 1 else 0.0
        margin = min(margin, 0.5 - below, upto - 0.5)
    return out, margin


def _pad_to(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Edge-extend (or crop) the first two axes of ``img`` to ``(h, w)``."""
    img = img[:h, :w]
    if img.shape[:2] != (h, w):
        img = cv2.copyMakeBorder(img, 0, h - img.shape[0], 0, w - img.shape[1], cv2.BORDER_REPLICATE)
    return img


def _halve(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The mean of each 2x2 block of a work-grid image (edge-extended), on a grid of ``size`` ``(w, h)``."""
    w, h = size
    return cv2.resize(_pad_to(img, 2 * h, 2 * w), (w, h), interpolation=cv2.INTER_AREA)


def _merge_boxes(boxes: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    """Union of overlapping ``(x0, y0, x1, y1)`` boxes (x1, y1 exclusive), until none overlap."""
    out = list(boxes)
    merged = True
    while merged:
        merged = False
        res: list[tuple[int, int, int, int]] = []
        for b in out:
            for j, r in enumerate(res):
                if b[0] < r[2] and r[0] < b[2] and b[1] < r[3] and r[1] < b[3]:
                    res[j] = (min(b[0], r[0]), min(b[1], r[1]), max(b[2], r[2]), max(b[3], r[3]))
                    merged = True
                    break
            else:
                res.append(b)
        out = res
    return out


class MotionDetector:
    """Moving-vehicle blobs by background subtraction.

    Args:
        background: the capture's background.
        ground_map: plate px <-> ground m.
        classes: the spec's vehicle classes; the smallest sets the size filters.
        roi: ``(x, y, w, h)`` plate pixels; nothing outside is detected.
        work_px_per_m: resolution of the difference image (the plate is downscaled
            to about this; never upscaled).
        k_sigma: seed threshold, in robust noise standard deviations.
        low_ratio: growing threshold as a fraction of the seed threshold.
        min_diff: floor of the seed threshold, grey levels.
        gain_window_m: median window of the illumination normalisation, metres.
        fine_gain_window_m: its second, finer window (vehicles masked out first).
        gain_px_per_m: resolution of the grid the gain and the noise level are estimated
            on (the work grid reduced by the nearest integer factor).
        light_every: the gain and the noise level are estimated afresh every this many
            frames (consecutive indices; 1: every frame); in between, the last gain is
            shifted by the frame's median log ratio (exposure) and the thresholds kept.
        blur_m: Gaussian sigma applied to the background (a single image whose noise
            would otherwise be in every difference), metres.
        blur_frame: blur the frames the same way (keeps compression and sensor noise out;
            blobs grow by about the blur).
        core_fraction: the opening disc's diameter as a fraction of the narrowest
            vehicle width.
        min_fill: smallest blob area / area of its oriented bounding rectangle.
        size_fraction: blobs must reach this fraction of the smallest vehicle's
            length, width and area (halved for blobs cut by the frame edge).
        ghost_ratio: a blob is a ghost when the mean edge strength along its
            outline in the frame is below this fraction of that in the background.
        ghost_frames: consecutive ghost sightings before the ghost is absorbed.
        min_aspect: smallest length / width of a blob not cut by the frame edge (1: off;
            1.2 removed square groups of people on a replay but cost recall on rendered turns).
        require_core: a blob not cut by the frame edge must hold a vehicle-sized core
            of strong difference (above the seed threshold after a 0.4 m opening).
        ground_ncc: a blob pixel follows the ground (cast shadow, cloud edge, vignetting
            the gain did not follow) when the fine texture of the frame around it
            correlates at least this much with the background's (local NCC over about
            1 m) and its colour ratio is grey; a blob whose pixels that do not follow the
            ground hold no vehicle-sized part is not reported (None: no test).
        ground_chroma: largest spread of the per-channel log ratio frame / background
            of a ground-following pixel (a shadow dims all channels alike).
        tile_path: with a :class:`WorkSource` (see :meth:`detect`), difference only
            boxes around the candidates of a coarse difference and last frame's blobs on
            frames between lighting estimates.
        max_tile_fraction: the tile path is left for the whole grid when its boxes would
            cover more than this share of it (and for the next frame when this frame's
            foreground tiles did).
        shift_margin: the tile path measures the lighting's shift on its coarse image and
            warps the whole frame when the share of samples at or below their median (or
            below it) is within this of a half: the whole frame's samples might round
            the other way. On 7 captures the rounded medians differed only where the
            coarse share was within 0.032 of a half, though the two shares differed by up
            to 0.079 in that direction: a heuristic, not a bound (0.1 sent three frames
            in four of 4K mcity to the whole-grid path).
        cut_max_strong: a blob is not cut between two cores where this fraction or
            more of the cut line lies on strong difference (above the seed threshold,
            or on flat ground between brighter and darker than it within a pixel):
            the gap between two vehicles is weak blur nearly all along; a line through
            one vehicle's weak windows still crosses its body at the sides (0.2 kept
            every cut between vehicles on 15 captures; 0.3 still cut white cars apart).
        beside_m: a blob within this gap of another vehicle-sized blob lies beside it
            (a cast shadow parted from its vehicle by weak difference) and is given the
            ground test of a piece cut off a larger blob: even grey dimming is ground
            (0: off).
    """

    def __init__(
        self,
        background: BackgroundModel,
        ground_map: GroundMap,
        classes: Mapping[str, VehicleClass],
        *,
        roi: tuple[int, int, int, int] | None = None,
        work_px_per_m: float = 8.0,
        k_sigma: float = 6.0,
        low_ratio: float = 0.8,
        min_diff: float = 14.0,
        gain_window_m: float = 9.0,
        fine_gain_window_m: float = 4.0,
        gain_px_per_m: float = 2.0,
        light_every: int = 3,
        blur_m: float = 0.12,
        blur_frame: bool = True,
        core_fraction: float = 0.55,
        min_fill: float = 0.5,
        size_fraction: float = 0.6,
        ghost_ratio: float = 0.6,
        ghost_frames: int = 3,
        min_aspect: float = 1.0,
        require_core: bool = True,
        ground_ncc: float | None = 0.5,
        ground_chroma: float = 0.12,
        cut_max_strong: float = 0.2,
        beside_m: float = 0.5,
        tile_path: bool = True,
        max_tile_fraction: float = 0.35,
        shift_margin: float = 0.06,
    ):
        if not classes:
            raise ValueError("classes: expected at least one vehicle class")
        self.background = background
        self.ground_map = ground_map
        self.roi = roi
        wp, hp = background.size
        self.plate_size = (wp, hp)
        centre = np.array([[wp / 2.0, hp / 2.0]])
        mpp = float(ground_map.metres_per_pixel(centre)[0])
        if not np.isfinite(mpp) or mpp <= 0:
            raise ValueError(f"ground map: metres per pixel at the plate centre is {mpp}; check ground.control_points")
        self.plate_m_per_px = mpp
        # The ground scale over the plate on a 64-cell grid, interpolated per blob
        # (smooth for any homography; one ground-map call per blob cost more than the blob).
        self._mpp_step = (wp / 64.0, hp / 64.0)
        gu, gv = np.meshgrid(np.arange(65) * self._mpp_step[0], np.arange(65) * self._mpp_step[1])
        grid = ground_map.metres_per_pixel(np.stack([gu.ravel(), gv.ravel()], 1)).reshape(65, 65)
        self._mpp_grid = grid if np.isfinite(grid).all() else None  # None: ask the ground map per blob
        self.scale = min(1.0, work_px_per_m * mpp)
        self.work_size = (max(8, int(round(wp * self.scale))), max(8, int(round(hp * self.scale))))
        self._sx = self.work_size[0] / wp
        self._sy = self.work_size[1] / hp
        work_px_per_m = self.scale / mpp
        self._work_m_per_px = 1.0 / work_px_per_m
        self.min_length_m = min(c.min_length_m for c in classes.values())
        self.min_width_m = min(c.min_width_m for c in classes.values())
        self.max_length_m = max(c.max_length_m for c in classes.values())
        self.k_sigma = float(k_sigma)
        self.low_ratio = float(low_ratio)
        self.min_diff = float(min_diff)
        self.min_fill = float(min_fill)
        self.size_fraction = float(size_fraction)
        self.ghost_ratio = float(ghost_ratio)
        self.ghost_frames = int(ghost_frames)
        if int(light_every) < 1:
            raise ValueError(f"light_every: expected an integer >= 1, got {light_every!r}")
        self.light_every = int(light_every)
        self.min_aspect = float(min_aspect)
        self.require_core = bool(require_core)
        self.ground_ncc = None if ground_ncc is None else float(ground_ncc)
        self.ground_chroma = float(ground_chroma)
        self.cut_max_strong = float(cut_max_strong)
        self._cores = np.zeros((self.work_size[1], self.work_size[0]), bool)
        self._low = np.zeros((self.work_size[1], self.work_size[0]), np.uint8)
        self._fn = np.zeros((self.work_size[1], self.work_size[0], 3), np.uint8)  # the last frame under the background's lighting
        self._close = _disc(0.2 * work_px_per_m)
        self._core = _disc(core_fraction * self.min_width_m * work_px_per_m)
        self._core_r = int(np.ceil(core_fraction * self.min_width_m * work_px_per_m / 2.0)) + 1
        self._restore = _disc(2 * self._core_r + 1)
        self._strong_open = _disc(0.4 * work_px_per_m)
        self._ncc_win = max(3, int(round(1.0 * work_px_per_m)) | 1)
        self._ring_px = max(4, int(round(1.5 * work_px_per_m)))
        self._beside_px = int(round(beside_m * work_px_per_m)) if beside_m > 0 else 0
        # margin of a foreground tile: wider than the restoring dilation and the ghost test's ring
        self._tile_pad = max(self._restore.shape[0], 16) + 2
        # what the steps after the difference read around a seeded component (its
        # morphology reads the component only): the ground test's ring, the ghost test's
        # ring, the restoring dilation of an absorbed ghost, the beside test's gap
        self._read_margin = max(self._ring_px, 8, self._restore.shape[0], self._beside_px) + 2
        # the margin of a candidate box of the tile path around its coarse pixels (the read
        # margin, a coarse pixel, and the 4 px cells the components are boxed on), and
        # around last frame's boxes (and 1 m of travel)
        self._source_margin = self._read_margin + 2 + 8
        self._travel_px = int(np.ceil(work_px_per_m))
        self.tile_path = bool(tile_path)
        if not 0.0 <= float(max_tile_fraction) <= 1.0:
            raise ValueError(f"max_tile_fraction: expected a fraction in [0, 1], got {max_tile_fraction!r}")
        self.max_tile_fraction = float(max_tile_fraction)
        self._busy = False
        self._seeded_boxes: list[tuple[int, int, int, int]] = []  # last frame's seeded components, with the read margin
        self._miss = (0, 0, 0, 0)  # the box (with margin) of the last seeded component found outside the tile path's boxes
        self._coarse_bg: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._coarse_thr: tuple | None = None
        self._coarse_inv: tuple | None = None
        self._shifted: tuple | None = None  # (gain code, shift, 1 / gain on the work grid) last made
        self._lattice: tuple | None = None  # the background's and the gain's values at the shift's samples
        if not 0.0 <= float(shift_margin) < 0.5:
            raise ValueError(f"shift_margin: expected a share in [0, 0.5), got {shift_margin!r}")
        self.shift_margin = float(shift_margin)
        # Gain and noise level live on the work grid reduced by an integer factor, to
        # about 2 px/m (edge-extended to a multiple of it: exact block means, and the
        # way back is the same interpolation everywhere).
        self._gk = max(1, int(round(work_px_per_m / float(gain_px_per_m))))
        self._gain_scale = 1.0 / self._gk
        ww, wh = self.work_size
        self._gpad = ((-wh) % self._gk, (-ww) % self._gk)  # rows, columns added at the bottom / right
        self._gsize = ((ww + self._gpad[1]) // self._gk, (wh + self._gpad[0]) // self._gk)
        self._gain_window = int(round(gain_window_m * work_px_per_m * self._gain_scale))
        # The plate's own sensor noise would be in every difference: smooth it away.
        self.blur_px = max(1e-3, blur_m * work_px_per_m)
        self.blur_frame = blur_frame
        self._blur_kernel = cv2.getGaussianKernel(5, self.blur_px).astype(np.float32)
        self._bg = cv2.GaussianBlur(
            cv2.resize(background.image, self.work_size, interpolation=cv2.INTER_AREA).astype(np.float32), (5, 5), self.blur_px
        )
        self._fine_window = int(round(fine_gain_window_m * work_px_per_m * self._gain_scale))
        self._update_range()
        valid = background.valid.astype(np.uint8)
        if roi is not None:
            x, y, w, h = roi
            r = np.zeros_like(valid)
            r[max(0, y) : y + h, max(0, x) : x + w] = 1
            valid &= r
        self._static_valid = cv2.resize(valid, self.work_size, interpolation=cv2.INTER_NEAREST).astype(bool)
        self._ghost_hist: list[tuple[np.ndarray, int]] = []  # (work mask, consecutive count)
        # Blobs of the last frame that passed the (costly) ground and ghost tests, as
        # (work box x0, y0, x1, y1, age): a blob in nearly the same box is the same
        # object one frame on and keeps the verdict, re-tested every few frames.
        self._passed: list[tuple[int, int, int, int, int]] = []
        # Blobs that failed the ground test, as (x0, y0, x1, y1, age, area) of the frame
        # they were tested in: a blob that stays in almost that box with almost that
        # area (a shadow that stays, not a vehicle coming out of it or driving on)
        # keeps the verdict for a few frames.
        self._rejected: list[tuple[int, int, int, int, int, int]] = []

    # -- the verb ------------------------------------------------------------

    def detect(self, plate_image: np.ndarray, frame: int | Frame, time_s: float, valid_mask: np.ndarray | None = None) -> Blobs:
        """Blobs of moving vehicles in one stabilised frame.

        Args:
            plate_image: ``(Hp, Wp, 3)`` uint8 BGR, the frame warped onto the plate grid,
                or already on the downscaled grid ``work_size`` (warped there directly,
                which is much cheaper for large plates), or a :class:`WorkSource` that
                warps itself there: then, with ``tile_path``, frames between lighting
                estimates are warped and differenced only around candidates (the same
                blobs; ``valid_mask`` is then the source's own).
            frame: its frame index (or the Frame).
            time_s: its time, seconds.
            valid_mask: ``(Hp, Wp)`` (or work-grid) bool, pixels the frame covers (default all).

        Returns:
            Blobs in plate pixels, metres measured through the ground map.
        """
        index = frame.index if isinstance(frame, Frame) else int(frame)
        if hasattr(plate_image, "warp") and hasattr(plate_image, "full"):
            return self._detect_source(plate_image, index, time_s)
        return self._detect_image(plate_image, index, time_s, valid_mask)

    def _detect_image(self, plate_image: np.ndarray, index: int, time_s: float, valid_mask: np.ndarray | None) -> Blobs:
        """:meth:`detect` on a frame already warped onto the plate or the work grid."""
        img = np.asarray(plate_image)
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        plate_hw = (self.plate_size[1], self.plate_size[0])
        work_hw = (self.work_size[1], self.work_size[0])
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[:2] not in (plate_hw, work_hw):
            raise ValueError(
                f"frame {index}: plate_image has shape {img.shape}, expected ({plate_hw[0]}, {plate_hw[1]}, 3) "
                f"(the plate grid) or ({work_hw[0]}, {work_hw[1]}, 3) (its work_size)"
            )
        f = img if img.shape[:2] == work_hw else cv2.resize(img, self.work_size, interpolation=cv2.INTER_AREA)
        refresh = not (self._light is not None and 0 < index - self._light[0] < self.light_every)
        if self.blur_frame:
            f = cv2.sepFilter2D(f, -1, self._blur_kernel, self._blur_kernel)  # GaussianBlur((5, 5), blur_px), a fifth faster
        valid = self._static_valid.copy()
        if valid_mask is not None:
            vm = np.asarray(valid_mask)
            if vm.shape == work_hw:
                vsmall = vm.astype(bool)
            elif vm.shape == plate_hw:
                vsmall = cv2.resize(vm.astype(np.uint8), self.work_size, interpolation=cv2.INTER_NEAREST).astype(bool)
            else:
                raise ValueError(f"frame {index}: valid_mask has shape {vm.shape}, expected {plate_hw} or {work_hw}")
            valid &= cv2.erode(vsmall.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        self._busy = False
        if not valid.any():
            return Blobs.empty(index, time_s)
        # uint8 from here on: the differences below are saturating subtractions
        # (the negative side is 0, as wanted) at a quarter of float's memory traffic
        # The lighting (gain) and the noise level are re-estimated every few frames;
        # in between the last estimate is reused, moved by the frame's global shift
        # of the log ratio (exposure changes from one frame to the next).
        fn = self._normalise(f, valid, index if refresh else None)
        bg = self._bg8
        # Two-way neighbourhood distance: the frame against the range of the background
        # in a 3x3 neighbourhood and the background against the frame's. Resampling
        # blur and sub-pixel misalignment at sharp edges (lane paint, kerbs) fall
        # inside both ranges; a vehicle falls outside at least one, also where a white
        # car crosses white paint.
        diff = _two_way(fn, bg, self._bg_min, self._bg_max, valid)
        if refresh or self._thresholds is None:
            hi = np.maximum(self.k_sigma * self._noise_map(diff, valid), self.min_diff)
            lo = self.low_ratio * hi
            # diff is integral: diff > t  <=>  diff > floor(t)
            hi8 = np.clip(np.floor(hi), 0, 255).astype(np.uint8)
            lo8 = np.clip(np.floor(lo), 0, 255).astype(np.uint8)
            self._thresholds = (hi8, lo8, lo)
        hi8, lo8, lo = self._thresholds
        self._fn = fn  # the cuts between cores look at the frame itself along a cut line
        self._valid_now = valid
        tiles = self._segment(diff, hi8, lo8)
        self._busy = self._tile_fraction(tiles) > self.max_tile_fraction
        blobs = self._measure(tiles, fn, bg, valid, lo, index, time_s)
        return blobs

    # -- the tile path -------------------------------------------------------

    def _tile_fraction(self, tiles: list[tuple[int, int, np.ndarray, np.ndarray]]) -> float:
        """Share of the work grid in the padded boxes around this frame's seeded components."""
        return sum(t[2].size for t in tiles) / float(self.work_size[0] * self.work_size[1])

    def _detect_source(self, src: "WorkSource", index: int, time_s: float) -> Blobs:
        """:meth:`detect` on a frame that warps parts of itself onto the work grid on request.

        A frame whose lighting is re-estimated (and one after a busy frame) is warped
        whole. Otherwise a coarse difference at half the work resolution (see
        :meth:`_candidate_boxes`) picks boxes, joined by the boxes of last frame's
        seeded components, blobs and ghosts; only those are warped and differenced at
        full work resolution, the rest of the difference is 0. That gives the
        whole-frame blobs as long as every seeded component lies, with the margin the
        later steps read around it, inside one box: one that does not (a vehicle the
        coarse difference saw in part) gets a box of its own and the frame is
        segmented again. The whole frame is warped when the boxes would cover too
        much of the grid or the lighting's shift is too close to call on the coarse image.
        """
        refresh = not (self._light is not None and 0 < index - self._light[0] < self.light_every)
        if refresh or self._thresholds is None or self._busy or not self.tile_path:
            img, vm = src.full()
            return self._detect_image(img, index, time_s, vm)
        coarse = src.coarse()
        ww, wh = self.work_size
        valid = self._static_valid & cv2.erode(src.valid().view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
        if not valid.any():
            return Blobs.empty(index, time_s)
        shift = self._shift_from_coarse(coarse, valid)
        if shift is None:
            img, vm = src.full()
            return self._detect_image(img, index, time_s, vm)
        inv = self._inv_for(shift)
        boxes = self._candidate_boxes(coarse, valid, shift)
        if boxes is None:
            img, vm = src.full()
            return self._detect_image(img, index, time_s, vm)
        hi8, lo8, lo = self._thresholds
        diff = np.zeros((wh, ww), np.uint8)
        fn = np.zeros((wh, ww, 3), np.uint8)
        inner: list[tuple[int, int, int, int]] = []
        self._fn = fn
        self._valid_now = valid
        for _ in range(4):
            inner += self._difference_boxes(src, boxes, inv, valid, diff, fn)
            tiles = self._segment(diff, hi8, lo8, inside=inner)
            if tiles is not None:
                break
            # a seeded component reaches past the boxes (a vehicle partly seen by the coarse
            # difference): difference around it too
            a0, b0, a1, b1 = self._miss
            mg = self._source_margin
            boxes = [(max(0, a0 - mg), max(0, b0 - mg), min(ww, a1 + mg), min(wh, b1 + mg))]
        else:
            img, vm = src.full()
            return self._detect_image(img, index, time_s, vm)
        self._busy = self._tile_fraction(tiles) > self.max_tile_fraction
        return self._measure(tiles, fn, self._bg8, valid, lo, index, time_s)

    def _difference_boxes(
        self, src: "WorkSource", boxes: list[tuple[int, int, int, int]], inv: np.ndarray, valid: np.ndarray, diff: np.ndarray, fn: np.ndarray
    ) -> list[tuple[int, int, int, int]]:
        """Write the difference and the normalised frame of the work grid in ``boxes`` into ``diff`` and ``fn``; the boxes where they are exact."""
        ww, wh = self.work_size
        m = 3  # the blur reads 2 px of the warped frame, the two-way distance 1 px of the blurred one
        inner = []
        for x0, y0, x1, y1 in boxes:
            e0, f0, e1, f1 = max(0, x0 - m), max(0, y0 - m), min(ww, x1 + m), min(wh, y1 + m)
            f = src.warp((e0, f0, e1, f1))
            if self.blur_frame:
                f = cv2.sepFilter2D(f, -1, self._blur_kernel, self._blur_kernel)
            fnt = cv2.multiply(f, inv[f0:f1, e0:e1], dtype=cv2.CV_8U)
            d = _two_way(fnt, self._bg8[f0:f1, e0:e1], self._bg_min[f0:f1, e0:e1], self._bg_max[f0:f1, e0:e1], valid[f0:f1, e0:e1])
            # exact inside, m px in from an edge that is not the grid's
            a0, b0 = (e0 if e0 == 0 else e0 + m), (f0 if f0 == 0 else f0 + m)
            a1, b1 = (e1 if e1 == ww else e1 - m), (f1 if f1 == wh else f1 - m)
            diff[b0:b1, a0:a1] = d[b0 - f0 : b1 - f0, a0 - e0 : a1 - e0]
            fn[b0:b1, a0:a1] = fnt[b0 - f0 : b1 - f0, a0 - e0 : a1 - e0]
            inner.append((a0, b0, a1, b1))
        return inner

    def _shift_from_coarse(self, coarse: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
        """The lighting shift of :meth:`_normalise` measured on the coarse image (None: too close to call).

        The samples are the coarse pixels over the same cell centres (about the mean of
        2 x 2 work pixels instead of one blurred pixel); most of them land in a
        neighbouring code, but their median rounds as the whole frame's does unless the
        share of samples at or below it is within ``shift_margin`` of a half (then the
        whole frame is warped, and its own samples decide).
        """
        k = self._gk
        a = (k // 2) // 2
        m, margin = _rounded_median(self._ratio_shift_samples(coarse[a::k, a::k], valid))
        return None if margin < self.shift_margin else m

    def _candidate_boxes(self, coarse: np.ndarray, valid: np.ndarray, shift: np.ndarray) -> list[tuple[int, int, int, int]] | None:
        """Work-grid boxes ``(x0, y0, x1, y1)`` to difference at full resolution (None: too much of the grid).

        Candidates are coarse pixels whose colour, under the remembered lighting moved
        by ``shift``, lies outside the background's 3x3 range and the background outside
        theirs by more than half the growing threshold (the smaller of the two one-way
        distances), boxed on cells of 4 x 4 coarse pixels with the source margin; last
        frame's seeded components, blobs, failed ground tests and ghosts add theirs.
        """
        ww, wh = self.work_size
        hc, wc = coarse.shape[:2]
        if self._coarse_bg is None or self._coarse_bg[0].shape[:2] != (hc, wc):
            cb = _halve(self._bg8, (wc, hc))
            k3 = np.ones((3, 3), np.uint8)
            self._coarse_bg = (cb, cv2.erode(cb, k3), cv2.dilate(cb, k3))
        _, cmin, cmax = self._coarse_bg
        thr = self._thresholds
        _, code, _ = self._light
        if self._coarse_inv is None or self._coarse_inv[0] is not code:
            self._coarse_inv = (code, cv2.resize(cv2.LUT(code, _INV_GAIN), (wc, hc), interpolation=cv2.INTER_LINEAR))
        inv_c = self._coarse_inv[1]
        if shift.any():  # the shift of a code is a factor on the gain
            inv_c = inv_c * np.exp(-shift.astype(np.float32) / np.float32(GAIN_CODE_SCALE))
        if self._coarse_thr is None or self._coarse_thr[0] is not thr:
            lo_c = cv2.erode(self._thresholds[1], np.ones((2, 2), np.uint8), anchor=(0, 0))
            self._coarse_thr = (thr, np.ascontiguousarray(_pad_to(lo_c, 2 * hc, 2 * wc)[::2, ::2] // 2))
        cf = cv2.multiply(coarse, inv_c, dtype=cv2.CV_8U)
        # Both one-way range distances, the smaller: a thin line blurred differently in the
        # frame and the background leaves one of them, a body wider than a coarse pixel both.
        k3 = np.ones((3, 3), np.uint8)
        cb = self._coarse_bg[0]
        c0, c1, c2 = cv2.split(
            cv2.min(
                cv2.max(cv2.subtract(cf, cmax), cv2.subtract(cmin, cf)),
                cv2.max(cv2.subtract(cb, cv2.dilate(cf, k3)), cv2.subtract(cv2.erode(cf, k3), cb)),
            )
        )
        over = cv2.max(cv2.max(c0, c1), c2)
        vc = _pad_to(valid.view(np.uint8), 2 * hc, 2 * wc)[::2, ::2]
        cand = ((over > self._coarse_thr[1]) & (vc > 0)).view(np.uint8)
        mg = self._source_margin
        boxes = []
        if cand.any():
            # boxed on cells of 4 x 4 coarse pixels (a cell is set when any of its pixels is)
            r = 4
            gw, gh = -(-wc // r), -(-hc // r)
            padded = cv2.copyMakeBorder(cand, 0, gh * r - hc, 0, gw * r - wc, cv2.BORDER_CONSTANT, value=0)
            cells = cv2.resize(cv2.dilate(padded, np.ones((r, r), np.uint8), anchor=(0, 0)), (gw, gh), interpolation=cv2.INTER_NEAREST)
            _, _, stats, _ = cv2.connectedComponentsWithStats(cells, connectivity=8)
            s = 2 * r
            for x, y, w, h in stats[1:, :4].tolist():
                boxes.append((s * x - mg, s * y - mg, s * (x + w) + mg, s * (y + h) + mg))
        # where blobs, shadows and ghosts were last frame, whatever the coarse difference says now
        mt = mg + self._travel_px
        for x0, y0, x1, y1, *_ in self._passed + self._rejected:
            boxes.append((x0 - mt, y0 - mt, x1 + mt, y1 + mt))
        t = self._travel_px + 2
        for x0, y0, x1, y1 in self._seeded_boxes:
            boxes.append((x0 - t, y0 - t, x1 + t, y1 + t))
        for g, _ in self._ghost_hist:
            ys, xs = np.nonzero(g)
            if xs.size:
                boxes.append((int(xs.min()) - mt, int(ys.min()) - mt, int(xs.max()) + 1 + mt, int(ys.max()) + 1 + mt))
        boxes = [(max(0, a), max(0, b), min(ww, c), min(wh, d)) for a, b, c, d in boxes]
        boxes = _merge_boxes([b for b in boxes if b[2] > b[0] and b[3] > b[1]])
        if sum((c - a) * (d - b) for a, b, c, d in boxes) > self.max_tile_fraction * ww * wh:
            return None
        return boxes

    # -- steps ---------------------------------------------------------------

    def _to_gain_grid(self, img: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
        """A work-grid image on the gain grid: edge-extended to a multiple of the factor, then block means."""
        if any(self._gpad):
            img = cv2.copyMakeBorder(img, 0, self._gpad[0], 0, self._gpad[1], cv2.BORDER_REPLICATE)
        return cv2.resize(img, self._gsize, interpolation=interpolation)

    def _from_gain_grid(self, img: np.ndarray) -> np.ndarray:
        """A gain-grid image interpolated back onto the work grid (the inverse of :meth:`_to_gain_grid`'s grid)."""
        ww, wh = self.work_size
        up = cv2.resize(img, (ww + self._gpad[1], wh + self._gpad[0]), interpolation=cv2.INTER_LINEAR)
        return up[:wh, :ww] if any(self._gpad) else up

    def _normalise(self, f: np.ndarray, valid: np.ndarray, refresh_index: int | None) -> np.ndarray:
        """``(h, w, 3)`` uint8 frame of the work grid -> the same under the background's lighting.

        With ``refresh_index`` the gain is estimated afresh (and remembered as that
        frame's); without, the remembered gain is shifted by the median difference
        of this frame's log ratio from it, per channel.
        """
        if refresh_index is not None or self._light is None:
            if self._bg_gain is None:
                self._bg_gain = self._to_gain_grid(self._bg8)
            vs = self._to_gain_grid(valid.view(np.uint8), cv2.INTER_NEAREST).view(bool)
            code = gain_code(self._to_gain_grid(f), self._bg_gain, vs, self._gain_window, self._fine_window)
            inv = self._from_gain_grid(cv2.LUT(code, _INV_GAIN))
            self._light = (int(refresh_index or 0), code, inv)
        else:
            # the frame's log ratio at the centres of every other gain-grid cell, against the remembered gain
            k = self._gk
            d = self._ratio_shift_samples(f[k // 2 :: 2 * k, k // 2 :: 2 * k], valid)
            shift = _rounded_median(d)[0]
            inv = self._inv_for(shift)
        return cv2.multiply(f, inv, dtype=cv2.CV_8U)

    def _ratio_shift_samples(self, fs: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """``(3, n)`` int16: the frame's ratio code at the centres of every other gain cell minus the remembered code.

        ``fs`` holds the frame's values there (``(rows, cols, 3)`` uint8, one per cell
        centre); the code is :func:`ratio_code`'s, from the same tables.
        """
        _, code, _ = self._light
        if self._lattice is None or self._lattice[0] is not code or self._lattice[1] is not self._bg8 or self._lattice[2] != fs.shape:
            k = self._gk
            bs, vs = self._bg8[k // 2 :: 2 * k, k // 2 :: 2 * k], valid[k // 2 :: 2 * k, k // 2 :: 2 * k]
            last = code[::2, ::2]
            h = min(fs.shape[0], bs.shape[0], last.shape[0])
            w = min(fs.shape[1], bs.shape[1], last.shape[1])
            self._lattice = (code, self._bg8, fs.shape, h, w, _LOG_PLUS_8[bs[:h, :w]], last[:h, :w].astype(np.int16))
        _, _, _, h, w, lb, last = self._lattice
        k = self._gk
        vs = valid[k // 2 :: 2 * k, k // 2 :: 2 * k][:h, :w]
        lr = _LOG_PLUS_8[fs[:h, :w][vs]] - lb[vs]  # float32, as ratio_code subtracts
        rc = np.clip(np.float32(128.0) + np.float32(GAIN_CODE_SCALE) * lr, 0, 255).astype(np.uint8)
        return np.ascontiguousarray((rc.astype(np.int16) - last[vs]).T)

    def _inv_for(self, shift: np.ndarray) -> np.ndarray:
        """1 / gain on the work grid for the remembered gain code moved by ``shift`` (3 ints)."""
        _, code, inv = self._light
        if self._shifted is not None and self._shifted[0] is code and self._shifted[1] == tuple(shift.tolist()):
            return self._shifted[2]
        if shift.any():
            inv = self._from_gain_grid(cv2.LUT(np.clip(code.astype(np.int16) + shift, 0, 255).astype(np.uint8), _INV_GAIN))
        self._shifted = (code, tuple(shift.tolist()), inv)
        return inv

    def _noise_map(self, diff: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Robust local noise level of the difference (1.4826 x local median), same grid.

        Estimated on the coarse grid over the illumination window, so textured
        ground (grass, gravel) gets a higher threshold than smooth asphalt and a
        vehicle (under half of any window) does not raise its own threshold.
        """
        small = self._to_gain_grid(diff.astype(np.float32))
        code = np.clip(small * 8.0, 0, 255).astype(np.uint8)
        gsize = self._gsize
        known = self._to_gain_grid(valid.view(np.uint8), cv2.INTER_NEAREST).view(bool)
        k = max(3, self._gain_window | 1)
        k = min(k, 255, (min(gsize) // 2) * 2 - 1)
        if k >= 3:
            med = neutral_median(code, known, k)  # at the plate's edge a square wholly inside it, as elsewhere
        else:
            neutral_fill(code, known)
            med = code
        return self._from_gain_grid(med.astype(np.float32) * np.float32(1.4826 / 8.0))

    def _segment(
        self, diff: np.ndarray, hi: np.ndarray, lo: np.ndarray, inside: list[tuple[int, int, int, int]] | None = None
    ) -> list[tuple[int, int, np.ndarray, np.ndarray]] | None:
        """Foreground as tiles ``(x0, y0, fg, whole)``: uint8 masks of the work grid from ``(x0, y0)``,
        after and before the cuts between cores.

        ``diff``, ``hi`` and ``lo`` are uint8 maps of the work grid (difference, seed and
        growing thresholds). With ``inside`` (boxes ``(x0, y0, x1, y1)`` where ``diff`` is
        known; 0 elsewhere), None when a seeded component with the margin the later
        steps read around it is not within one of them.

        Hysteresis is global (components of ``diff > lo`` holding a pixel above
        ``hi``); the rest (hole filling, the opening, the cuts between cores) is done
        in padded boxes around the seeded components only, which hold every pixel
        those steps could change: most of a frame is empty road.
        """
        low = cv2.compare(diff, lo, cv2.CMP_GT) // 255
        low = cv2.morphologyEx(low, cv2.MORPH_CLOSE, self._close)
        self._low = low
        self._cores = np.zeros(diff.shape, bool)
        self._seeded_boxes = []
        n, lab = cv2.connectedComponents(low, connectivity=8)
        if n <= 1:
            return []
        seed = cv2.compare(diff, hi, cv2.CMP_GT)
        seeded = np.zeros(n, bool)
        seeded[np.unique(lab[seed.view(bool)])] = True
        seeded[0] = False
        if not seeded.any():
            return []
        # Tile boxes from the components on a 4x coarser grid (a coarse pixel is set
        # when any of its pixels is): each full-resolution component lies inside one
        # coarse component, and the coarse labelling with its boxes costs little.
        H, W = diff.shape
        r = 4
        cs = (max(1, W // r), max(1, H // r))
        low_c = cv2.resize(cv2.dilate(low, np.ones((r, r), np.uint8), anchor=(0, 0)), cs, interpolation=cv2.INTER_NEAREST)
        seed_c = cv2.resize(cv2.dilate(seed, np.ones((r, r), np.uint8), anchor=(0, 0)), cs, interpolation=cv2.INTER_NEAREST)
        nc, lab_c, stats_c, _ = cv2.connectedComponentsWithStats(low_c, connectivity=8)
        hit = np.zeros(nc, bool)
        hit[np.unique(lab_c[seed_c > 0])] = True
        hit[0] = False
        pad = self._tile_pad
        boxes = [
            (max(0, x * r - pad), max(0, y * r - pad), min(W, (x + w) * r + r + pad), min(H, (y + h) * r + r + pad))
            for x, y, w, h in stats_c[np.flatnonzero(hit), :4].tolist()
        ]
        # every seeded component with the margin the later steps read around it (the tile
        # path differences there next frame, whatever the coarse difference says)
        mg = self._read_margin
        self._seeded_boxes = [
            (max(0, x * r - mg), max(0, y * r - mg), min(W, (x + w) * r + r + mg), min(H, (y + h) * r + r + mg))
            for x, y, w, h in stats_c[np.flatnonzero(hit), :4].tolist()
        ]
        if inside is not None:
            for a0, b0, a1, b1 in self._seeded_boxes:
                if not any(c0 <= a0 and d0 <= b0 and a1 <= c1 and b1 <= d1 for c0, d0, c1, d1 in inside):
                    self._miss = (a0, b0, a1, b1)
                    return None
        tiles = []
        for x0, y0, x1, y1 in _merge_boxes(boxes):
            fg = seeded[lab[y0:y1, x0:x1]].astype(np.uint8)
            fg = _fill_holes(fg)
            core = cv2.morphologyEx(fg, cv2.MORPH_OPEN, self._core)
            # Restore what the opening shaved off a vehicle (corners, mirrors) but no
            # farther than the disc reaches, so passers-by do not join it.
            whole = cv2.dilate(core, self._restore) & fg
            fg = self._split(whole, diff[y0:y1, x0:x1], hi[y0:y1, x0:x1], (x0, y0))
            tiles.append((x0, y0, fg, whole))
        return tiles

    def _split(self, fg: np.ndarray, diff: np.ndarray, hi: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
        """Cut blobs that hold two or more vehicle-sized cores of strong difference.

        Vehicles side by side or nose to tail are joined only by the weak blur
        between them; each strong core that could be a vehicle on its own becomes a
        marker, every blob pixel goes to its nearest marker, and a line is cut
        between pixels of different markers. ``fg``, ``diff`` and ``hi`` are one tile,
        whose top-left corner is ``origin`` on the work grid.
        """
        strong = cv2.morphologyEx(((diff > hi) & (fg > 0)).astype(np.uint8), cv2.MORPH_OPEN, self._strong_open)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(strong, connectivity=4)
        if n <= 1:
            return fg
        min_len = self.size_fraction * self.min_length_m / self._work_m_per_px
        min_wid = self.size_fraction * self.min_width_m / self._work_m_per_px
        markers = np.zeros(n, bool)
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] < min_len * min_wid:
                continue
            x, y, w, h = stats[i, :4]
            rw, rh = _rect_size(lab[y : y + h, x : x + w] == i)
            markers[i] = max(rw, rh) + 1 >= min_len and min(rw, rh) + 1 >= min_wid
        seeds = markers[lab]
        x0, y0 = origin
        self._cores[y0 : y0 + fg.shape[0], x0 : x0 + fg.shape[1]] |= seeds
        if markers.sum() < 2:
            return fg
        nb, blob, bstats, _ = cv2.connectedComponentsWithStats(fg, connectivity=4)
        pairs = np.unique(blob[seeds].astype(np.int64) * n + lab[seeds])
        count = np.bincount(pairs // n, minlength=nb)
        out = fg
        for b in np.flatnonzero(count >= 2):
            if b == 0:
                continue
            x, y, w, h = bstats[b, :4]
            inside = blob[y : y + h, x : x + w] == b
            sd = seeds[y : y + h, x : x + w] & inside
            # nearest marker of every pixel: labels of the marker pixels' components
            _, near = cv2.distanceTransformWithLabels((~sd).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_CCOMP)
            cut = np.zeros((h, w), bool)
            cut[:, :-1] |= near[:, :-1] != near[:, 1:]
            cut[:-1, :] |= near[:-1, :] != near[1:, :]
            line = cut & inside
            # Vehicles side by side are joined by weak blur only, all along the gap; a
            # cut through strong difference would halve one vehicle (a long bright car
            # with two cores; a white car whose road-dark windows part its bonnet from
            # its boot: the line still crosses the body's sides beside the glass).
            # The two-way distance vanishes along any sharp edge between something
            # brighter and something darker than the ground (a white trailer against
            # its own shadow, a white roof against dark glass), so a line pixel on such
            # an edge counts as strong too (on flat ground only: a paint edge shifted by
            # a fraction of a pixel also leaves both signs). A gap between two vehicles
            # shows the ground: weak either way.
            if line.any():
                d_line, hi_line = diff[y : y + h, x : x + w][line], hi[y : y + h, x : x + w][line]
                strong = d_line > hi_line
                if np.median(d_line) > np.median(hi_line) or np.mean(strong) >= self.cut_max_strong:
                    continue
                if np.mean(strong | self._seam((x0 + x, y0 + y, w, h), line, hi_line)) >= self.cut_max_strong:
                    continue
            if out is fg:
                out = fg.copy()
            out[y : y + h, x : x + w][cut & inside] = 0
        return out

    def _seam(self, box: tuple[int, int, int, int], line: np.ndarray, hi_line: np.ndarray) -> np.ndarray:
        """Which pixels of ``line`` lie on an edge between brighter and darker than the ground.

        ``box`` ``(x, y, w, h)`` on the work grid holds the ``(h, w)`` bool ``line``;
        ``hi_line`` is the seed threshold at its pixels. A pixel is on such an edge when
        within one pixel the frame is above the background by more than the threshold
        in some channel and below it by more in some channel, and the background
        there is flat (its 3x3 range under the threshold).
        """
        x, y, w, h = box
        x0, y0, x1, y1 = max(0, x - 1), max(0, y - 1), min(self.work_size[0], x + w + 1), min(self.work_size[1], y + h + 1)
        f, b = self._fn[y0:y1, x0:x1], self._bg8[y0:y1, x0:x1]
        k3 = np.ones((3, 3), np.uint8)
        above = cv2.dilate(channel_max(cv2.subtract(f, b)), k3)
        below = cv2.dilate(channel_max(cv2.subtract(b, f)), k3)
        rng = channel_max(cv2.subtract(self._bg_max[y0:y1, x0:x1], self._bg_min[y0:y1, x0:x1]))
        r, c = y - y0, x - x0
        above, below, rng = above[r : r + h, c : c + w][line], below[r : r + h, c : c + w][line], rng[r : r + h, c : c + w][line]
        return (above > hi_line) & (below > hi_line) & (rng <= hi_line)

    def _measure(
        self, tiles: list[tuple[int, int, np.ndarray, np.ndarray]], fn: np.ndarray, bg: np.ndarray, valid: np.ndarray, lo: np.ndarray, index: int, time_s: float
    ) -> Blobs:
        if not tiles:
            self._ghost_hist = []
            self._passed = []
            self._rejected = []
            return Blobs.empty(index, time_s)
        # the plate border counts as an edge too (constant border of 1 = invalid)
        near_edge = cv2.dilate((~valid).astype(np.uint8), np.ones((5, 5), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1).astype(bool)
        sx, sy = self._sx, self._sy
        wp, hp = self.plate_size
        keep_boxes, keep_masks, areas, lengths, widths, edges, centroids = [], [], [], [], [], [], []
        ghosts: list[np.ndarray] = []
        passed: list[tuple[int, int, int, int, int]] = []
        rejected: list[tuple[int, int, int, int, int, int]] = []
        for tx, ty, tile, whole in tiles:
            n, lab, stats, cents = cv2.connectedComponentsWithStats(tile, connectivity=4)  # 4: the cuts of _split are 4-connected
            th, tw = tile.shape
            lab_whole = None  # the blobs before the cuts, labelled on first need
            fn_t, bg_t = fn[ty : ty + th, tx : tx + tw], bg[ty : ty + th, tx : tx + tw]
            for i in range(1, n):
                xl, yl, w, h, area = (int(v) for v in stats[i])
                x, y = xl + tx, yl + ty
                crop = lab[yl : yl + h, xl : xl + w] == i
                cu, cv = (cents[i][0] + tx + 0.5) / sx - 0.5, (cents[i][1] + ty + 0.5) / sy - 0.5  # pixel centres
                mpp = self._mpp_at(cu, cv)
                mpp_w = mpp / self.scale  # metres per working pixel
                area_m2 = area * mpp_w * mpp_w
                rw, rh = _rect_size(crop)
                length_m = (max(rw, rh) + 1.0) * mpp_w
                width_m = (min(rw, rh) + 1.0) * mpp_w
                fill = area / max(1.0, (rw + 1.0) * (rh + 1.0))
                touches = bool(near_edge[y : y + h, x : x + w][crop].any())
                f = self.size_fraction * (0.5 if touches else 1.0)
                if width_m < self.size_fraction * self.min_width_m * (0.7 if touches else 1.0):
                    continue
                if length_m < f * self.min_length_m or area_m2 < f * self.min_length_m * self.min_width_m:
                    continue
                if fill < self.min_fill:
                    continue
                if not touches and length_m < self.min_aspect * width_m:  # vehicles are longer than wide; groups of people are not
                    continue
                if self.require_core and not touches and not self._cores[y : y + h, x : x + w][crop].any():
                    continue  # no vehicle-sized core of strong difference: a halo (a pedestrian's trail), not a body
                age = self._verdict_age((x, y, x + w, y + h))
                if age is None:
                    if self.ground_ncc is not None:
                        box = (x, y, x + w, y + h)
                        kept = self._rejected_entry(box, area)
                        if kept is not None:
                            rejected.append((*kept[:4], kept[4] + 1, kept[5]))
                            continue
                        # A piece cut from a larger blob is narrower than a whole vehicle:
                        # its body is measured after a finer opening.
                        if lab_whole is None:
                            _, lab_whole, whole_area, _ = cv2.connectedComponentsWithStats(whole, connectivity=8)
                            whole_area = whole_area[:, cv2.CC_STAT_AREA]
                        j = lab_whole[yl : yl + h, xl : xl + w][crop][0]
                        piece = area < 0.97 * whole_area[j]
                        disc = self._strong_open if piece else self._core
                        min_px = f * self.min_length_m * self.min_width_m / mpp_w**2
                        # A cast shadow lies against its vehicle: cut off it (a piece) or
                        # parted from it by a sliver of weak difference (a separate blob
                        # beside one of vehicle size); either way evenly grey dimming in it
                        # is the ground in shade, not a body.
                        beside = piece or (self._beside_px > 0 and self._beside(lab_whole, whole_area, j, (xl, yl, w, h), crop, min_px))
                        # a body found in nearly this box in the last frame does not turn into ground in
                        # place when tested again: a blob whose outline wavers (paint that matches the
                        # markings it stands on) keeps it, and its ground test is not run
                        if self._verdict_age(box, min_iou=0.7, max_age=None) is None and not self._has_body(fn, bg, crop, (x, y, w, h), lo, min_px, touches or beside, disc):
                            rejected.append((*box, 1, area))
                            continue  # the ground seen through a shadow or a gain change, no vehicle in it
                    if self._is_ghost(fn_t, bg_t, lab, i, (xl, yl, w, h)):
                        full = np.zeros(fn.shape[:2], bool)
                        full[ty : ty + th, tx : tx + tw] = lab == i
                        ghosts.append(full)
                        continue
                    age = 0
                passed.append((x, y, x + w, y + h, age + 1))
                u0 = int(np.floor(x / sx))
                v0 = int(np.floor(y / sy))
                u1 = min(wp, int(np.ceil((x + w) / sx)))
                v1 = min(hp, int(np.ceil((y + h) / sy)))
                m = cv2.resize(crop.astype(np.uint8) * 255, (u1 - u0, v1 - v0), interpolation=cv2.INTER_LINEAR) >= 128
                keep_boxes.append((u0, v0, u1, v1))
                keep_masks.append(m)
                areas.append(area_m2)
                lengths.append(length_m)
                widths.append(width_m)
                edges.append(touches)
                centroids.append((cu, cv))
        self._absorb(ghosts, fn)
        self._passed = passed
        self._rejected = rejected
        if not keep_boxes:
            return Blobs.empty(index, time_s)
        return Blobs(
            frame=index,
            time_s=float(time_s),
            boxes_xyxy=np.asarray(keep_boxes, np.float64),
            masks=tuple(keep_masks),
            area_m2=np.asarray(areas),
            length_m=np.asarray(lengths),
            width_m=np.asarray(widths),
            touches_edge=np.asarray(edges, bool),
            centroid_px=np.asarray(centroids, np.float64),
        )

    def _mpp_at(self, u: float, v: float) -> float:
        """Metres per plate pixel at plate point ``(u, v)``, bilinear on the precomputed grid."""
        if self._mpp_grid is None:
            return float(self.ground_map.metres_per_pixel(np.array([[u, v]]))[0])
        fu = min(max(u / self._mpp_step[0], 0.0), 64.0 - 1e-9)
        fv = min(max(v / self._mpp_step[1], 0.0), 64.0 - 1e-9)
        i, j = int(fv), int(fu)
        a, b = fv - i, fu - j
        g = self._mpp_grid
        return float((1 - a) * ((1 - b) * g[i, j] + b * g[i, j + 1]) + a * ((1 - b) * g[i + 1, j] + b * g[i + 1, j + 1]))

    def _verdict_age(self, box: tuple[int, int, int, int], min_iou: float = 0.7, max_age: int | None = 8) -> int | None:
        """Frames for which a blob in nearly this work box has passed the ground and ghost tests (None: test it).

        Only the last frame's blobs are remembered; ``max_age`` None takes a verdict of any age.
        """
        x0, y0, x1, y1 = box
        for a0, b0, a1, b1, age in self._passed:
            iw = min(x1, a1) - max(x0, a0)
            ih = min(y1, b1) - max(y0, b0)
            if iw <= 0 or ih <= 0:
                continue
            inter = iw * ih
            if inter >= min_iou * ((x1 - x0) * (y1 - y0) + (a1 - a0) * (b1 - b0) - inter) and (max_age is None or age < max_age):
                return age
        return None

    def _rejected_entry(
        self, box: tuple[int, int, int, int], area: int, min_iou: float = 0.85, max_area_change: float = 0.05, max_age: int = 3, max_shift_px: float = 1.0
    ) -> tuple[int, int, int, int, int, int] | None:
        """The remembered failed ground test that a blob in this work box with this pixel area repeats (None: test it).

        It repeats one when the blob has stayed put since that test: its box overlaps the
        tested one by ``min_iou``, its centre has moved at most ``max_shift_px`` and its
        area by at most ``max_area_change``, fewer than ``max_age`` frames on. A moving
        blob is tested afresh (a vehicle that failed once, driving on).
        """
        x0, y0, x1, y1 = box
        for entry in self._rejected:
            a0, b0, a1, b1, age, a_area = entry
            iw = min(x1, a1) - max(x0, a0)
            ih = min(y1, b1) - max(y0, b0)
            if iw <= 0 or ih <= 0 or age >= max_age or abs(area - a_area) > max_area_change * a_area:
                continue
            if max(abs((x0 + x1) - (a0 + a1)), abs((y0 + y1) - (b0 + b1))) > 2.0 * max_shift_px:
                continue
            inter = iw * ih
            if inter >= min_iou * ((x1 - x0) * (y1 - y0) + (a1 - a0) * (b1 - b0) - inter):
                return entry
        return None

    def _beside(self, lab: np.ndarray, areas: np.ndarray, j: int, box: tuple[int, int, int, int], crop: np.ndarray, min_area_px: float) -> bool:
        """True when another blob of at least ``min_area_px`` lies within ``beside_m`` of blob ``j``.

        ``lab`` labels one tile's blobs (before the cuts), ``areas`` their pixel counts;
        ``box`` ``(x, y, w, h)`` and ``crop`` (its ``(h, w)`` bool mask) place blob ``j`` in the tile.
        """
        x, y, w, h = box
        r = self._beside_px
        H, W = lab.shape
        x0, y0, x1, y1 = max(0, x - r), max(0, y - r), min(W, x + w + r), min(H, y + h + r)
        near = np.zeros((y1 - y0, x1 - x0), np.uint8)
        near[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = crop
        near = cv2.dilate(near, _disc(2 * r + 1)).view(bool)
        others = np.unique(lab[y0:y1, x0:x1][near])
        others = others[(others != 0) & (others != j)]
        return bool(others.size) and float(areas[others].max()) >= min_area_px

    def _has_body(
        self,
        frame: np.ndarray,
        background: np.ndarray,
        crop: np.ndarray,
        box: tuple[int, int, int, int],
        lo: np.ndarray,
        min_area_px: float,
        at_edge: bool = False,
        opening: np.ndarray | None = None,
    ) -> bool:
        """True when the blob holds a vehicle-sized part that is not the ground under other light.

        Two explanations of a blob pixel by the ground are tried. The illumination
        there is re-fitted by a smooth (quadratic) surface of the log ratio frame /
        background fitted to the ring around the blob only; a pixel whose difference
        under that illumination falls below the growing threshold ``lo`` is lit
        ground (a gain ramp at the edge of the frame, the soft edge of a cloud). And
        a pixel follows the ground when its fine texture (luma minus a 2 px blur)
        correlates with the background's over a window of about 1 m while the log
        ratio is about equal in the three channels (a cast shadow dims all channels
        alike and keeps the ground's texture). Where the background has no texture
        the correlation is noise and the pixel counts as body, so the test removes
        only blobs whose evidence of being ground is positive.
        """
        x, y, w, h = box
        pad = self._ring_px
        Hh, Ww = frame.shape[:2]
        x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(Ww, x + w + pad), min(Hh, y + h + pad)
        f = frame[y0:y1, x0:x1]
        b = background[y0:y1, x0:x1]
        inside = np.zeros(f.shape[:2], bool)
        inside[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = crop
        lr = np.log((f + 8.0) / (b + 8.0))
        lm = channel_mean(lr)
        # the ring is ground only: other foreground (a neighbour, the rest of a cut vehicle) would lift the fit
        ring = ~cv2.dilate(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & self._valid_now[y0:y1, x0:x1]
        ring &= self._low[y0:y1, x0:x1] == 0
        lit = np.zeros(inside.shape, bool)
        if np.count_nonzero(ring) >= 30:
            hh, ww = inside.shape
            gv, gu = np.mgrid[0:hh, 0:ww]
            a, c = ((gu - ww / 2.0) / max(ww, 1)).ravel(), ((gv - hh / 2.0) / max(hh, 1)).ravel()
            A = np.stack([np.ones_like(a), a, c, a * a, a * c, c * c], 1)
            known = (ring | (inside & self._valid_now[y0:y1, x0:x1])).ravel()
            target = lm.ravel().astype(np.float64)
            wgt = ring.ravel().astype(np.float64)  # start from the ring alone, then let the blob's own pixels in where they fit
            scale = max(0.02, 1.4826 * float(np.median(np.abs(target[ring.ravel()] - np.median(target[ring.ravel()])))))
            for _ in range(3):
                Aw = A * wgt[:, None]
                coef = np.linalg.solve(Aw.T @ A + 1e-3 * np.eye(6), Aw.T @ target)
                res = (target - A @ coef) / (4.0 * scale)
                wgt = np.where(known, np.clip(1.0 - res * res, 0.0, None) ** 2, 0.0)  # Tukey biweight
            surf = (A @ coef).reshape(hh, ww).astype(np.float32)
            relit = f * np.exp(-surf)[:, :, None]
            d = channel_max(np.abs(relit - b))
            lit = d <= lo[y0:y1, x0:x1]
        fy = channel_mean(f)
        by = channel_mean(b)
        hf = fy - cv2.GaussianBlur(fy, (0, 0), 2.0)
        hb = by - cv2.GaussianBlur(by, (0, 0), 2.0)
        win = (self._ncc_win, self._ncc_win)
        mf, mb = cv2.blur(hf, win), cv2.blur(hb, win)
        cov = cv2.blur(hf * hb, win) - mf * mb
        vf = np.maximum(cv2.blur(hf * hf, win) - mf * mf, 0.0)
        vb = np.maximum(cv2.blur(hb * hb, win) - mb * mb, 0.0)
        ncc = cov / np.sqrt(vf * vb + 1e-6)
        chroma = channel_max(np.abs(lr - lm[:, :, None]))
        # texture well above the noise, at the amplitude a dimmed copy of the ground has
        amp = np.sqrt(vf / np.maximum(vb, 1e-6))
        follows = (ncc >= self.ground_ncc) & (chroma <= self.ground_chroma) & (vb >= 4.0) & (amp >= 0.2) & (amp <= 1.5)
        if at_edge:
            # At the edge of the view a cast shadow arrives before its vehicle. A pixel
            # dimmed evenly (grey ratio at shadow strength, as smooth as its
            # neighbours') is taken for shadow there; a vehicle's visible part shows
            # structure (glass, edges, paint) and is reported once it does. A blob
            # with structure inside its outline is a body whatever its grey (a car
            # painted a little darker than the road, standing beside its shadow).
            rough = np.abs(lm - cv2.blur(lm, (5, 5)))
            if not self._structured(fy, by, inside, ring):
                follows |= (lm >= np.log(0.3)) & (lm <= np.log(0.92)) & (chroma <= self.ground_chroma) & (rough <= 0.05)
        body = (inside & ~follows & ~lit).astype(np.uint8)
        body = cv2.morphologyEx(body, cv2.MORPH_OPEN, self._core if opening is None else opening)
        self._last_follow = (float(np.count_nonzero(inside & follows)) / max(1, np.count_nonzero(inside)), float(np.count_nonzero(inside & lit)) / max(1, np.count_nonzero(inside)), float(np.count_nonzero(body)) / max(1.0, min_area_px))
        return float(np.count_nonzero(body)) >= 0.5 * min_area_px

    @staticmethod
    def _structured(fy: np.ndarray, by: np.ndarray, inside: np.ndarray, ring: np.ndarray, depth: int = 4, share: float = 0.02) -> bool:
        """True when a blob's interior shows fine structure the ground there lacks (window edges, panel lines).

        A cast shadow only dims the ground: away from its outline its fine texture
        (luma minus a 1 px blur) is the ground's scaled down. A body seen from above
        has edges of its own inside its outline. The interior is the blob (``inside``)
        eroded by ``depth`` px (the outline's own step is left out); a pixel there is
        structured when its fine texture exceeds the background's (``by``) by more
        than 3 times the noise of that difference on the ring around the blob, and
        the blob is structured when at least ``share`` of its interior is.
        """
        core = cv2.erode(inside.astype(np.uint8), np.ones((2 * depth + 1,) * 2, np.uint8)).astype(bool)
        if core.sum() < 10 or ring.sum() < 30:
            return False
        hf = fy - cv2.GaussianBlur(fy, (0, 0), 1.0)
        hb = by - cv2.GaussianBlur(by, (0, 0), 1.0)
        noise = 1.4826 * float(np.median(np.abs(hf[ring] - hb[ring])))
        strong = np.abs(hf) > np.abs(hb) + 3.0 * max(noise, 1.0)
        return float(strong[core].mean()) >= share

    def _is_ghost(self, frame: np.ndarray, background: np.ndarray, lab: np.ndarray, i: int, box: tuple[int, int, int, int]) -> bool:
        """True when the blob's outline is an edge of the background rather than of the frame.

        Edge strength is the smoothed gradient across the outline (its component
        along the outline's normal) above the texture level of the ring around the
        blob, so road texture does not count, and neither do stripes that cross the
        outline (crossing paint is cut by a vehicle standing on it in the frame but
        not in the background; across the outline it has no edge in either).
        """
        x, y, w, h = box
        pad = 8
        H, W = lab.shape
        x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(W, x + w + pad), min(H, y + h + pad)
        m = (lab[y0:y1, x0:x1] == i).astype(np.uint8)
        k = np.ones((3, 3), np.uint8)
        band = (cv2.dilate(m, k) - cv2.erode(m, k)).astype(bool)
        ring = (cv2.dilate(m, np.ones((2 * pad - 1, 2 * pad - 1), np.uint8)) - cv2.dilate(m, np.ones((5, 5), np.uint8))).astype(bool)
        if not band.any() or not ring.any():
            return False
        sm = cv2.GaussianBlur(m.astype(np.float32), (7, 7), 2.0)
        nx, ny = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
        nn = np.sqrt(nx * nx + ny * ny) + 1e-6
        nx, ny = nx / nn, ny / nn

        def edges(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            c = cv2.GaussianBlur(g[y0:y1, x0:x1].astype(np.float32), (5, 5), 1.2)
            gx, gy = cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3)
            mag = np.hypot(gx, gy)
            if mag.ndim == 3:  # colour edges: a red car on grey asphalt has little grey-level edge
                across = channel_max(np.abs(gx * nx[:, :, None] + gy * ny[:, :, None]))
                return channel_max(mag), across
            return mag, np.abs(gx * nx + gy * ny)

        # The texture level comes from the background's ring only: a neighbouring
        # vehicle in the frame's ring must not hide this blob's own edges.
        (_, a_f), (m_b, a_b) = edges(frame), edges(background)
        floor = float(np.median(m_b[ring])) * 0.64  # a random gradient's mean component along a fixed direction
        e_f = max(0.0, float(a_f[band].mean()) - floor)
        e_b = max(0.0, float(a_b[band].mean()) - floor)
        return e_b > 4.0 and e_f < self.ghost_ratio * e_b

    def _update_range(self) -> None:
        self._bg_gain = None
        self._light: tuple[int, np.ndarray, np.ndarray] | None = None  # (frame, gain code on the gain grid, 1 / gain on the work grid) last estimated
        self._thresholds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        k = np.ones((3, 3), np.uint8)
        self._bg8 = np.clip(self._bg + 0.5, 0, 255).astype(np.uint8)
        self._bg_min = cv2.erode(self._bg8, k)
        self._bg_max = cv2.dilate(self._bg8, k)
        self._coarse_bg = None

    def _absorb(self, ghosts: list[np.ndarray], fn: np.ndarray) -> None:
        """Count consecutive sightings of each ghost; write persistent ones into the background."""
        hist = []
        absorbed = False
        for g in ghosts:
            count = 1
            for old, c in self._ghost_hist:
                inter = np.count_nonzero(g & old)
                if inter > 0.5 * min(np.count_nonzero(g), np.count_nonzero(old)):
                    count = c + 1
                    break
            if count >= self.ghost_frames:
                region = cv2.dilate(g.astype(np.uint8), self._restore).astype(bool)
                self._bg[region] = fn[region]
                absorbed = True
            else:
                hist.append((g, count))
        self._ghost_hist = hist
        if absorbed:
            self._update_range()
