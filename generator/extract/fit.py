"""True oriented boxes: coarse pose from the blob, then direct alignment of the track's own template.

The paper correlates the vehicle's image rotated through 360 degrees with the
detection box. Here the search is local and continuous instead: the coarse pose
(minimum-area rectangle of the blob, or the track's motion prediction) seeds an
inverse-compositional Lucas-Kanade alignment over (u, v, angle) of the track's
appearance template, with zero-mean / unit-variance normalisation (the Gauss-Newton
form of maximising NCC), robust (Huber) weights and a coarse-to-fine blur. The
result is sub-pixel and sub-0.1-degree without a grid.

Each track's template is its own image, cut from the plate image on the track's
first confident frames (fully visible, alone in its blob) and averaged over the
next few aligned frames. Alignment poses are poses of the template frame; the
vehicle body inside the template (centre offset, axis, length, width) is
estimated once per track from the blob masks of its confident frames mapped into
the template frame (shadow pixels removed), see :meth:`OrientedBoxFitter.body_of`.
For a vehicle that moved, the per-pixel statistics of the same frames also tell
body from ground: a body pixel keeps its look while textured ground slides under
it, ground and cast shadow follow that ground; where the two meet along a side,
that is the side's edge (see :func:`body_from_coverage`).

Frames: plate pixels, u right, v down. A plate angle ``a`` is ``atan2(dv, du)`` of
the forward direction (clockwise on screen). Template pixel (c, r) sits at body
coordinates ``x = c - cx`` (ahead) and ``y = r - cy`` (to the vehicle's right on
screen), and maps to the plate at ``C + R(a) @ [x, y]``: a rotation, never a mirror.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from truebox.generator.extract.channels import channel_max, channel_mean
from truebox.generator.extract.types import Blobs, OrientedBoxes

__all__ = ["OrientedBoxFitter", "BodyGeometry", "body_from_coverage", "coarse_boxes", "merge_fragments", "to_gray"]


def to_gray(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` BGR or ``(H, W)`` uint8/float image -> ``(H, W)`` float32 grey."""
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] != 3:
            raise ValueError(f"image: expected (H, W, 3) BGR or (H, W) grey, got shape {img.shape}")
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.dtype == np.uint8 else img @ np.float32([0.114, 0.587, 0.299])
    elif img.ndim != 2:
        raise ValueError(f"image: expected (H, W, 3) BGR or (H, W) grey, got shape {img.shape}")
    return img.astype(np.float32, copy=False)


class _Canvas:
    """One frame's plate image in grey (and BGR), made tile by tile where the fitter reads it.

    ``source`` is an image array (taken whole) or a lazy plate image: an object
    with ``shape`` ``(H, W, 3)`` and ``region((x0, y0, x1, y1)) -> (y1 - y0, x1 - x0, 3)``
    uint8 BGR (see ``front.PlateView``). Before reading a window the fitter calls
    :meth:`need`, which makes the ``tile``-pixel squares under it that are not made
    yet; other pixels are never read (they may hold an earlier frame: ``buffers``, a
    ``dict`` kept between frames, lends the arrays again instead of zeroing 4K
    frames anew). A window read this way holds the same samples as with the whole
    image made beforehand.
    """

    def __init__(self, source, colour: bool, tile: int = 64, buffers: dict | None = None):
        self.tile = int(tile)
        if isinstance(source, np.ndarray) or not hasattr(source, "region"):
            img = np.asarray(source)
            self.gray = to_gray(img)
            self.colour = img if colour and img.ndim == 3 else None
            self.source = None
            return
        shape = tuple(source.shape)
        if len(shape) != 3 or shape[2] != 3:
            raise ValueError(f"image: expected a lazy (H, W, 3) BGR plate image, got shape {shape}")
        H, W = shape[:2]
        self.source = source
        buffers = {} if buffers is None else buffers
        if buffers.get("shape") != (H, W):
            buffers.clear()
            buffers["shape"] = (H, W)
        if "gray" not in buffers:
            buffers["gray"] = np.zeros((H, W), np.float32)
        if colour and "colour" not in buffers:
            buffers["colour"] = np.zeros((H, W, 3), np.uint8)
        self.gray = buffers["gray"]
        self.colour = buffers["colour"] if colour else None
        self.done = np.zeros((-(-H // self.tile), -(-W // self.tile)), bool)

    def need(self, A: np.ndarray, size: tuple[int, int]) -> None:
        """Make the pixels a ``(2, 3)`` inverse-map window ``A`` of ``size`` ``(w, h)`` samples (bilinear, one pixel round)."""
        if self.source is None:
            return
        # plain floats: this runs on every step of every alignment
        w1, h1 = float(size[0] - 1), float(size[1] - 1)
        (a00, a01, a02), (a10, a11, a12) = A.tolist()
        u = (a02, a00 * w1 + a02, a01 * h1 + a02, a00 * w1 + a01 * h1 + a02)
        v = (a12, a10 * w1 + a12, a11 * h1 + a12, a10 * w1 + a11 * h1 + a12)
        H, W = self.gray.shape
        t = self.tile
        # a sample outside the image repeats its edge: the edge tiles cover it
        tx0 = min(max(math.floor(min(u)) - 1, 0), W - 1) // t
        tx1 = min(max(math.ceil(max(u)) + 1, 0), W - 1) // t + 1
        ty0 = min(max(math.floor(min(v)) - 1, 0), H - 1) // t
        ty1 = min(max(math.ceil(max(v)) + 1, 0), H - 1) // t + 1
        block = self.done[ty0:ty1, tx0:tx1]
        if block.all():
            return
        for r in np.flatnonzero(~block.all(axis=1)):
            row = ~block[r]
            # runs of missing tiles in this row, each made with one resampling
            edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
            for a, b in zip(edges[::2], edges[1::2]):
                ty, xa, xb = ty0 + r, tx0 + a, tx0 + b
                box = (xa * t, ty * t, min(xb * t, W), min((ty + 1) * t, H))
                img = np.asarray(self.source.region(box))
                self.gray[box[1] : box[3], box[0] : box[2]] = to_gray(img)
                if self.colour is not None:
                    self.colour[box[1] : box[3], box[0] : box[2]] = img
                self.done[ty, xa:xb] = True


def _normal_equations(rows: np.ndarray, weights: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(J^T W J, J^T W e)`` of a weighted least-squares step, ``rows`` being ``J^T`` ``(k, N)``.

    Made from dot products of contiguous vectors: for a few columns and many
    pixels a general matrix product is several times slower.
    """
    k = rows.shape[0]
    weighted = rows * weights
    H = np.empty((k, k))
    for i in range(k):
        for j in range(i, k):
            H[i, j] = H[j, i] = np.dot(weighted[i], rows[j])
    return H, np.array([np.dot(weighted[i], e) for i in range(k)])


def _angle_of(forward: np.ndarray) -> np.ndarray:
    f = np.asarray(forward, dtype=np.float64)
    return np.arctan2(f[..., 1], f[..., 0])


def _unit(angle: np.ndarray) -> np.ndarray:
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def coarse_boxes(blobs: Blobs) -> OrientedBoxes:
    """Minimum-area rectangles of the blob masks, in plate pixels.

    Forward is along the long side with an arbitrary sign (the tracker decides
    the front from motion). Score is 0: nothing was matched yet.
    """
    n = len(blobs)
    center = np.zeros((n, 2))
    forward = np.zeros((n, 2))
    length = np.zeros(n)
    width = np.zeros(n)
    for i in range(n):
        center[i], forward[i], length[i], width[i] = _mask_rectangle(blobs.masks[i], blobs.boxes_xyxy[i, :2])
    return OrientedBoxes(
        center_px=center,
        forward_px=forward,
        length_px=length,
        width_px=width,
        score=np.zeros(n),
        truncated=np.asarray(blobs.touches_edge, dtype=bool).copy(),
        occluded=np.zeros(n, bool),
        blob_index=np.arange(n),
    )


def _mask_rectangle(mask: np.ndarray, origin_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Minimum-area rectangle of a boolean mask whose top-left pixel is at ``origin_uv``.

    Pixels are unit squares, so the rectangle is fitted on the pixel corners.
    """
    corners = _outline_corners(mask)
    if corners is None:
        c = np.asarray(origin_uv, dtype=np.float64) + np.array(mask.shape[::-1]) / 2.0 - 0.5
        return c, np.array([1.0, 0.0]), 0.0, 0.0
    (cu, cv_), (w, h), ang = cv2.minAreaRect(corners)
    a = np.deg2rad(ang)
    if w >= h:
        fwd, length, width = np.array([np.cos(a), np.sin(a)]), w, h
    else:
        fwd, length, width = np.array([-np.sin(a), np.cos(a)]), h, w
    return np.asarray(origin_uv, dtype=np.float64) + [cu, cv_], fwd, float(length), float(width)


def _outline_corners(mask: np.ndarray) -> np.ndarray | None:
    """``(n, 2)`` float32 corners (u, v) of the pixels on a boolean mask's outer outlines (pixels are unit squares); None: empty."""
    contours, _ = cv2.findContours(np.ascontiguousarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    pts = np.concatenate([c.reshape(-1, 2) for c in contours])
    uu, vv = pts[:, 0], pts[:, 1]
    return np.concatenate(
        [np.stack([uu + du, vv + dv], axis=1) for du, dv in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))]
    ).astype(np.float32)


def _rectangle_along(mask: np.ndarray, origin_uv: np.ndarray, forward: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The rectangle of a boolean mask (top-left pixel at ``origin_uv``) with its long side along ``forward``: centre, unit forward, length, width."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / max(float(np.hypot(*f)), 1e-12)
    p = np.array([-f[1], f[0]])
    corners = _outline_corners(mask)
    if corners is None:
        return np.asarray(origin_uv, dtype=np.float64), f, 0.0, 0.0
    cu, cv_ = corners[:, 0].astype(np.float64), corners[:, 1].astype(np.float64)
    a, b = cu * f[0] + cv_ * f[1], cu * p[0] + cv_ * p[1]
    ma, mb = 0.5 * (a.min() + a.max()), 0.5 * (b.min() + b.max())
    centre = np.asarray(origin_uv, dtype=np.float64) + ma * f + mb * p
    return centre, f, float(np.ptp(a)), float(np.ptp(b))


@dataclass(frozen=True)
class BodyGeometry:
    """The vehicle body inside a track's template frame, plate pixels.

    Attributes:
        offset_px: ``(2,)`` body centre in template body coordinates (ahead, right).
        angle_rad: body axis relative to the template's x axis (plate angle sense).
        length_px, width_px: body size.
        frames: number of frames the estimate used (0: the coarse rectangle).
    """

    offset_px: np.ndarray
    angle_rad: float
    length_px: float
    width_px: float
    frames: int


@dataclass(frozen=True)
class _Level:
    sigma: float
    tn: np.ndarray  # (n,) normalised template at the alignment's pixels (see _Template.srr)
    sd_t: np.ndarray  # (3, n) steepest-descent images there, each one contiguous (for the normal equations)


class _Template:
    """One track's appearance in its own body-aligned frame (mutable while it is being learned)."""

    def __init__(self, chip: np.ndarray, mask: np.ndarray, body: BodyGeometry, sigmas: tuple[float, ...], max_pixels: int = 0):
        self.max_pixels = int(max_pixels)
        self.sum = chip.astype(np.float64)
        self.count = 1
        self.mask = mask
        self.h, self.w = chip.shape
        self.cx, self.cy = (self.w - 1) / 2.0, (self.h - 1) / 2.0
        self.coarse = body
        self.sigmas = sigmas
        self.fg_sum = np.zeros(chip.shape, np.float64)
        self.cand_sum = np.zeros(chip.shape, np.float64)
        self.ratio_sum = np.zeros(chip.shape, np.float64)
        # per-pixel sums of the frame (i) and the background (b) under the template, for their correlation in time
        self.follow = np.zeros((5,) + chip.shape, np.float64)  # sum i, sum b, sum i*i, sum b*b, sum i*b
        self.colour_sum: np.ndarray | None = None  # (6, h, w): sums of the frame's and the background's channels
        self.fg_count = 0
        self.seen = 0
        self.flipped = False
        self.angle: float | None = None  # plate angle of the template's x axis at its last confident frame
        self.chip_heading = 0j  # sum of exp(i * plate angle) over the frames averaged into the chip
        # (fg_count, body, own shadow direction, {shaded sides: view}) of :meth:`OrientedBoxFitter._body_view`
        self.body_view: tuple | None = None
        # (fg_count, shadow ratio, unit vote or None, whether from a band's slant) of OrientedBoxFitter._shadow_vote
        self.vote: tuple | None = None
        # (fg_count, ground-like pixels, their ratio s, mean background) of OrientedBoxFitter._on_learned_ground
        self.ground_like: tuple | None = None
        self.on_changed_ground = False  # a view of it without its ground pixels whose ground changed
        self.turned = 0.0  # how far (radians) the template turned over its confident frames
        self.heading_sum = 0j  # sum of exp(i * plate angle) over the frames in the coverage map
        self.start: np.ndarray | None = None  # plate centre at the first frame of the coverage map
        self.travel = 0.0  # farthest (plate px) the template moved from there over those frames
        self._build()

    def _build(self) -> None:
        chip = (self.sum / self.count).astype(np.float32)
        self.chip = chip
        # each level's (blurred) chip and its gradients, for this mask and for any subset of it
        self._grads = {}
        for s in self.sigmas:
            t = cv2.GaussianBlur(chip, (0, 0), s) if s > 0 else chip
            gy, gx = np.gradient(t.astype(np.float64))
            self._grads[s] = (t, gx, gy)
        self._index()

    def _index(self) -> None:
        """The alignment's pixels and levels for the current ``mask`` and ``sigmas`` (from ``_grads``)."""
        rr, cc = np.nonzero(self.mask)
        self.rr, self.cc, self.flat = rr, cc, rr * self.w + cc
        # the alignment reads every pixel of the mask, or of a regular sub-grid of it when
        # the mask holds more than max_pixels (a vehicle at 4K): a step's precision grows
        # only with the square root of the pixels, its cost in proportion
        stride = max(1, int(np.sqrt(rr.size / self.max_pixels))) if self.max_pixels > 0 else 1
        keep = ((rr % stride) == 0) & ((cc % stride) == 0) if stride > 1 else np.ones(rr.size, bool)
        srr, scc = rr[keep], cc[keep]
        self.srr, self.scc, self.sflat = srr, scc, srr * self.w + scc
        xy = np.stack([scc - self.cx, srr - self.cy], axis=1).astype(np.float64)
        levels = []
        for s in self.sigmas:
            t, gx, gy = self._grads[s]
            vals = t[rr, cc].astype(np.float64)
            mu, sd = vals.mean(), vals.std() + 1e-6
            # normalised over the mask: (t - mu) / sd, whose gradient is t's over sd
            gxs, gys = gx[srr, scc] / sd, gy[srr, scc] / sd
            sdi = np.stack([gxs, gys, -xy[:, 1] * gxs + xy[:, 0] * gys])
            levels.append(_Level(s, (t[srr, scc].astype(np.float64) - mu) / sd, sdi))
        self.levels = levels

    def view(self, mask: np.ndarray, sigmas: tuple[float, ...] | None = None) -> "_Template":
        """A copy aligned on ``mask`` (a subset of this one's) and ``sigmas`` (a subset of its levels), sharing the rest."""
        out = copy.copy(self)
        out.mask = mask
        if sigmas is not None:
            out.sigmas = sigmas
            missing = [s for s in sigmas if s not in self._grads]
            if missing:  # a level this one does not align on: its gradients from the chip
                out._grads = dict(self._grads)
                for s in missing:
                    t = cv2.GaussianBlur(self.chip, (0, 0), s) if s > 0 else self.chip
                    gy, gx = np.gradient(t.astype(np.float64))
                    out._grads[s] = (t, gx, gy)
        out._index()
        return out

    def add_appearance(self, chip: np.ndarray) -> None:
        self.sum += chip
        self.count += 1
        self._build()

    def rotate_half_turn(self) -> None:
        """The track's front was decided opposite: turn the template by 180 degrees (exact on the grid)."""
        self.sum = self.sum[::-1, ::-1].copy()
        self.mask = self.mask[::-1, ::-1].copy()
        self.fg_sum = self.fg_sum[::-1, ::-1].copy()
        self.cand_sum = self.cand_sum[::-1, ::-1].copy()
        self.ratio_sum = self.ratio_sum[::-1, ::-1].copy()
        self.follow = self.follow[:, ::-1, ::-1].copy()
        if self.colour_sum is not None:
            self.colour_sum = self.colour_sum[:, ::-1, ::-1].copy()
        self.flipped = not self.flipped
        if self.angle is not None:
            self.angle += np.pi
        self.heading_sum = -self.heading_sum
        self.chip_heading = -self.chip_heading
        self.body_view = None
        self.vote = None
        self.ground_like = None
        self._build()

    def affine(self, center: np.ndarray, angle: float) -> np.ndarray:
        """``(2, 3)`` template pixel (c, r) -> plate (u, v)."""
        c, s = math.cos(angle), math.sin(angle)
        u, v = float(center[0]), float(center[1])
        return np.array([[c, -s, u - (c * self.cx - s * self.cy)], [s, c, v - (s * self.cx + c * self.cy)]])


class OrientedBoxFitter:
    """Oriented vehicle boxes of one frame from blobs and the tracks' predicted poses.

    Args:
        margin_px: template border around the body, plate pixels.
        sigmas: blur of the coarse-to-fine alignment levels, pixels.
        max_iterations: Gauss-Newton steps per level.
        tolerance_px: a step moving the template's far end less than this ends the
            unblurred (last) level.
        coarse_tolerance_px: the same for the blurred levels, which only bring the
            unblurred one near its optimum.
        min_score: NCC below which an alignment is rejected.
        confident_score: NCC above which a frame may teach the template and the size.
        template_frames: aligned frames averaged into a template before it is frozen.
        huber: robust threshold on the normalised residual: a pixel past it weighs
            ``huber / |residual|``, so what a template does not hold pulls less (the new
            ground beside a moving body's outline, a crossing's stripes, a stop line).
        outlier_cutoff: normalised residual past which a pixel is left out of the next
            step's normalisation (the mean and spread the residuals are taken against);
            tied to ``huber`` (three times it, 2.4), it lost the track of a car the tests
            drive under a tree canopy.
        occluded_inliers: fraction of template pixels agreeing below which a box is flagged occluded.
        min_inliers: fraction below which the vehicle counts as hidden (no box).
        inlier_threshold: normalised residual above which a template pixel disagrees (hidden).
        hidden_max_turn_deg: a partly hidden vehicle's box may turn at most this far from
            the motion prediction (and move a quarter width), else it counts as hidden.
        max_background_ncc: a chip correlating with the background plate more than this
            is the plate, not a vehicle (no template is cut from it; an aligned box on it is dropped).
        background_tolerance: grey levels within which a pixel equals the background.
        shadow_ratio: ``(lo, hi)`` of image / background brightness that counts as shadow
            (when a background is given).
        size_frames, size_every: the body size uses every confident frame up to
            ``size_frames``, then every ``size_every``-th.
        shadow_band: a pixel whose mean brightness ratio is within this of the capture's
            shadow ratio (and a shadow candidate on most frames) is shadow, not body.
            Lighter pixels, up to ``1 - shadow_band``, are penumbra only within
            ``penumbra_px`` of the map's outside (the shadow's soft rim on the ground).
        min_shadow_pixels, shadow_peak_share: the shadow ratio is estimated once this many
            candidates were seen and this share of them lie within 0.05 of the peak.
        min_length_px, min_width_px: a blob smaller than this never becomes a template
            (a piece of a vehicle the detector split, a pedestrian).
        max_length_px, max_width_px: the largest vehicle; touching blobs whose union still
            fits it, and fills its rectangle, are one vehicle the detector cut in pieces
            (0: never merge). ``blob_index`` then refers to the merged blobs.
        min_ground_std, min_ground_corr: a template pixel whose brightness correlates in time
            (at least ``min_ground_corr``, and as a scaled copy of it) with the background plate
            under it, where that background varied by at least ``min_ground_std`` grey levels,
            is ground or shadow, not body (see :func:`_follows_ground`); a shadow-like pixel that held
            still where a shadow would have swung by three times ``min_ground_std`` is body (see
            :func:`_holds_still`).
        px_per_m, edge_slack_m: the plate's ground resolution (None: unknown) and how far
            inside a blob mask's edge, in metres, a cast shadow's band may begin (at least 4 px);
            a body's edge is searched in its image within half of that of the mask's edge (at least 4 px).
        max_shadow_turn_deg: a vehicle that turned further over its confident frames has no
            cast shadow cut from its body (the shadow moved round it; see :meth:`_estimate_body`).
        mask_refine_at: after this many confident frames, the template's alignment mask
            drops the pixels found to be ground or cast shadow (see :meth:`_refine_mask`).
        stable_area: relative blob-area change between two frames below which a
            new track is taken as fully in view and its template is cut.
        min_axis_cos: a track moving at least its blob's width a second gets no
            template from a blob whose long side lies further than ``acos`` of this
            (45 deg) from the way it moves; it waits for a blob that follows the motion,
            for at most ``max_axis_waits`` such frames, then its template is cut on the
            motion's axis around the blob.
        max_slip_deg: a tracked vehicle's predicted heading is kept within this of the
            axis of its motion (see :meth:`_within_slip`).
        align_pixels: a template mask with at least four times this many pixels is
            aligned on every ``k``-th row and column of it (the largest ``k`` that
            leaves this many or more; 0: every pixel). The score and the inliers are
            still measured on every pixel.
        turned_view_deg: a vehicle turned further than this from the heading its
            template's chip was cut at is aligned without the body sides its cast
            shadow may lie on (see :meth:`_body_view`).
        ground_change: grey levels by which the ground under a template pixel that
            showed ground or cast shadow may differ from the ground it was learned on
            before the pixel is left out of a frame's alignment (see
            :meth:`_on_learned_ground`; 0: never).
        map_step_m: the body's maps are resampled on its axes every this many metres
            (at least a quarter pixel; 0, or no ``px_per_m``: a quarter pixel), see
            :func:`body_from_coverage`.
    """

    def __init__(
        self,
        *,
        margin_px: int = 5,
        sigmas: tuple[float, ...] = (2.0, 0.0),
        max_iterations: int = 15,
        tolerance_px: float = 5e-3,
        coarse_tolerance_px: float = 0.05,
        min_score: float = 0.5,
        confident_score: float = 0.8,
        template_frames: int = 8,
        huber: float = 0.8,
        outlier_cutoff: float = 3.6,
        occluded_inliers: float = 0.93,
        min_inliers: float = 0.4,
        hidden_max_turn_deg: float = 3.0,
        max_background_ncc: float = 0.6,
        background_tolerance: float = 12.0,
        inlier_threshold: float = 1.5,
        shadow_ratio: tuple[float, float] = (0.3, 0.95),
        stable_area: float = 0.08,
        min_axis_cos: float = 0.7,
        max_axis_waits: int = 3,
        max_slip_deg: float = 10.0,
        mask_grow_px: int = 0,
        size_frames: int = 30,
        size_every: int = 5,
        shadow_band: float = 0.1,
        penumbra_px: float = 3.0,
        min_shadow_pixels: int = 2000,
        shadow_peak_share: float = 0.25,
        min_length_px: float = 0.0,
        min_width_px: float = 0.0,
        max_length_px: float = 0.0,
        max_width_px: float = 0.0,
        min_ground_std: float = 2.0,
        min_ground_corr: float = 0.5,
        mask_refine_at: tuple[int, ...] = (8, 16, 24, 32),
        max_shadow_turn_deg: float = 60.0,
        px_per_m: float | None = None,
        edge_slack_m: float = 0.4,
        align_pixels: int = 6000,
        turned_view_deg: float = 3.0,
        ground_change: float = 12.0,
        map_step_m: float = 1.0 / 60.0,
    ):
        self.margin_px = int(margin_px)
        self.sigmas = tuple(float(s) for s in sigmas)
        self.max_iterations = int(max_iterations)
        self.tolerance_px = float(tolerance_px)
        self.coarse_tolerance_px = float(coarse_tolerance_px)
        self.min_score = float(min_score)
        self.confident_score = float(confident_score)
        self.template_frames = int(template_frames)
        self.huber = float(huber)
        self.outlier_cutoff = float(outlier_cutoff)
        self.occluded_inliers = float(occluded_inliers)
        self.min_inliers = float(min_inliers)
        self.hidden_max_turn_deg = float(hidden_max_turn_deg)
        self.max_background_ncc = float(max_background_ncc)
        self.background_tolerance = float(background_tolerance)
        self.inlier_threshold = float(inlier_threshold)
        self.shadow_ratio = shadow_ratio
        self.stable_area = float(stable_area)
        self.min_axis_cos = float(min_axis_cos)
        self.max_axis_waits = int(max_axis_waits)
        self.max_slip_deg = float(max_slip_deg)
        self.mask_grow_px = int(mask_grow_px)
        self.size_frames = int(size_frames)
        self.size_every = max(1, int(size_every))
        self.shadow_band = float(shadow_band)
        self.penumbra_px = float(penumbra_px)
        self.min_shadow_pixels = int(min_shadow_pixels)
        self.shadow_peak_share = float(shadow_peak_share)
        self.min_length_px = float(min_length_px)
        self.min_width_px = float(min_width_px)
        self.max_length_px = float(max_length_px)
        self.max_width_px = float(max_width_px)
        self.min_ground_std = float(min_ground_std)
        self.min_ground_corr = float(min_ground_corr)
        self.mask_refine_at = tuple(int(n) for n in mask_refine_at)
        self.max_shadow_turn_deg = float(max_shadow_turn_deg)
        self.align_pixels = int(align_pixels)
        self.turned_view_deg = float(turned_view_deg)
        self.ground_change = float(ground_change)
        # the body maps' resampling step: a sixtieth of a metre where the resolution is known, at least a quarter pixel
        self.map_step_px = max(0.25, float(map_step_m) * px_per_m) if px_per_m and map_step_m > 0 else 0.25
        # how far inside a mask's edge a shadow band may start (the detector grows its masks in metres)
        self.edge_slack_px = max(4.0, edge_slack_m * px_per_m) if px_per_m else 4.0
        # a cast shadow's soft outer rim: penumbra and blur, about a quarter metre where the resolution is known
        self._band_rim_px = max(self.penumbra_px, 0.25 * px_per_m) if px_per_m else self.penumbra_px
        self._shadow_hist = np.zeros(_SHADOW_BINS.size, np.int64)
        self._settled = False  # set by body_of: shadow votes are no longer measured only now and then
        self._last_area: dict[int, float] = {}
        self._axis_waits: dict[int, int] = {}
        self._colour: tuple[np.ndarray, np.ndarray] | None = None
        self._canvas: _Canvas | None = None
        self._buffers: dict = {}  # the canvas arrays, lent again on every frame
        self._templates: dict[int, _Template] = {}
        self._retired: dict[int, _Template] = {}
        self._learned = 0
        self._previews: dict[int, tuple[int, BodyGeometry]] = {}
        self._sun: tuple[int, np.ndarray | None] = (-1, None)
        self._bg_gray: tuple[np.ndarray, np.ndarray] | None = None

    # -- public ---------------------------------------------------------------

    def has_template(self, track_id: int) -> bool:
        return int(track_id) in self._templates

    def fit(
        self,
        image: np.ndarray,
        blobs: Blobs,
        priors=None,
        *,
        valid_mask: np.ndarray | None = None,
        background: np.ndarray | None = None,
    ) -> OrientedBoxes:
        """Fit the boxes of one frame.

        Args:
            image: ``(H, W, 3)`` BGR or ``(H, W)`` plate image of this frame, or a
                lazy BGR plate image (``shape`` and ``region(box)``, see
                ``front.PlateView``), of which only the windows around the blobs
                and the tracks are resampled.
            blobs: the frame's moving-object detections.
            priors: the tracks' predicted states at this frame (``TrackStates``:
                ``track_id``, ``center_px``, ``forward_px``, ``length_px``,
                ``width_px``, ``front_known``) or None.
            valid_mask: ``(H, W)`` bool, plate pixels this frame covers.
            background: ``(H, W[, 3])`` background plate, for shadow removal.

        Returns:
            OrientedBoxes: first one box per prior that was found (template
            alignment, or the coarse rectangle of its blob while the track has no
            template), then the coarse boxes of the blobs no prior explains.
            ``blob_index`` is the blob a box lies on, -1 for none. For a track
            with a template the box is its template frame; :meth:`body_of` gives
            the body inside it.
        """
        both_colour = background is not None and len(np.shape(image)) == 3 and np.ndim(background) == 3
        canvas = _Canvas(image, colour=both_colour, buffers=self._buffers)
        self._canvas = canvas
        gray = canvas.gray
        H, W = gray.shape
        if valid_mask is not None and valid_mask.shape != (H, W):
            raise ValueError(f"valid_mask: expected shape {(H, W)}, got {valid_mask.shape}")
        if self.max_length_px > 0 and len(blobs) > 1:
            blobs = merge_fragments(blobs, self.max_length_px, self.max_width_px)
        bg = self._background_gray(background)
        # colour frame and plate for the shadow test (this call only)
        self._colour = (canvas.colour, np.asarray(background)) if both_colour else None
        coarse = coarse_boxes(blobs)
        label = _blob_label_lookup(blobs, (H, W))
        out: list[tuple] = []
        lost: list[tuple] = []
        claimed = np.zeros(len(blobs), bool)
        n_prior = 0 if priors is None else len(priors.track_id)
        alive = set()
        for k in range(n_prior):
            tid = int(priors.track_id[k])
            alive.add(tid)
            c0 = np.asarray(priors.center_px[k], dtype=np.float64)
            f0 = np.asarray(priors.forward_px[k], dtype=np.float64)
            tpl = self._templates.get(tid)
            if tpl is None:
                bi = _nearest_blob(coarse, c0, max(priors.length_px[k], priors.width_px[k]) * 0.6 + 4.0, claimed)
                if bi < 0:
                    continue
                claimed[bi] = True
                f = coarse.forward_px[bi] * (1.0 if coarse.forward_px[bi] @ f0 >= 0 else -1.0)
                area = float(blobs.masks[bi].sum())
                last = self._last_area.get(tid)
                self._last_area[tid] = area
                stable = last is not None and abs(area - last) <= self.stable_area * max(area, last)
                big_enough = coarse.length_px[bi] >= self.min_length_px and coarse.width_px[bi] >= self.min_width_px
                # a blob whose long side lies across the way its track moves is no vehicle's outline (a
                # light car's mask in pieces): a template cut on it would keep that axis for good
                v = np.asarray(priors.velocity_pxps[k], dtype=np.float64)
                speed = float(np.hypot(*v))
                across = speed >= coarse.width_px[bi] and abs(float(coarse.forward_px[bi] @ v)) < self.min_axis_cos * speed
                start = (coarse.center_px[bi], f, coarse.length_px[bi], coarse.width_px[bi])
                if across:
                    waited = self._axis_waits[tid] = self._axis_waits.get(tid, 0) + 1
                    if waited > self.max_axis_waits:
                        # no blob of it ever followed the motion: cut the template on the motion's axis, around the blob
                        start = _rectangle_along(blobs.masks[bi], blobs.boxes_xyxy[bi, :2], v * (1.0 if v @ f0 >= 0 else -1.0))
                        across = False
                if stable and big_enough and not across and not coarse.truncated[bi] and not _blob_shared(blobs, bi, priors, k):
                    tpl = self._start_template(tid, gray, bg, blobs, bi, *start)
                if tpl is None:
                    out.append((coarse.center_px[bi], f, coarse.length_px[bi], coarse.width_px[bi], 0.0,
                                bool(coarse.truncated[bi]), False, bi))  # fmt: skip
                    continue
                c0, f0 = start[0], start[1]  # the pose the template was cut at
            f0 = self._within_slip(f0, priors.velocity_pxps[k], tpl.coarse.width_px)
            atpl = self._body_view(tpl, float(_angle_of(f0)))
            atpl = self._on_learned_ground(atpl, tpl, bg, c0, float(_angle_of(f0)))
            res = self._align(gray, atpl, c0, float(_angle_of(f0)), valid_mask)
            if res is None or res[2] < self.min_score or res[3] < self.min_inliers:
                # lost for now (hidden, or gone): its blobs' pieces must not start new tracks
                lost.append((c0, f0, tpl.coarse.length_px, tpl.coarse.width_px))
                continue
            c, a, score, inliers, truncated = res
            if bg is not None and self._like_background(gray, bg, tpl, c, a):
                continue  # the vehicle has gone and the alignment sits on the plate
            if (inliers < self.occluded_inliers or atpl.on_changed_ground) and not self._agrees(c, a, c0, float(_angle_of(f0)), tpl):
                # a partly hidden vehicle, or one on striped ground (its ground pixels left out), may slide or turn along what pulls it:
                # align again at held headings within the turn the motion allows of the predicted one
                # (the track's last turn rate), and trust it only where the motion allows
                a0 = float(_angle_of(f0))
                res = self._held_angle_align(gray, atpl, tpl, c0, a0, valid_mask)
                if res is None:
                    lost.append((c0, f0, tpl.coarse.length_px, tpl.coarse.width_px))
                    continue
                c, a, score, inliers, truncated = res
                inliers = min(inliers, self.occluded_inliers - 1e-6)  # flagged occluded, teaches nothing
            if any(_same_place(c, tpl.coarse.width_px, r) for r in out):
                continue  # an older track already holds this vehicle: the newer one is a duplicate
            bi = label(c)
            if bi >= 0:
                claimed[bi] = True
            occluded = inliers < self.occluded_inliers
            out.append((c, _unit(a), tpl.coarse.length_px, tpl.coarse.width_px, score, truncated, occluded, bi))
            if score >= self.confident_score and not occluded and not truncated:
                self._learn(tid, tpl, gray, bg, c, a, blobs, bi, priors, k)
        # Claim blobs mostly covered by the found boxes (a merged blob is split by them)
        # or by the predicted boxes of tracks hidden this frame.
        for i in np.flatnonzero(~claimed):
            if _covered_fraction(blobs, i, out + lost) > 0.5:
                claimed[i] = True
        for i in np.flatnonzero(~claimed):
            out.append((coarse.center_px[i], coarse.forward_px[i], coarse.length_px[i], coarse.width_px[i], 0.0,
                        bool(coarse.truncated[i]), False, int(i)))  # fmt: skip
        for tid in list(self._templates):
            if tid not in alive:
                self._retire(tid)
        for tid in list(self._last_area):
            if tid not in alive:
                del self._last_area[tid]
        for tid in list(self._axis_waits):
            if tid not in alive or tid in self._templates:
                del self._axis_waits[tid]
        return _boxes_from_rows(out)

    def _background_gray(self, background: np.ndarray | None) -> np.ndarray | None:
        """The plate in grey, converted once while the same plate array comes with every frame."""
        if background is None:
            return None
        cached = self._bg_gray
        if cached is not None and cached[0] is background:
            return cached[1]
        bg = to_gray(background)
        self._bg_gray = (background, bg)
        return bg

    def _start_template(self, tid, gray, bg, blobs, bi, center, forward, length, width) -> _Template | None:
        """Cut a template for ``tid`` at a coarse pose; None when the blob is too small."""
        L, Wd = float(length), float(width)
        if L < 4 or Wd < 3:
            return None
        # generous borders: the first cut may see only part of the body (shadow, tree), the size estimate needs room
        mx = self.margin_px + int(np.ceil(0.25 * L))
        my = self.margin_px + int(np.ceil(0.25 * Wd))
        w = int(np.ceil(L)) + 2 * mx
        h = int(np.ceil(Wd)) + 2 * my
        w += (w + 1) % 2  # odd sizes: the centre is a pixel centre
        h += (h + 1) % 2
        a = float(_angle_of(forward))
        body = BodyGeometry(np.zeros(2), 0.0, L, Wd, 0)
        probe = _Template(np.zeros((h, w), np.float32), np.ones((h, w), bool), body, ())
        A = probe.affine(center, a)
        self._canvas.need(A, (w, h))
        chip = cv2.warpAffine(gray, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        fg_w, shade = self._foreground_in(blobs, bi, A, (h, w), gray, bg)[:2]
        fg = fg_w >= 0.5
        if fg.sum() < 20:
            return None
        if bg is not None:
            back = cv2.warpAffine(bg, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
            # judged inside the blob: its rim may hold ground the mask took in, which is the plate
            inner = cv2.erode(fg.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            inner = inner if inner.sum() >= 0.3 * fg.sum() else fg
            # and off its cast shadow, a dimmed copy of the plate: where the shadow is much
            # of the blob, its correlation with the plate is the shadow's, not the body's
            lit = inner & ~shade
            if lit.sum() >= 0.3 * inner.sum():
                inner = lit
            if _ncc(chip[inner], back[inner]) > self.max_background_ncc:
                return None  # the blob is the plate itself (light change, ghost, noise): no vehicle to learn
        g = abs(self.mask_grow_px)
        if g:
            op = cv2.dilate if self.mask_grow_px > 0 else cv2.erode
            fg = op(fg.astype(np.uint8), np.ones((2 * g + 1, 2 * g + 1), np.uint8)).astype(bool)
        tpl = _Template(chip, fg, body, self.sigmas, self.align_pixels)
        tpl.chip_heading = np.exp(1j * a)
        self._templates[int(tid)] = tpl
        self._last_area.pop(int(tid), None)
        return tpl

    def rewind(
        self,
        track_id: int,
        history: list[tuple[float, np.ndarray, float]],
        frames: Iterable[tuple[float, object, np.ndarray | None]],
        velocity_pxps: np.ndarray | None = None,
        stop: Callable[[int, np.ndarray], bool] | None = None,
        n_fit: int = 6,
        hold_fit: int = 8,
    ) -> list[tuple[int, np.ndarray, float, float, bool, bool]]:
        """Align a new track's template back over the frames before its first aligned one.

        A track's template is cut only once its blob holds the whole vehicle and keeps
        its size; before that its rows are its blob's rectangle (shadow included), or
        none at all where the detector did not report the vehicle yet (one coming in
        at the edge beside its shadow, a standing one at the first frames). Those
        frames show the same vehicle: the template is aligned on them, newest first,
        from the centre its motion predicts (a straight line in time through the
        ``n_fit`` nearest centres: the track's first aligned ones, then those found here;
        with one, ``velocity_pxps``). Only the centre is aligned: the angle is held at the
        median of the first ``hold_fit`` aligned angles. A new template's first angles
        settle while it learns; a frame aligned
        freely on it inherits that settling, and on a vehicle cut by the edge the part in
        view constrains the angle little. The rewind stops
        at the first frame where the alignment fails, scores below ``confident_score``,
        has fewer than ``occluded_inliers`` while in full view (``min_inliers`` when cut
        by the edge), strays from the prediction (see :meth:`_agrees`), sits on the
        plate, or where ``stop(i, center)`` says another track holds that place. On
        ground alone a template's score can reach ``min_score`` (it is taken over the
        pixels that agree), not the score of the vehicle itself.

        Args:
            track_id: a track with a template (before it is retired).
            history: ``(time_s, center_px (2,), angle_rad)`` of its first aligned rows, oldest first.
            frames: ``(time_s, image, valid_mask)`` of earlier frames, newest first
                (``image`` as for :meth:`fit`).
            velocity_pxps: ``(2,)`` the track's velocity, used while one pose is known.
            stop: called with each frame's index in ``frames`` and the aligned centre.

        Returns:
            ``(i, center_px, angle_rad, score, occluded, truncated)`` per frame aligned,
            ``i`` its index in ``frames``, in the order of ``frames``.
        """
        tpl = self._templates.get(int(track_id))
        if tpl is None or not tpl.levels or not history:
            return []
        poses = [(float(t), np.asarray(c, dtype=np.float64)) for t, c, _ in history[:n_fit]]
        v0 = np.zeros(2) if velocity_pxps is None else np.asarray(velocity_pxps, dtype=np.float64)
        held = float(np.median(np.unwrap([float(h[2]) for h in history[: max(1, hold_fit)]])))
        bg = self._bg_gray[1] if self._bg_gray is not None else None
        keep = self._canvas
        out = []
        try:
            for i, (t, image, valid_mask) in enumerate(frames):
                c_pred = _extrapolate(poses[:n_fit], float(t), v0)
                canvas = _Canvas(image, colour=False)
                self._canvas = canvas
                gray = canvas.gray
                atpl = self._body_view(tpl, held)
                atpl = self._on_learned_ground(atpl, tpl, bg, c_pred, held)
                res = self._align(gray, atpl, c_pred, held, valid_mask, fix_angle=True)
                if res is None or res[2] < self.confident_score or res[3] < self.min_inliers:
                    break
                c, a, score, inliers, truncated = res
                if inliers < self.occluded_inliers and not truncated:
                    break  # partly hidden, or not there: the template's first frames hold no more of it
                if not self._agrees(c, a, c_pred, held, tpl):
                    break
                if bg is not None and self._like_background(gray, bg, tpl, c, a):
                    break
                if stop is not None and stop(i, c):
                    break
                out.append((i, c, a, score, bool(inliers < self.occluded_inliers), bool(truncated)))
                poses.insert(0, (float(t), c))
        finally:
            self._canvas = keep
        return out

    def rotate_template(self, track_id: int) -> None:
        """The tracker turned this track's front around: turn its template with it."""
        tpl = self._templates.get(int(track_id))
        if tpl is not None:
            tpl.rotate_half_turn()

    def body_of(self, track_id: int, angle_rad: float | None = None) -> BodyGeometry | None:
        """The body inside the track's template frame, from every confident frame so far (None: no template).

        ``angle_rad``: the body axis relative to the template frame when known
        (the direction of motion); else it comes from the coverage's moments.
        """
        tid = int(track_id)
        tpl = self._templates.get(tid) or self._retired.get(tid)
        if tpl is None:
            return None
        self._settled = True  # the final estimates: every track's shadow vote is measured on all its frames
        return self._estimate_body(tpl, angle_rad)

    def body_preview(self, track_id: int, every: int = 10) -> BodyGeometry | None:
        """:meth:`body_of` for drawing while frames still come: estimated again only after ``every`` more confident frames.

        It never changes what :meth:`body_of` returns, so an overlay leaves the results as they are.
        """
        tid = int(track_id)
        tpl = self._templates.get(tid) or self._retired.get(tid)
        if tpl is None:
            return None
        cached = self._previews.get(tid)
        if cached is None or tpl.fg_count - cached[0] >= every or tpl.fg_count < cached[0]:
            cached = (tpl.fg_count, self._estimate_body(tpl))
            self._previews[tid] = cached
        return cached[1]

    # -- internals ------------------------------------------------------------

    def _retire(self, tid: int) -> None:
        """Keep only what the size estimate needs of a finished track's template."""
        tpl = self._templates.pop(tid)
        tpl.levels, tpl.sum, tpl._grads = [], None, {}
        self._retired[tid] = tpl

    def _align(self, gray, tpl: _Template, center, angle, valid_mask, fix_angle: bool = False):
        """Inverse-compositional LK over (u, v, angle), or (u, v) at ``angle`` with ``fix_angle``.

        Returns (center, angle, ncc, inlier fraction, truncated).
        """
        H, W = gray.shape
        c = np.array(center, dtype=np.float64)
        a = float(angle)
        srr, scc, sidx = tpl.srr, tpl.scc, tpl.sflat
        wts_prev = np.ones(srr.size)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        radius = 0.5 * max(tpl.w, tpl.h)
        for lev in tpl.levels:
            ok = self._inside(tpl.affine(c, a), tpl, srr, scc, (H, W), valid_mask)
            if ok.sum() < 0.25 * ok.size:
                return None
            for _ in range(self.max_iterations):
                A = tpl.affine(c, a)
                self._canvas.need(A, (tpl.w, tpl.h))
                if lev.sigma > 0:
                    warped = cv2.warpAffine(gray, A, (tpl.w, tpl.h), flags=flags, borderMode=cv2.BORDER_REPLICATE)
                    vals = cv2.GaussianBlur(warped, (0, 0), lev.sigma).ravel()[sidx].astype(np.float64)
                else:
                    # unblurred: sample the alignment's pixels alone instead of the whole window
                    map_u = (A[0, 0] * scc + A[0, 1] * srr + A[0, 2]).astype(np.float32)[None]
                    map_v = (A[1, 0] * scc + A[1, 1] * srr + A[1, 2]).astype(np.float32)[None]
                    vals = cv2.remap(gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float64)
                wn = wts_prev * ok
                sw = max(wn.sum(), 1e-9)
                mu = np.dot(wn, vals) / sw
                vals -= mu
                sd = np.sqrt(np.dot(wn, vals * vals) / sw) + 1e-6
                e = vals / sd - lev.tn
                ae = np.abs(e)
                # Huber weights: 1 inside the threshold, threshold / |e| outside it
                wts = np.minimum(self.huber / np.maximum(ae, 1e-12), 1.0) * ok
                wts_prev = (ae <= self.outlier_cutoff).astype(np.float64)
                rows = lev.sd_t[:2] if fix_angle else lev.sd_t
                try:
                    dp = np.linalg.solve(*_normal_equations(rows, wts, e))
                except np.linalg.LinAlgError:
                    return None
                if fix_angle:
                    dp = np.append(dp, 0.0)
                a = a - dp[2]
                ca, sa = np.cos(a), np.sin(a)
                c = c - np.array([ca * dp[0] - sa * dp[1], sa * dp[0] + ca * dp[1]])
                if not np.all(np.isfinite(c)):
                    return None
                if abs(dp[0]) + abs(dp[1]) + abs(dp[2]) * radius < (self.coarse_tolerance_px if lev.sigma > 0 else self.tolerance_px):
                    break
        scored = self._score(gray, tpl, c, a, valid_mask)
        if scored is None:
            return None
        return (c, a) + scored

    def _score(self, gray, tpl: _Template, c, a: float, valid_mask):
        """NCC, inlier fraction and truncation of ``tpl`` aligned at ``(c, a)`` (None: too little of it in view)."""
        H, W = gray.shape
        rr, cc, idx = tpl.rr, tpl.cc, tpl.flat
        A = tpl.affine(c, a)
        self._canvas.need(A, (tpl.w, tpl.h))
        warped = cv2.warpAffine(gray, A, (tpl.w, tpl.h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        ok = self._inside(A, tpl, rr, cc, (H, W), valid_mask)
        if ok.sum() < 0.25 * ok.size:
            return None
        x = warped.ravel()[idx][ok].astype(np.float64)
        t = tpl.chip.ravel()[idx][ok].astype(np.float64)
        t = (t - t.mean()) / (t.std() + 1e-6)
        inl = np.ones(x.size, bool)
        for _ in range(3):  # normalise on the pixels that agree, so a hidden part does not drag the rest
            xn = (x - x[inl].mean()) / (x[inl].std() + 1e-6)
            inl = np.abs(xn - t) <= self.inlier_threshold
            if inl.sum() < 10:
                return None
        tn = (t[inl] - t[inl].mean()) / (t[inl].std() + 1e-6)
        xi = (x[inl] - x[inl].mean()) / (x[inl].std() + 1e-6)
        ncc = float(np.mean(xi * tn))
        inliers = float(inl.mean() * ok.mean())
        truncated = bool(ok.mean() < 0.999)
        return max(0.0, min(1.0, ncc)), inliers, truncated

    def _within_slip(self, forward: np.ndarray, velocity: np.ndarray, width_px: float) -> np.ndarray:
        """A predicted forward no further than ``max_slip_deg`` from the axis of the track's motion.

        A moving body points along its motion but for its slip angle. Where a partly
        hidden vehicle's alignment drifted (each frame's angle from the last, the
        turn rate frozen while it is hidden), its prediction turns away from the
        way it moves; it is brought back to the slip's bound. Only for a track that
        moves at least its width a second; driving backwards is the same axis.
        """
        v = np.asarray(velocity, dtype=np.float64)
        if float(np.hypot(*v)) < width_px:
            return forward
        m = float(np.arctan2(v[1], v[0]))
        d = float(np.angle(np.exp(1j * (float(_angle_of(forward)) - m))))
        if abs(d) > np.pi / 2:
            m, d = m + np.pi, float(np.angle(-np.exp(1j * d)))
        lim = np.deg2rad(self.max_slip_deg)
        return forward if abs(d) <= lim else _unit(m + np.clip(d, -lim, lim))

    def _held_angle_align(self, gray, atpl: _Template, tpl: _Template, c0, a0: float, valid_mask, steps: int = 2):
        """Align at held angles within ``hidden_max_turn_deg`` of the predicted ``a0``; the best NCC (or None).

        For a vehicle partly mismatched (hidden, or on stripes) whose free
        alignment slid away: the translation is aligned at ``2 * steps + 1``
        angles across the turn the motion allows, and the angle of the best
        score is refined by a parabola through its neighbours and aligned
        again. At a prediction alone the angle would lag a vehicle that
        begins to turn while its template is mismatched (the track's turn
        rate is still that of its straight run).
        """
        span = np.deg2rad(self.hidden_max_turn_deg) * (1.0 - 1e-6)  # the ends inside the gate despite rounding
        turns = np.linspace(-span, span, 2 * steps + 1)

        def usable(r) -> bool:
            return r is not None and r[2] >= self.min_score and r[3] >= self.min_inliers and self._agrees(r[0], r[1], c0, a0, tpl)

        fits = [self._align(gray, atpl, c0, a0 + t, valid_mask, fix_angle=True) for t in turns]
        scores = np.array([r[2] if usable(r) else -np.inf for r in fits])
        i = int(np.argmax(scores))
        if not np.isfinite(scores[i]):
            return None
        best = fits[i]
        if 0 < i < turns.size - 1 and np.all(np.isfinite(scores[i - 1 : i + 2])):
            t = turns[i] + _peak_offset(*scores[i - 1 : i + 2]) * (turns[1] - turns[0])
            refined = self._align(gray, atpl, best[0], a0 + t, valid_mask, fix_angle=True)
            if usable(refined) and refined[2] >= best[2]:
                best = refined
        return best

    def _body_view(self, tpl: _Template, angle: float) -> _Template:
        """The template to align at plate angle ``angle``: itself, or without its cast shadow once the vehicle turned.

        The chip holds the cast shadow where it lay at the chip's heading. As the
        vehicle turns, the shadow (one sun) swings round the body, and its old
        place in the chip pulls the alignment round too (a turning car over-rotates).
        Past ``turned_view_deg`` from that heading, and once the body is known, the
        alignment leaves out the template pixels beyond, or within 2 px of, each body
        side a shadow may lie on, at the chip's heading or at this one: their
        gradients read a shadow the image no longer has there, or miss one it has
        now. The lit sides keep their outline. The sun is the capture's (see
        :meth:`shadow_direction`), else this track's own shadow's; with neither,
        no shadow is known to move and the whole template is aligned.
        Only the unblurred level is aligned: a blurred level spreads the old shadow
        over the body.
        """
        if tpl.fg_count < self.mask_refine_at[0] or tpl.chip_heading == 0:
            return tpl
        h0 = float(np.angle(tpl.chip_heading))
        if abs(float(np.angle(np.exp(1j * (angle - h0))))) <= np.deg2rad(self.turned_view_deg):
            return tpl
        views = tpl.body_view
        if views is None or tpl.fg_count - views[0] >= self.mask_refine_at[0]:
            body = self._estimate_body(tpl)
            views = tpl.body_view = (tpl.fg_count, body, self._shadow_vote(tpl, body), {})
        body = views[1]
        if body.frames == 0:
            return tpl
        sun = self.shadow_direction()
        if sun is None:
            sun = views[2]  # no consensus over the tracks (yet): this track's own shadow
        if sun is None:
            return tpl  # no shadow known to move: the whole template holds
        # (rear, front, left, right) in the body's frame, at the chip's heading or this one
        shaded = [a or b for a, b in zip(_sun_sides(h0 + body.angle_rad, sun), _sun_sides(angle + body.angle_rad, sun))]
        key = tuple(shaded)
        if key not in views[3]:
            rr, cc = np.mgrid[0 : tpl.h, 0 : tpl.w]
            px, py = cc - tpl.cx - body.offset_px[0], rr - tpl.cy - body.offset_px[1]
            ca, sa = np.cos(body.angle_rad), np.sin(body.angle_rad)
            along, across = ca * px + sa * py, -sa * px + ca * py
            reach = 0.5 * body.length_px - 2.0, 0.5 * body.width_px - 2.0
            keep = tpl.mask.copy()
            for side, off in zip(shaded, (-along - reach[0], along - reach[0], -across - reach[1], across - reach[1])):
                if side:
                    keep &= off <= 0
            view = tpl
            if keep.sum() >= 20:
                view = tpl.view(keep, tuple(s for s in tpl.sigmas if s == 0) or (0.0,))
            views[3][key] = view
        return views[3][key]

    def _on_learned_ground(self, view: _Template, tpl: _Template, bg, center, angle: float) -> _Template:
        """The template ``view`` to align at a pose, without its ground pixels whose ground changed.

        A template pixel that showed ground, or the cast shadow on it, over its frames
        (``image = s * background``, ``s`` a shadow's ratio up to a lit ground's, see
        :func:`_ground_like`) holds the ground it was learned on: a plain road's grey.
        Where the vehicle now stands on other ground (a zebra crossing, a stop line,
        a patch), that pixel reads the new ground, and its gradients pull the
        alignment along that ground's edges: a car whose shadow and rim of road slid
        onto a crossing's stripes turned 2 deg off. Such a pixel is left out of this
        frame's alignment, its score and its inliers where the background under it at
        the predicted pose differs from its mean over the learned frames by more than
        ``ground_change`` grey levels (scaled by ``s``: the change the pixel sees).
        Over plain ground a body part as dark as a shadow looks the same (a dark car),
        and is left out too where the new ground lies under it; lighter body parts
        are kept whatever lies under them. The view aligns only the unblurred level
        (a blurred level spreads the new ground over the rest), and the fitter trusts
        it, like a partly hidden vehicle's, only near the motion's prediction. Not
        before the template has ``mask_refine_at[0]`` frames (what ground a pixel
        showed is not known yet).
        """
        if self.ground_change <= 0 or bg is None or tpl.fg_count < self.mask_refine_at[0]:
            return view
        cached = tpl.ground_like
        if cached is None or cached[0] != tpl.fg_count:
            lo = self.shadow_ratio[0]
            like, s, mb = _ground_like(tpl.follow, tpl.fg_count, self.background_tolerance, (lo, 2.0 - self.shadow_ratio[1]))
            cached = tpl.ground_like = (tpl.fg_count, like, s, mb)
        _, like, s, mb = cached
        like = like & view.mask
        if not like.any():
            return view
        A = tpl.affine(center, angle)
        back = cv2.warpAffine(bg, A, (tpl.w, tpl.h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        changed = like & (s * np.abs(back.astype(np.float64) - mb) > self.ground_change)
        if not changed.any():
            return view
        keep = view.mask & ~changed
        if keep.sum() < max(20, 0.25 * view.mask.sum()):
            return view
        out = view.view(keep, tuple(sg for sg in view.sigmas if sg == 0) or (0.0,))  # a blurred level spreads the new ground over the rest
        out.on_changed_ground = True
        return out

    def _agrees(self, c, a, c_pred, a_pred, tpl: _Template) -> bool:
        """Whether an alignment stays near the motion prediction (for a partly hidden vehicle)."""
        da = abs(float(np.angle(np.exp(1j * (a - a_pred)))))
        dc = float(np.linalg.norm(np.asarray(c) - c_pred))
        return da <= np.deg2rad(self.hidden_max_turn_deg) and dc <= 0.25 * tpl.coarse.width_px + 1.0

    def _like_background(self, gray, bg, tpl: _Template, c, a) -> bool:
        """Whether the image under the aligned template looks like the background plate there."""
        A = tpl.affine(c, a)
        rr, cc = tpl.rr, tpl.cc
        self._canvas.need(A, (tpl.w, tpl.h))
        img = cv2.warpAffine(gray, A, (tpl.w, tpl.h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        back = cv2.warpAffine(bg, A, (tpl.w, tpl.h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        x, b = img[rr, cc].astype(np.float64), back[rr, cc].astype(np.float64)
        close = np.abs(x - b) <= self.background_tolerance
        return bool(close.mean() > 0.8 and _ncc(x, b) > self.max_background_ncc)

    @staticmethod
    def _inside(A, tpl, rr, cc, shape, valid_mask) -> np.ndarray:
        H, W = shape
        u = A[0, 0] * cc + A[0, 1] * rr + A[0, 2]
        v = A[1, 0] * cc + A[1, 1] * rr + A[1, 2]
        ok = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        if valid_mask is not None:
            ui = np.clip(np.rint(u).astype(int), 0, W - 1)
            vi = np.clip(np.rint(v).astype(int), 0, H - 1)
            ok &= valid_mask[vi, ui]
        return ok

    def _foreground_in(self, blobs: Blobs, bi: int, A: np.ndarray, shape, gray, bg):
        """Blob ``bi``'s mask in template pixels (float in [0, 1]), with its shadow candidates.

        Returns ``(fg, candidate, ratio, chips)``: ``candidate`` marks pixels that look
        like a cast shadow (see :func:`_shadow_pixels`; None without a background),
        ``ratio`` is their brightness relative to the background, and ``chips`` the
        frame's and the background's colour chips ``(h, w, 3)`` the test read (None
        without a colour frame and background).
        """
        h, w = shape
        u0, v0 = blobs.boxes_xyxy[bi, :2]
        # template (c, r) -> blob-mask pixel (u - u0, v - v0)
        Am = A.copy()
        Am[:, 2] -= [u0, v0]
        fg = cv2.warpAffine(blobs.masks[bi].astype(np.float32), Am, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)  # fmt: skip
        if bg is None:
            return fg, None, None, None
        src_img, src_bg = self._colour if self._colour is not None else (gray, bg)
        self._canvas.need(A, (w, h))
        img = cv2.warpAffine(src_img, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        back = cv2.warpAffine(src_bg, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        cand, ratio = _shadow_pixels(img, back, self.shadow_ratio, _ground_gain(img, back, fg))
        return fg, cand & (fg >= 0.5), ratio, (img, back) if self._colour is not None else None

    def shadow_ratio_estimate(self) -> float | None:
        """The capture's shadow brightness ratio: the sharp peak of the shadow candidates' ratios (None: no clear peak).

        A cast shadow dims the ground by one factor everywhere in a capture (one
        sun, one sky); a dark vehicle's own colour spreads over many ratios.
        """
        h = self._shadow_hist
        total = h.sum()
        if total < self.min_shadow_pixels:
            return None
        # the peak that stands out most above its surroundings (a broad hump of dark paint does not);
        # the surroundings' mean is taken over the ratios a candidate can have: the bins past the
        # bounds are empty by the test, not by the capture, and would make a peak of the bound
        narrow = np.convolve(h, np.ones(3) / 3.0, mode="same")
        lo, hi = self.shadow_ratio
        admitted = ((_SHADOW_BINS >= lo - 0.005) & (_SHADOW_BINS <= hi + 0.005)).astype(np.float64)
        broad = np.convolve(h, np.ones(21), mode="same") / np.maximum(np.convolve(admitted, np.ones(21), mode="same"), 1.0)
        k = int(np.argmax(narrow - broad))
        near = h[max(k - 5, 0) : k + 6].sum()
        if near < self.shadow_peak_share * total:
            return None
        return float(_SHADOW_BINS[k] + 0.005)

    def _learn(self, tid, tpl: _Template, gray, bg, c, a, blobs, bi, priors, k) -> None:
        A = tpl.affine(c, a)
        self._canvas.need(A, (tpl.w, tpl.h))
        if tpl.angle is not None:
            tpl.turned += abs(float(np.angle(np.exp(1j * (a - tpl.angle)))))
        tpl.angle = float(a)
        self._learned += 1
        if tpl.count < self.template_frames:
            chip = cv2.warpAffine(gray, A, (tpl.w, tpl.h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
            tpl.add_appearance(chip)
            tpl.chip_heading += np.exp(1j * a)
        if bi < 0 or _blob_shared(blobs, bi, priors, k):
            return
        if bool(blobs.touches_edge[bi]):
            return
        tpl.seen += 1
        if tpl.fg_count >= self.size_frames and tpl.seen % self.size_every:
            return  # enough frames for the size: sample the rest sparsely
        fg, cand, ratio, chips = self._foreground_in(blobs, bi, A, (tpl.h, tpl.w), gray, bg)
        tpl.fg_sum += fg
        tpl.fg_count += 1
        tpl.heading_sum += np.exp(1j * a)
        if tpl.start is None:
            tpl.start = np.array(c, dtype=np.float64)
        tpl.travel = max(tpl.travel, float(np.hypot(*(np.asarray(c) - tpl.start))))
        if bg is not None:
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            im = cv2.warpAffine(gray, A, (tpl.w, tpl.h), flags=flags, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
            bk = cv2.warpAffine(bg, A, (tpl.w, tpl.h), flags=flags, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
            tpl.follow += np.stack([im, bk, im * im, bk * bk, im * bk])
            if chips is not None:  # the colour chips the shadow test warped
                if tpl.colour_sum is None:
                    tpl.colour_sum = np.zeros((6, tpl.h, tpl.w), np.float64)
                for c in range(3):
                    tpl.colour_sum[c] += chips[0][..., c]
                    tpl.colour_sum[3 + c] += chips[1][..., c]
        if cand is not None:
            tpl.cand_sum += cand
            tpl.ratio_sum += np.where(cand, ratio, 0.0)
            self._shadow_hist += np.histogram(ratio[cand], bins=np.append(_SHADOW_BINS, _SHADOW_BINS[-1] + 0.01))[0]
        if tpl.fg_count in self.mask_refine_at:
            self._refine_mask(tpl)

    def _refine_mask(self, tpl: _Template, keep_at_least: float = 0.5) -> None:
        """Leave the ground out of a template: the pixels that follow the ground sliding under it, and its cast shadow.

        They were in the first blob masks, but they do not move with the vehicle: on
        textured ground (stripes, patches) they pull the alignment along the road.
        Skipped when less than ``keep_at_least`` of the mask would remain.
        """
        ground = _follows_ground(tpl.follow, tpl.fg_count, self.min_ground_std, self.min_ground_corr)
        mask = tpl.mask & ~ground
        if mask.sum() >= keep_at_least * tpl.mask.sum() and mask.sum() >= 20:
            tpl.mask = mask
            tpl._build()
            tpl.body_view = None

    def _estimate_body(self, tpl: _Template, angle_rad: float | None = None, sun_known: bool = True) -> BodyGeometry:
        """The body in the template frame from its maps; ``sun_known=False``: the capture's sun left aside (every side may hold a shadow)."""
        if tpl.fg_count < 1:
            return tpl.coarse
        coverage, shadow = self._shadow_maps(tpl)
        if tpl.turned > np.deg2rad(self.max_shadow_turn_deg):
            # the sun went round the body as it turned: its shadow is no band on one side, and
            # the masks' mean already leaves it out where it lay less than half of the time
            shadow = None
        sides = (True, True, True, True)
        sun = self.shadow_direction() if sun_known else None
        if shadow is not None and sun is not None and tpl.heading_sum != 0:
            # the capture's one sun: a shadow can only lie on the sides facing away from it
            # (in the template's mean heading over the frames of its map: a vehicle may turn)
            sides = _sun_sides(float(np.angle(tpl.heading_sum)), sun)
        coverage = np.where(_follows_ground(tpl.follow, tpl.fg_count, self.min_ground_std, self.min_ground_corr), 0.0, coverage)
        if angle_rad is None:
            # a vehicle that stood: no motion told its masks from the ground, the mean image still does
            shadowy = tpl.cand_sum >= 0.3 * tpl.fg_count
            coverage = np.where(_deviant(tpl.follow, tpl.fg_count, coverage, colour=tpl.colour_sum) & ~shadowy, np.maximum(coverage, 1.0), coverage)
        # the masks reach past the body over plain ground (grown by morphology): a shadow band may start behind that rim
        rim = self._rim(tpl, coverage) if shadow is not None else None
        # the image's edge is searched as far from the map's edge as half the masks may grow past the body;
        # over ground that slid under it the rim is known: the image's edge lies no further inside it than the edge's blur
        moved = self._moved(tpl)
        blur = max(1.5, 0.25 * self.edge_slack_px) if moved else None
        motion = None
        if moved:
            # what held still while textured ground slid under it is body, what followed that ground is not
            still = _holds_still(tpl.follow, tpl.fg_count, 2.0 * self.min_ground_std, margin=2.0)
            motion = (still, _follows_ground(tpl.follow, tpl.fg_count, self.min_ground_std, self.min_ground_corr))
        body = body_from_coverage(coverage, angle_rad, tpl.chip, search_px=max(4.0, 0.5 * self.edge_slack_px), shadow=shadow,
                                  shadow_sides=sides, edge_slack_px=self.edge_slack_px, rim=rim, edge_blur_px=blur, stood=not moved,
                                  motion=motion, step_px=self.map_step_px, colour=self._mean_colour(tpl))  # fmt: skip
        if body is None:
            return tpl.coarse
        return BodyGeometry(body.offset_px - [tpl.cx, tpl.cy], body.angle_rad, body.length_px, body.width_px, tpl.fg_count)

    @staticmethod
    def _mean_colour(tpl: _Template) -> np.ndarray | None:
        """``(h, w, 3)`` the frames' mean colour under the template over its map's frames (None: grey frames)."""
        if tpl.colour_sum is None or tpl.fg_count < 1:
            return None
        return np.moveaxis(tpl.colour_sum[:3], 0, -1) / tpl.fg_count

    def _shadow_maps(self, tpl: _Template) -> tuple[np.ndarray, np.ndarray | None]:
        """A template's coverage map and its shadow-like pixels attached to the outside (None: no shadow ratio yet)."""
        coverage = tpl.fg_sum / max(tpl.fg_count, 1)
        k = self.shadow_ratio_estimate()
        if k is None:
            return coverage, None
        often = tpl.cand_sum >= 0.3 * tpl.fg_count
        mean_ratio = tpl.ratio_sum / np.maximum(tpl.cand_sum, 1.0)
        # penumbra pixels are lighter than the umbra: the band reaches further up than down
        hi = max(k + 2.0 * self.shadow_band, 1.0 - self.shadow_band)
        shadow = often & (mean_ratio >= k - self.shadow_band) & (mean_ratio <= hi)
        outside = coverage < 0.5
        if self.edge_slack_px > 4.0:  # the mask reaches past the shadow's soft outer edge: the outside starts there
            g = 2 * int(round(self.edge_slack_px - 4.0)) + 1
            outside = cv2.dilate(outside.astype(np.uint8), np.ones((g, g), np.uint8)).astype(bool)
        # lighter than the umbra is penumbra, a thin rim where the shadow meets the lit ground;
        # deeper inside, a part that light is a body darker than the ground (paint, a bonnet)
        light = shadow & (mean_ratio > k + self.shadow_band)
        r = 2 * int(round(self.penumbra_px)) + 1
        rim_band = cv2.dilate(outside.astype(np.uint8), np.ones((r, r), np.uint8)).astype(bool)
        shadow &= ~light | rim_band
        # a dark body part (a windscreen) that stayed put while textured ground slid under it is no shadow
        shadow &= ~_holds_still(tpl.follow, tpl.fg_count, 3.0 * self.min_ground_std)
        return coverage, _attached_to_outside(shadow, outside | self._rim(tpl, coverage))

    def _rim_depth_px(self) -> float:
        """How deep inside a coverage map's edge its plain-ground rim is looked for (the masks' slack plus 4 px)."""
        return self.edge_slack_px + 4.0

    def _moved(self, tpl: _Template) -> bool:
        """Whether the template moved at least the rim's depth over the frames of its map: the ground slid under it."""
        return tpl.travel >= self._rim_depth_px()

    def _rim(self, tpl: _Template, coverage: np.ndarray) -> np.ndarray:
        """The plain-ground rim of a template's coverage map (see :func:`_ground_rim`), ``(h, w)`` bool.

        Only for a template that moved (:meth:`_moved`): the ground then slid under the
        rim, and a pixel whose mean is the ground's is ground. A standing vehicle's map
        edge can be paint that matches the ground.
        """
        if not self._moved(tpl):
            return np.zeros(coverage.shape, bool)
        return _ground_rim(tpl.follow, tpl.fg_count, coverage, self._rim_depth_px(), colour=tpl.colour_sum)

    def _shadow_vote(self, tpl: _Template, body: BodyGeometry | None = None) -> np.ndarray | None:
        """Unit plate vector from one track's body towards its cast shadow (see :func:`shadow_band_direction`).

        Read off the mean image over the mean background under the template
        (the ground's gain divided out) over the frames of its map; where no band
        is deep enough, from the shadow's excess beyond the outline (see
        :func:`_shadow_excess`). None: no shadow ratio known yet, or no shadow beyond the body.
        ``body``: the body just estimated on these maps, if any; while frames come, the one
        the template's turned view holds serves as well (the band begins beyond its sides),
        else the body is estimated without the capture's sun (which these votes decide).
        """
        if tpl.heading_sum == 0 or tpl.fg_count < 5:
            return None
        k = self.shadow_ratio_estimate()
        if k is None:
            return None
        n = tpl.fg_count
        cached = tpl.vote
        # while frames come, measured again once the maps have a quarter more frames (at least 10)
        fresh = cached is not None and cached[1] == k and (n == cached[0] or (not self._settled and n < cached[0] + max(10, cached[0] // 4)))
        if fresh:
            return cached[2]
        view = tpl.body_view
        if body is None and not self._settled and view is not None and view[0] >= 0.8 * n and view[1].frames > 0:
            body = view[1]
        if body is None:
            moved = self._moved(tpl)
            if not moved and not self._settled:
                return None  # a standing body's axis needs its mirror line (costly): it votes on the final estimates
            body = self._estimate_body(tpl, 0.0 if moved else None, sun_known=False)
        coverage = tpl.fg_sum / n
        si, sb = tpl.follow[0] / n, tpl.follow[1] / n
        gain = _ground_gain(si, sb, coverage)
        ratio = si / np.maximum(gain * sb, 4.0)
        found = None if body.frames == 0 else shadow_band_direction(ratio, body, (tpl.cx, tpl.cy), k, self.shadow_band, self._band_rim_px)
        if found is not None:
            vx, vy = found[0]
        else:
            # no band deep enough to slant (a small car on a coarse plate): the excess of the shadow the masks
            # took in over each side's opposite, along the body's axes only
            coverage, shadow = self._shadow_maps(tpl)
            ex = None if shadow is None else _shadow_excess(coverage >= 0.5, shadow, int(round(self.edge_slack_px)))
            vx, vy = (0.0, 0.0) if ex is None else (ex[1] - ex[0], ex[3] - ex[2])
            if np.hypot(vx, vy) < 1.0:
                tpl.vote = (n, k, None, False)
                return None
        ca, sa = np.cos(np.angle(tpl.heading_sum)), np.sin(np.angle(tpl.heading_sum))
        v = np.array([ca * vx - sa * vy, sa * vx + ca * vy])
        tpl.vote = (n, k, v / np.linalg.norm(v), found is not None)
        return tpl.vote[2]

    def shadow_direction(self, min_tracks: int = 2, min_agreement: float = 0.6) -> np.ndarray | None:
        """Unit plate vector from a vehicle towards its cast shadow, voted over every track (None: no consensus).

        Each track with a shadow beyond its outline votes with the direction its
        shadow's band slants to (see :func:`shadow_band_direction`), or, where no band
        is deep enough, with its shadow's excess along its axes (see
        :func:`_shadow_excess`); once ``min_tracks`` bands slant, only those vote. The
        sun is one for the whole capture, so the votes agree where they are shadows,
        and a vehicle's own dark paint, which may lie on any side, does not carry the
        vote. At least ``min_tracks`` tracks must vote. Where all their votes
        disagree, those of the tracks that moved decide, one of them enough: the
        ground slid under those, so what held still was body (see
        :func:`_holds_still`), while a standing dark car's shadow-like paint reaches
        across its body and its vote may point anywhere. Where they agree, the votes
        more than 30 degrees off their mean leave it (if at least half of them, and
        two, stay).
        """
        if self._sun[0] == self._learned:
            return self._sun[1]
        moving, standing, slanted = [], [], []
        voters = [t for t in list(self._templates.values()) + list(self._retired.values())
                  if t.fg_count >= 5 and t.turned <= np.deg2rad(self.max_shadow_turn_deg)]  # fmt: skip
        if self.shadow_ratio_estimate() is not None and len(voters) >= min_tracks:
            for tpl in voters:
                v = self._shadow_vote(tpl)
                if v is not None:
                    moved = self._moved(tpl)
                    (moving if moved else standing).append(v)
                    if tpl.vote[3]:
                        slanted.append((v, moved))
        if len(slanted) >= min_tracks:
            # enough bands slant to give the sun off the bodies' axes: the excess votes, snapped to them, stay out
            moving, standing = [v for v, m in slanted if m], [v for v, m in slanted if not m]
        sun = None
        if len(moving) + len(standing) >= min_tracks:
            # where all the votes disagree, those of the tracks that moved decide
            for votes in (moving + standing, moving):
                mean = np.mean(votes, axis=0) if votes else np.zeros(2)
                if np.linalg.norm(mean) >= min_agreement:
                    sun = mean / np.linalg.norm(mean)
                    # a vote far off the consensus (a body whose outline was misjudged) leaves it
                    near = [v for v in votes if v @ sun >= np.cos(np.deg2rad(30.0))]
                    if len(near) >= max(2, len(votes) // 2):
                        mean = np.mean(near, axis=0)
                        sun = mean / np.linalg.norm(mean)
                    break
        self._sun = (self._learned, sun)
        return sun


def shadow_band_direction(
    ratio: np.ndarray, body: BodyGeometry, centre: tuple[float, float], k: float, band: float, rim_px: float = 3.0,
    step: float = 0.5, min_depth_px: float = 2.0,
) -> tuple[np.ndarray, float] | None:
    """Direction from a body towards its cast shadow, from the slant of the shadow's band beyond the body.

    The shadow of a box-shaped body on flat ground is the body's footprint swept
    along the sun's offset ``d`` (its convex hull with the footprint moved by ``d``).
    Beyond a side of the footprint, the band it leaves at lateral depth ``t``
    (``0 < t < d_lat``) reaches from one end's corner, moved ``t d_lon / d_lat``
    along, to the other end moved the whole ``d_lon``: the band's midpoint drifts
    along the body by ``d_lon / (2 d_lat)`` per unit of depth, whatever the body's
    length, its height and where exactly its ends are. The same holds beyond an end
    with the roles swapped. So the direction of ``d`` is read off the drift of the
    deepest band's midpoint (the band counted from 1.5 px off the body, its drift
    fitted from 2.5 px, past the body's own blurred edge): a dark part of the body
    left outside it (a windscreen at a truck's nose) adds depth at an end but no
    drift, and an error in where an end lies moves every midpoint alike.

    A line counts when at least half the body's extent on it is shadow (soft: 1 at
    the ratio ``k + band``, 0 at ``1 - band``; nothing darker than ``k - 2 band``,
    which no shadow of this capture is, and only what joins the body's outline), and
    the band is the run of such lines from the body.

    Args:
        ratio: ``(h, w)`` mean image over mean background (the ground's gain divided out).
        body: the body in the map's frame, its centre at ``centre + body.offset_px`` (column, row).
        k: the capture's shadow ratio; band: the half-width of its shadow band.
        rim_px: the width of the band's soft outer rim (the penumbra): the lines there are not fitted
            (at most the outer quarter of the band's lines).
        step: sampling step along the lines, pixels.
        min_depth_px: the least depth of a band that gives a direction (and the least depth fitted).
    Returns:
        ``(unit (2,) direction in the map's pixel frame (column, row), the band's depth in px)``,
        or None when no band of that depth is found.
    """
    r = np.asarray(ratio, np.float64)
    mc, mr = centre[0] + float(body.offset_px[0]), centre[1] + float(body.offset_px[1])
    ca, sa = np.cos(body.angle_rad), np.sin(body.angle_rad)
    length, width = float(body.length_px), float(body.width_px)
    if length < 4 or width < 4:
        return None
    x0, x1, y0, y1 = -0.5 * length, 0.5 * length, -0.5 * width, 0.5 * width
    # shadow membership, only what joins the body's outline
    s = np.clip((1.0 - band - r) / max((1.0 - band) - (k + band), 1e-6), 0.0, 1.0)
    s[r < k - 2.0 * band] = 0.0
    rc, cc_all = np.indices(r.shape)
    pa, pc = ca * (cc_all - mc) + sa * (rc - mr), -sa * (cc_all - mc) + ca * (rc - mr)
    inside = (pa >= x0) & (pa <= x1) & (pc >= y0) & (pc <= y1)
    ring = (pa >= x0 - 2) & (pa <= x1 + 2) & (pc >= y0 - 2) & (pc <= y1 + 2) & ~inside
    dark = (s >= 0.5) & ~inside
    _, dl = cv2.connectedComponents(dark.astype(np.uint8), connectivity=4)
    touch = np.unique(dl[ring & dark])
    joined = cv2.dilate(np.isin(dl, touch[touch > 0]).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    s = np.where(joined & ~inside, s, 0.0).astype(np.float32)
    reach = 0.5 * max(length, width)
    xs = np.arange(x0 - reach, x1 + reach + step, step)
    ys = np.arange(y0 - reach, y1 + reach + step, step)
    X, Y = np.meshgrid(xs, ys)
    mapx = (mc + ca * X - sa * Y).astype(np.float32)
    mapy = (mr + sa * X + ca * Y).astype(np.float32)
    a = cv2.remap(s, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    best = None
    # (lines across the band, positions along each line, where the body's edge is, which way is outward, axis)
    for lines_t, pos, edge, sign, extent, side in (
        (ys, xs, y1, +1, length, True), (ys, xs, y0, -1, length, True),
        (xs, ys, x1, +1, width, False), (xs, ys, x0, -1, width, False),
    ):  # fmt: skip
        depth = sign * (lines_t - edge)
        order = np.argsort(depth)
        sel = order[depth[order] >= 1.5]
        prof = a[sel] if side else a[:, sel].T  # (lines, positions)
        mass = prof.sum(axis=1) * step
        on = mass >= 0.5 * extent
        run = int(np.argmin(on)) if not on.all() else on.size
        if run * step < min_depth_px:
            continue
        # the band's outer rim (the penumbra, where its corners fade first) and the lines the body's own
        # blurred edge reaches into are left out of the fit
        rim = min(rim_px, 0.25 * run * step)  # a shallow band keeps three quarters of its lines
        use = np.arange(max(int(round(min_depth_px / step)), run - int(round(rim / step))))
        use = use[depth[sel[use]] >= 2.5]
        if use.size < 3:
            continue
        t = depth[sel[use]]
        mid = (prof[use] * pos[None, :]).sum(axis=1) / np.maximum(prof[use].sum(axis=1), 1e-9)
        drift = float(np.polyfit(t, mid, 1)[0])
        d = (run * step + 1.5, drift, sign, side)
        if best is None or d[0] > best[0]:
            best = d
    if best is None:
        return None
    deep, drift, sign, side = best
    v_body = np.array([2.0 * drift, float(sign)]) if side else np.array([float(sign), 2.0 * drift])
    v = np.array([ca * v_body[0] - sa * v_body[1], sa * v_body[0] + ca * v_body[1]])
    return v / np.linalg.norm(v), float(deep)


def _sun_sides(heading_rad: float, sun: np.ndarray, min_share: float = 0.15) -> tuple[bool, bool, bool, bool]:
    """The sides of a frame at plate angle ``heading_rad`` a cast shadow may lie on: (low x, high x, low y, high y).

    ``sun`` is the unit plate vector from a vehicle towards its shadow; a side counts
    when that vector leans towards it by more than ``min_share``.
    """
    ca, sa = np.cos(heading_rad), np.sin(heading_rad)
    dx, dy = ca * sun[0] + sa * sun[1], -sa * sun[0] + ca * sun[1]
    return (bool(dx < -min_share), bool(dx > min_share), bool(dy < -min_share), bool(dy > min_share))


def _shadow_excess(core: np.ndarray, shadow: np.ndarray, skip: int = 4, lead: np.ndarray | None = None) -> tuple[float, float, float, float] | None:
    """Depth of the shadow band beyond what the opposite side shows, per side (low column, high column, low row, high row).

    See :func:`_trim_cast_shadow`. None when the map covers too little.
    """
    rows = np.flatnonzero(core.any(axis=1))
    cols = np.flatnonzero(core.any(axis=0))
    if rows.size < 4 or cols.size < 4:
        return None
    out = []
    for axis in (0, 1):
        c, sh = (core, shadow) if axis == 0 else (core.T, shadow.T)
        ld = None if lead is None else (lead if axis == 0 else lead.T)
        lines = _central(rows if axis == 0 else cols)
        first, last = _extent(c[lines])
        lsub = None if ld is None else ld[lines]
        lo = _edge_runs(sh[lines], first, last, skip, lsub).astype(np.float64)
        hi = _edge_runs(sh[lines], first, last, skip, lsub, reverse=True).astype(np.float64)
        d_lo, d_hi = float(np.median(lo)), float(np.median(hi))
        out += [max(d_lo - d_hi, 0.0), max(d_hi - d_lo, 0.0)]
    return tuple(out)


def _central(idx: np.ndarray) -> np.ndarray:
    """The central half of a sorted index range."""
    span = idx[-1] - idx[0]
    return idx[np.abs(idx - 0.5 * (idx[0] + idx[-1])) <= 0.25 * span]


def _trim_cast_shadow(
    coverage: np.ndarray, shadow: np.ndarray, skip: int = 4, sides: tuple[bool, bool, bool, bool] = (True, True, True, True),
    lead: np.ndarray | None = None,
) -> tuple[np.ndarray, tuple[bool, bool, bool, bool]]:
    """Remove a cast shadow from one end and one side of a body's coverage map.

    ``shadow`` marks shadow-like pixels (see :meth:`OrientedBoxFitter._shadow_maps`).
    The sun casts a vehicle's shadow beyond its outline on at most one end and one
    side; a dark rim of the body itself looks alike on every side. So on each of the
    four sides the depth of the shadow-like band inward from the coverage edge is
    measured (median over the central half of the lines), and only the excess over
    the opposite side's depth is shadow (:func:`_shadow_excess`): it is cut from the
    map on that side, line by line, no deeper than that line's own band.

    Args:
        coverage: ``(h, w)`` soft foreground map in the body-aligned template frame
            (columns along the body, rows across).
        shadow: ``(h, w)`` bool.
        skip: a shadow band may start, and may pause, this many samples inside the
            coverage edge (a blurred or grown mask edge, pixels a frame's test missed).
            No cut goes deeper than 30 % of the map's extent on its axis (a dark body
            that looks like shadow end to end is not cut away).
        sides: which sides may hold a shadow (low column, high column, low row, high
            row), e.g. those facing away from the capture's sun.
        lead: ``(h, w)`` bool, plain ground at the map's edge: a band may begin
            ``skip`` samples behind it (and is cut with it).
    Returns:
        ``(coverage, trimmed)``: the map with the shadow bands cleared, and which
        sides were cut, in the same order.
    """
    cov = np.asarray(coverage, dtype=np.float64).copy()
    core = cov >= 0.5
    excess = _shadow_excess(core, shadow, skip, lead)
    if excess is None:
        return cov, (False, False, False, False)
    trimmed = [False, False, False, False]
    for axis in (0, 1):  # 0: along the rows (column ends), 1: along the columns (row sides)
        c, sh = (core, shadow) if axis == 0 else (core.T, shadow.T)
        ld = None if lead is None else (lead if axis == 0 else lead.T)
        target = cov if axis == 0 else cov.T  # a view: writes go to cov
        extent = np.flatnonzero(c.any(axis=0))
        cap = 0.3 * (extent[-1] - extent[0] + 1) if extent.size else 0.0
        first, last = _extent(c)
        for side in (0, 1):
            depth = int(round(min(excess[2 * axis + side], cap)))
            if depth < 1 or not sides[2 * axis + side]:
                continue
            trimmed[2 * axis + side] = True
            cut = np.minimum(_edge_runs(sh, first, last, skip, ld, reverse=bool(side)), depth)
            col = np.arange(c.shape[1])[None, :]
            # each line's band is cleared from the map's edge inwards (nothing on a line without a cut)
            clear = (col < (first + cut)[:, None]) if side == 0 else (col > (last - cut)[:, None])
            target[clear & (cut > 0)[:, None]] = 0.0
    return cov, tuple(trimmed)


def _extent(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last True column of each row of a bool ``(n, L)`` array (``(0, -1)`` for an empty row)."""
    has = lines.any(axis=1)
    first = np.where(has, np.argmax(lines, axis=1), 0)
    last = np.where(has, lines.shape[1] - 1 - np.argmax(lines[:, ::-1], axis=1), -1)
    return first, last


def _edge_runs(
    lines: np.ndarray, first: np.ndarray, last: np.ndarray, skip: int, lead: np.ndarray | None = None, reverse: bool = False
) -> np.ndarray:
    """Depth of the run of True from the start of each row's part ``first[i]..last[i]`` of ``lines``, all rows at once.

    The run may begin up to ``skip`` samples in (a blurred or grown mask edge), or
    that far behind a leading run of ``lead`` (plain ground the mask grew over), and
    bridge gaps of up to ``skip`` samples (pixels the per-frame test missed). With
    ``reverse`` each part is read from its end.

    Args:
        lines: ``(n, L)`` bool; lead: ``(n, L)`` bool or None, cut the same way.
        first, last: ``(n,)`` column ranges (an empty range gives 0).

    Returns:
        ``(n,)`` int depths.
    """
    n, L = lines.shape
    length = np.maximum(last - first + 1, 0)
    if n == 0 or length.max() == 0:
        return np.zeros(n, np.int64)
    j = np.arange(int(length.max()) + skip + 2)  # every line ends in more than skip False samples
    cols = (last[:, None] - j[None, :]) if reverse else (first[:, None] + j[None, :])
    seg = (j[None, :] < length[:, None]) & lines[np.arange(n)[:, None], np.clip(cols, 0, L - 1)]
    start = skip if lead is None else skip + _edge_runs(lead, first, last, skip, None, reverse)
    has = seg.any(axis=1)
    first_on = np.argmax(seg, axis=1)
    # the last True at or before each sample; the run ends at the first gap of more than skip samples
    last_on = np.maximum.accumulate(np.where(seg, j[None, :], -1), axis=1)
    gap = (j[None, :] - last_on >= skip + 1) & (j[None, :] > first_on[:, None])
    end = last_on[np.arange(n), np.argmax(gap, axis=1)] + 1
    return np.where(has & (first_on <= start), end, 0).astype(np.int64)


def _attached_to_outside(shadow: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """The pixels of ``shadow`` reachable from ``outside`` through shadow pixels (4-connected).

    A cast shadow lies on the ground next to the body; a dark part of the body
    that looks like shadow (a window, a dark roof panel) is enclosed by body pixels.
    """
    region = (shadow | outside).astype(np.uint8)
    n, lab = cv2.connectedComponents(region, connectivity=4)
    if n < 2:
        return np.zeros(shadow.shape, bool)
    touch = np.zeros(n, bool)
    touch[np.unique(lab[outside])] = True
    touch[0] = False
    return shadow & touch[lab]


def _moments(sums: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel means of image and background, their variances and covariance over ``n`` frames, from ``(5, h, w)`` sums."""
    si, sb, sii, sbb, sib = sums / n
    return si, sb, np.maximum(sii - si * si, 0.0), np.maximum(sbb - sb * sb, 0.0), sib - si * sb


def _follows_ground(sums: np.ndarray, n: int, min_std: float, min_corr: float) -> np.ndarray:
    """Template pixels whose brightness follows the ground passing under them: ground or cast shadow, not body.

    A moving vehicle carries its body's appearance along (constant in the template
    frame) while the ground slides under it; a cast shadow only scales that ground
    (``image = k * background``), so its pixels correlate in time with the background
    plate under them. Only pixels whose background varied by at least ``min_std``
    grey levels over the frames can tell (a standing vehicle, a flat road: none).
    A pixel counts when it correlates by at least ``min_corr`` and its regression
    slope on the background is the pixel's mean ratio to the background within 35 %
    (what ``image = k * background`` implies; a body pixel's slope is about 0), or
    when it correlates strongly (``(1 + min_corr) / 2 + 0.1``) whatever the slope
    (a penumbra, a shadow edge sliding by under compression noise).

    Args:
        sums: ``(5, h, w)`` per-pixel sums over ``n`` frames of image, background,
            image², background², image·background.
        n: number of frames summed.
    Returns:
        ``(h, w)`` bool.
    """
    if n < 5:
        return np.zeros(sums.shape[1:], bool)
    si, sb, var_i, var_b, cov = _moments(sums, n)
    corr = cov / np.sqrt(var_i * var_b + 1e-9)
    # image = k * background: the regression slope equals the mean ratio (a body's slope is about 0)
    slope = cov / np.maximum(var_b, 1e-9)
    ratio = si / np.maximum(sb, 1.0)
    scaled = (corr >= min_corr) & (np.abs(slope - ratio) <= 0.35 * ratio)
    return (var_b >= min_std**2) & (scaled | (corr >= 0.5 * (1.0 + min_corr) + 0.1))


def _ground_like(sums: np.ndarray, n: int, tolerance: float, ratios: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Template pixels whose brightness was a fixed share of the ground's under them: ground, or shadow on it.

    Fits ``image = s * background`` through the origin over the ``n`` frames; a
    pixel is ground-like where ``s`` lies within ``ratios`` (a shadow's ratio up to
    a lit ground's) and the fit's residual is within ``tolerance`` grey levels (rms).
    Over plain ground a body part of such a brightness passes too (nothing tells
    them apart there); over ground that varied, only ground and shadow do.

    Args:
        sums: ``(5, h, w)`` per-pixel sums over ``n`` frames (see :func:`_follows_ground`).
    Returns:
        ``(like, s, mean_background)``, each ``(h, w)``.
    """
    si, sb, sii, sbb, sib = sums / max(n, 1)
    s = sib / np.maximum(sbb, 1e-9)
    residual = np.maximum(sii - s * sib, 0.0)  # mean of (i - s b)^2 at the least-squares s
    like = (s >= ratios[0]) & (s <= ratios[1]) & (residual <= tolerance**2)
    return like, s, sb


def _holds_still(sums: np.ndarray, n: int, min_swing: float, margin: float = 1.5) -> np.ndarray:
    """Template pixels that stayed far steadier than a cast shadow on the ground passing under them: body.

    A cast shadow scales the ground (``image = r * background``, ``r`` the pixel's
    mean ratio), so over the frames its brightness varies ``r`` times as much as the
    background under it, plus what compression noise adds (the variance of a scaled
    copy does not depend on how well the two are registered). A dark body part of
    the same ratio (a windscreen, dark paint) keeps its own appearance: where the
    ground under it varied (stripes, patches sliding by), it varies less than
    ``r / margin`` times the background's std. Only where a shadow would have swung
    by at least ``min_swing`` grey levels (std) can the two be told apart from
    compression noise, which flattens faint texture in dark areas; elsewhere no pixel passes.

    Args:
        sums: ``(5, h, w)`` per-pixel sums over ``n`` frames (see :func:`_follows_ground`).
    Returns:
        ``(h, w)`` bool.
    """
    if n < 5:
        return np.zeros(sums.shape[1:], bool)
    si, sb, var_i, var_b, _ = _moments(sums, n)
    r = si / np.maximum(sb, 1.0)
    swing = r * r * var_b
    return (swing >= min_swing**2) & (var_i * margin**2 < swing)


def _departure(sums: np.ndarray, n: int, coverage: np.ndarray, factor: float, floor: float, colour: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
    """Per-pixel departure of the mean image from the ground-gained mean background, and the ground's own level.

    ``dev = |mean image - gain * mean background| / (gain * mean background)``;
    the level is ``factor`` times its median over the pixels well outside the map
    (at least ``floor``). None when too few pixels lie outside. With ``colour``
    (``(6, h, w)`` sums over the same frames of the frame's three channels, then the
    background's), ``dev`` is the largest of the grey and the per-channel departures
    (each channel with its own gain): a paint as bright as the ground but of another
    hue departs from it.
    """
    if n < 1:
        return None
    si, sb = sums[0] / n, sums[1] / n
    far = coverage < 0.02
    if far.sum() < 50:
        return None
    gain = _ground_gain(si, sb, coverage)
    dev = np.abs(si - gain * sb) / np.maximum(gain * sb, 4.0)
    if colour is not None:
        # paint the grey of the ground may still differ in hue: the largest channel's departure
        for c in range(3):
            ci, cb = colour[c] / n, colour[3 + c] / n
            g = _ground_gain(ci, cb, coverage)
            dev = np.maximum(dev, np.abs(ci - g * cb) / np.maximum(g * cb, 4.0))
    return dev, max(floor, factor * float(np.median(dev[far])))


def _ground_rim(sums: np.ndarray, n: int, coverage: np.ndarray, depth_px: float, factor: float = 4.0, floor: float = 0.08, colour: np.ndarray | None = None) -> np.ndarray:
    """Pixels of the map within ``depth_px`` of its edge whose mean image is the ground's, reachable from outside through such pixels.

    Over many frames the mean image of plain ground (sliding under a moving
    vehicle or not) is the gained background; a body's paint, or its shadow,
    departs from it, in grey or, with ``colour`` (see :func:`_departure`), in any
    channel. ``(h, w)`` bool.
    """
    got = _departure(sums, n, coverage, factor, floor, colour)
    core = (coverage >= 0.5).astype(np.uint8)
    if got is None or core.sum() < 3:
        return np.zeros(coverage.shape, bool)
    dev, level = got
    near = cv2.distanceTransform(core, cv2.DIST_L2, 3) <= depth_px
    return _attached_to_outside((dev <= level) & near & core.astype(bool), coverage < 0.5)


def _deviant(sums: np.ndarray, n: int, coverage: np.ndarray, factor: float = 4.0, floor: float = 0.08, colour: np.ndarray | None = None) -> np.ndarray:
    """Pixels of a template where the mean image departs from the mean background, inside the coverage map's hull.

    The mean over ``n`` frames is far less noisy than any one frame's difference: a
    vehicle whose paint is close to the ground (the masks miss parts of it in most
    frames) still stands out there. The ground's own departure (texture the plate
    renders differently, a residual misregistration) is measured on the pixels well
    outside the map; a pixel is deviant above ``factor`` times its median (at least
    ``floor``, relative to the ground-gained background). Thin lines are opened away,
    and only what lies inside the convex hull of the map's core (coverage >= 0.5) is
    returned (``(h, w)`` bool): holes and bays of a body seen from above, never growth.

    Args:
        sums: ``(5, h, w)`` per-pixel sums of image, background, their squares and product.
        n: frames summed.
        coverage: ``(h, w)`` soft foreground map.
        colour: ``(6, h, w)`` channel sums of image and background (see :func:`_departure`), or None.
    """
    got = _departure(sums, n, coverage, factor, floor, colour)
    if got is None:
        return np.zeros(coverage.shape, bool)
    dev, level = got
    odd = cv2.morphologyEx((dev > level).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    core = coverage >= 0.5
    if core.sum() < 3:
        return np.zeros(coverage.shape, bool)
    hull = np.zeros(core.shape, np.uint8)
    cv2.fillConvexPoly(hull, cv2.convexHull(cv2.findNonZero(core.astype(np.uint8))), 1)
    return odd & hull.astype(bool)


def body_from_coverage(
    coverage: np.ndarray,
    angle_rad: float | None = None,
    image: np.ndarray | None = None,
    search_px: float = 4.0,
    shadow: np.ndarray | None = None,
    shadow_sides: tuple[bool, bool, bool, bool] = (True, True, True, True),
    edge_slack_px: float = 4.0,
    rim: np.ndarray | None = None,
    edge_blur_px: float | None = None,
    stood: bool = False,
    motion: tuple[np.ndarray, np.ndarray] | None = None,
    step_px: float = 0.25,
    colour: np.ndarray | None = None,
    outline_share: float = 0.7,
) -> BodyGeometry | None:
    """Sub-pixel rectangle of a soft foreground map (mean of many frames' masks in one body frame).

    Args:
        coverage: ``(h, w)`` float in [0, 1], the fraction of frames each pixel was foreground.
        angle_rad: the body axis relative to the columns when known (e.g. from the
            direction of motion); else from the map's second moments, or with
            ``image`` from the image's mirror symmetry, then laid along the two long
            sides' edges in the image where both are straight and agree
            (:func:`_side_lean`: a dark body's outline on its shadow tilts the mirror).
        image: ``(h, w)`` the vehicle's appearance on the same grid (the template). When
            given, each edge moves to the strongest step of the image's mean profile within
            ``search_px`` of the coverage edge: masks from a detector are grown by its
            morphology, the vehicle's outline is where the image steps.
        shadow: ``(h, w)`` bool, shadow-like pixels attached to the outside of the map:
            the cast shadow is cut from one end and one side in the body's own axes
            (:func:`_trim_cast_shadow`), and the axis of a map without a given angle
            is measured again without it.
        shadow_sides: the sides of the template frame a shadow may lie on (low column,
            high column, low row, high row).
        edge_slack_px: how far inside the map's edge a shadow band may begin or pause.
        rim: ``(h, w)`` bool, plain ground at the map's edge (the masks grew over it):
            a shadow band may also begin that far behind it, and at an end no shadow
            was cut from, a run of it no deeper than ``edge_slack_px`` leaves the
            lines that give the length (:func:`_trim_ground_ends`).
        edge_blur_px: with ``rim`` known (the ground slid under the map), on a side (not
            an end) no shadow was cut from, the image's edge lies no further inside the
            map's edge than the rim there (median over the central half of the body)
            plus this: past plain ground and the edge's blur begins the body, and a
            stronger step further in is its own (the dark band of a side window inside
            a light body's rim). It is looked for that deep even where that is more
            than ``search_px`` (a 4K plate's masks grow further), and where the rim is
            at least a pixel deep (the masks grew over ground there) no further than
            this outside the map's edge, where only what lies beside the body can step
            (a lane line). The ends stay free: ground the rim test misses there
            (the masks grow furthest along the motion) would hold them out. None:
            anywhere within ``search_px`` on every side.
        stood: the body stood over the map's frames. No motion told its masks from a
            cast shadow they took in, and a dark body's shadow-like paint keeps the
            shadow's excess from showing (nothing is cut): the edges' midpoint may lie
            far off the centre line, so the mirror line is searched within a quarter
            of the body's width of it (else within ``search_px``).
        motion: ``(still, ground)``, ``(h, w)`` bool: the pixels that held still while
            textured ground slid under them (body, :func:`_holds_still`) and those that
            followed it (ground or cast shadow, :func:`_follows_ground`), for a body that
            moved. Where the two meet along a side (:func:`_witnessed_edge`, within a
            quarter of the body's extent, and at least twice ``search_px``, of the map's
            edge), that is the side's edge, whatever the masks, the shadow and the image's
            steps say, and the mirror line is not searched when both sides are witnessed.
            Without ``shadow`` a side is taken only with its opposite side: the masks'
            edge there may hold a shadow no map tells apart.
        step_px: the map is resampled on the body's axes every this many pixels (the
            fitter passes a sixtieth of a metre, at least a quarter pixel: a quarter
            pixel on a 12 px/m plate, 0.6 px on a 36 px/m 4K plate, about a sixth of
            the samples a quarter pixel would take there).
        colour: ``(h, w, 3)`` the vehicle's mean colour on the same grid, or None: the
            edges move to the strongest step of its mean profiles (the length of the
            colour's change) instead of ``image``'s; a body and what lies beyond it may
            differ in hue more than in grey (a red car on its shadow).
        outline_share: on a side ``shadow_sides`` rules a shadow out on, or one a
            shadow was cut from (the search then starts at the cut: the shadow's outer
            edge lies beyond), the edge is the outermost step at least this share of
            the strongest in the search (a roof's, a window's or a windscreen's edge
            inside the body may step more than its outline); 1: the strongest.

    Returns:
        BodyGeometry with ``offset_px`` the rectangle centre in chip pixels (column, row),
        ``angle_rad`` its axis relative to the columns, and its length / width, or None
        when nothing is covered. The map is its largest core (coverage >= 0.5) with what
        coverage >= 0.25 links to it. The axis comes from the second moments of the map;
        the edges are the 0.5 crossings of the map's mean profiles along and across
        that axis, over the central half of the body (rounded corners and mirrors left out).
    """
    cov = np.clip(np.asarray(coverage, dtype=np.float64), 0.0, 1.0)
    if cov.ndim != 2:
        raise ValueError(f"coverage: expected a 2-D map, got shape {cov.shape}")
    core = cov >= 0.5
    n, lab, stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8), connectivity=4)
    if n < 2:
        return None
    keep = lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    # parts of the body the masks took in on fewer frames (a cab the detector often cut off its
    # trailer) join the core where a fainter coverage links them; what no coverage links stays out
    _, faint = cv2.connectedComponents((cov >= 0.25).astype(np.uint8), connectivity=4)
    keep = np.isin(faint, np.unique(faint[keep])) & (faint > 0)
    support = cv2.dilate(keep.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    m = np.where(support, cov, 0.0)
    total = m.sum()
    if total <= 0:
        return None
    rr, cc = np.indices(m.shape)
    mc, mr = (m * cc).sum() / total, (m * rr).sum() / total
    mu20 = (m * (cc - mc) ** 2).sum() / total
    mu02 = (m * (rr - mr) ** 2).sum() / total
    mu11 = (m * (cc - mc) * (rr - mr)).sum() / total
    angle = 0.5 * np.arctan2(2.0 * mu11, mu20 - mu02) if angle_rad is None else float(angle_rad)
    if abs(angle) > np.pi / 4:  # the long axis is the template's x axis up to a small turn
        angle -= np.sign(angle) * np.pi / 2
    # resample the map on axis-aligned lines through the centroid
    h, w = m.shape
    step = float(step_px)
    gap = max(1, int(round(0.5 / step)))  # half a pixel: a rim run's pauses
    half_l, half_w = 0.5 * w + 2, 0.5 * h + 2
    xs = np.arange(-half_l, half_l + step, step)
    ys = np.arange(-half_w, half_w + step, step)
    X, Y = np.meshgrid(xs, ys)
    trimmed = (False, False, False, False)
    for attempt in range(2 if shadow is not None else 1):
        ca, sa = np.cos(angle), np.sin(angle)
        mapx = (mc + ca * X - sa * Y).astype(np.float32)
        mapy = (mr + sa * X + ca * Y).astype(np.float32)
        aligned = cv2.remap(m.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if shadow is None:
            break
        aligned, trimmed = _trim_cast_shadow(aligned, _resampled(shadow, mapx, mapy), int(round(edge_slack_px / step)), shadow_sides, _resampled(rim, mapx, mapy))
        if angle_rad is not None or attempt == 1 or not any(trimmed):
            break
        # the shadow tilted the moments: measure the axis again on the body alone
        wsum = aligned.sum()
        if wsum <= 0:
            break
        ax, ay = (aligned * X).sum() / wsum, (aligned * Y).sum() / wsum
        a20 = (aligned * (X - ax) ** 2).sum() / wsum
        a02 = (aligned * (Y - ay) ** 2).sum() / wsum
        a11 = (aligned * (X - ax) * (Y - ay)).sum() / wsum
        angle += 0.5 * np.arctan2(2.0 * a11, a20 - a02)
        mc, mr = mc + ca * ax - sa * ay, mr + sa * ax + ca * ay
    if angle_rad is None and image is not None:
        # a standing vehicle: its moments feel every irregularity of the masks; its image is
        # mirror-symmetric about the long axis, so the axis is where the mirror fits best
        body_mask = (m >= 0.5) & (~np.asarray(shadow, bool) if shadow is not None else True)
        # searched about the moments' axis and about the template's own (the moments of a map cut
        # by a shadow may lean far off): the better mirror wins
        img32 = np.asarray(image, np.float32)
        # a sharp image whose edges nearly all lie on one axis or across it (strength >= 0.85,
        # seen on 4K chips; blurred 720p chips and ground texture stay below) gives the axis outright
        edge = _edge_axis(img32, m >= 0.5, angle)
        if edge is not None and edge[1] >= 0.85:
            turn = edge[0] - angle
        else:
            found = [r for r in (_symmetry_axis(img32, body_mask, (mc, mr), angle), _symmetry_axis(img32, body_mask, (mc, mr), 0.0, search_deg=10.0)) if r is not None]
            turn = max(found, key=lambda r: r[1])[0] - angle if found else None
        # the mirror's turn, then the long sides' (the mirror leans where the outline is not mirror-symmetric:
        # a dark body on its shadow, which no roof or window inside outweighs; the sides are straight)
        for stage in ("mirror", "sides"):
            if stage == "sides":
                turn = _side_lean(colour if colour is not None else img32, aligned, mapx, mapy, xs, ys)
            if turn is None:
                continue
            angle += turn
            ca, sa = np.cos(angle), np.sin(angle)
            mapx = (mc + ca * X - sa * Y).astype(np.float32)
            mapy = (mr + sa * X + ca * Y).astype(np.float32)
            aligned = cv2.remap(m.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            if shadow is not None:
                aligned, trimmed = _trim_cast_shadow(aligned, _resampled(shadow, mapx, mapy), int(round(edge_slack_px / step)), shadow_sides, _resampled(rim, mapx, mapy))
    if rim is not None:
        aligned = _trim_ground_ends(aligned, _resampled(rim, mapx, mapy), edge_slack_px / step, trimmed, gap=gap)
    inward = trimmed
    rows_on = aligned.max(axis=1) >= 0.5
    cols_on = aligned.max(axis=0) >= 0.5
    if rows_on.sum() < 2 or cols_on.sum() < 2:
        return None
    yr = ys[rows_on]
    xr = xs[cols_on]
    # central half across for the length profile, central half along for the width profile
    ysel = np.abs(ys - 0.5 * (yr[0] + yr[-1])) <= 0.25 * (yr[-1] - yr[0])
    xsel = np.abs(xs - 0.5 * (xr[0] + xr[-1])) <= 0.25 * (xr[-1] - xr[0])
    x0, x1 = _crossings(xs, aligned[ysel].mean(axis=0))
    y0, y1 = _crossings(ys, aligned[:, xsel].mean(axis=1))
    seen = [None, None, None, None]
    if motion is not None:
        # body (held still) against ground (followed it): d > 0 inside, d < 0 outside
        d = np.asarray(motion[0], np.float32) - np.asarray(motion[1], np.float32)
        d = cv2.remap(d, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        k = max(2, int(round(1.5 / step)))
        # the masks may miss a quarter of the body on a side (paint like the road), or grow past it
        reach_l, reach_w = max(2.0 * search_px, 0.25 * (x1 - x0)), max(2.0 * search_px, 0.25 * (y1 - y0))
        xm0, ym0 = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        seen = [_witnessed_edge(xs, d[ysel], xm0, x0 - reach_l, k), _witnessed_edge(xs, d[ysel], xm0, x1 + reach_l, k),
                _witnessed_edge(ys, d[:, xsel].T, ym0, y0 - reach_w, k), _witnessed_edge(ys, d[:, xsel].T, ym0, y1 + reach_w, k)]  # fmt: skip
        if shadow is None:
            # no shadow map (none known yet, or the sun went round a turning body): the masks' edge on
            # the other side may hold its shadow, and the mirror line cannot tell: a side's edge only with its opposite's
            for a, b in ((0, 1), (2, 3)):
                if seen[a] is None or seen[b] is None:
                    seen[a] = seen[b] = None
        x0, x1, y0, y1 = (e if e is not None else v for e, v in zip(seen, (x0, x1, y0, y1)))
    if image is not None:
        img = cv2.remap(np.asarray(image, dtype=np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        src = img
        if colour is not None:
            src = cv2.remap(np.asarray(colour, dtype=np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        px = src[ysel].mean(axis=0)
        py = src[:, xsel].mean(axis=1)
        deep, reach, out = [None, None], [search_px, search_px], [search_px, search_px]
        if edge_blur_px is not None and rim is not None:
            depth = _side_rim_depths(aligned >= 0.5, _resampled(rim, mapx, mapy), gap) * step
            for i in range(2):
                if not inward[2 + i]:
                    # past a side's plain-ground rim the body begins: its edge is looked for that deep even
                    # beyond search_px, and where the masks grew over ground there, not beyond the map's edge
                    deep[i] = float(depth[i]) + edge_blur_px
                    reach[i] = max(search_px, deep[i])
                    out[i] = edge_blur_px if depth[i] >= 1.0 else search_px
        edges = [x0, x1, y0, y1]
        for i, (t, prof, sign) in enumerate(((xs, px, +1), (xs, px, -1), (ys, py, +1), (ys, py, -1))):
            if seen[i] is not None:
                # the motion told body from ground there; the image's strongest step nearby may be
                # the body's own shading or its shadow's outer edge (a dark body against its shadow shows none)
                continue
            # on a side no shadow may lie on, or inside the cut of one (its outer edge left out), the outermost
            # clear step is the body's outline
            outer = outline_share if inward[i] or not shadow_sides[i] else None
            if i < 2:
                edges[i] = _edge_near(t, prof, edges[i], search_px, inward[i], sign, outermost=outer)
            else:
                edges[i] = _edge_near(t, prof, edges[i], reach[i - 2], inward[i], sign, deep[i - 2], out[i - 2], outermost=outer)
        x0, x1, y0, y1 = edges
    if not (x1 > x0 and y1 > y0):
        return None
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    if image is not None and (seen[2] is None or seen[3] is None):
        # a vehicle seen from above is mirror-symmetric about its axis, its shadow is not:
        # the symmetry line is the centre line, and only the nearer side's edge is the body's
        reach = max(search_px, 0.25 * (y1 - y0)) if stood else search_px
        axis = _mirror_axis(img, aligned >= 0.9, ys, xsel, ym, reach, 0.75 * edge_slack_px)
        if axis is not None:
            half = min(axis - y0, y1 - axis)
            if half > 0.25 * (y1 - y0):
                ym, y0, y1 = axis, axis - half, axis + half
    centre = np.array([mc + ca * xm - sa * ym, mr + sa * xm + ca * ym])
    return BodyGeometry(centre, float(angle), float(x1 - x0), float(y1 - y0), 0)


def _area_edge(t: np.ndarray, profile: np.ndarray, at: float, reach: float) -> float | None:
    """Sub-sample position of the one step of ``profile`` between its values ``reach`` before and after ``at``.

    By the area under the step: with the profile scaled from 0 at the window's
    start to 1 at its end (a colour profile ``(n, C)`` along the change of its
    colour), the edge lies the area under it before the window's end. Unlike a
    gradient peak, it does not lock to the pixels an edge crosses slowly (a side
    a degree off the grid's axis). None: no step (the ends alike) or too few samples.
    """
    sel = np.flatnonzero(np.abs(t - at) <= reach)
    if sel.size < 5:
        return None
    q = np.asarray(profile, np.float64).reshape(t.size, -1)[sel]
    lo, hi = q[:2].mean(axis=0), q[-2:].mean(axis=0)
    d = hi - lo
    if float(d @ d) < 1e-6:
        return None
    s = (q - lo) @ d / float(d @ d)
    return float(t[sel[-1]] - np.sum(0.5 * (s[1:] + s[:-1])) * (t[1] - t[0]))


def _side_lean(
    image: np.ndarray, aligned: np.ndarray, mapx: np.ndarray, mapy: np.ndarray, xs: np.ndarray, ys: np.ndarray,
    search_px: float = 4.0, reach_px: float = 2.0, max_deg: float = 5.0, max_taper_deg: float = 0.5,
) -> float | None:
    """The turn (radians) that lays a body's axis along its two long sides' edges, or None.

    ``image`` (grey or colour) is resampled on the axis grid ``mapx, mapy`` (rows
    ``ys`` across, columns ``xs`` along; ``aligned`` the map there). Over the central
    60 % of the length, a long side's edge is the step of the image's mean profile
    within ``search_px`` of the map's side (:func:`_edge_near`; the masks may have
    grown past it), and each column's edge the step within ``reach_px`` of that
    (:func:`_area_edge`, a pixel apart); a line is fitted to each side's points,
    twice, leaving out the points more than half a pixel (or 2.5 median deviations)
    off. The turn is the mean of the two sides' slopes: a body narrower at one end
    leans its sides by opposite amounts. None where a side has fewer than 8 points
    on its line, or less than 60 % of the columns, or the sides' slopes differ by
    more than ``max_taper_deg`` (one side's edge is something beside the body's:
    its shadow's outer edge, a neighbour), or the turn exceeds ``max_deg``.
    """
    rows_on, cols_on = aligned.max(axis=1) >= 0.5, aligned.max(axis=0) >= 0.5
    if rows_on.sum() < 4 or cols_on.sum() < 4:
        return None
    step = float(xs[1] - xs[0])
    xr = xs[cols_on]
    xsel = np.flatnonzero(np.abs(xs - 0.5 * (xr[0] + xr[-1])) <= 0.3 * (xr[-1] - xr[0]))
    xsel = xsel[:: max(1, int(round(1.0 / step)))]  # a column a pixel
    if xsel.size < 8:
        return None
    y0, y1 = _crossings(ys, aligned[:, xsel].mean(axis=1))
    img = cv2.remap(np.asarray(image, np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    slopes = []
    for at in (y0, y1):
        # the side's edge on the mean profile (the masks may have grown past it), then each column's near it
        ref = _edge_near(ys, img[:, xsel].mean(axis=1), at, search_px)
        if ref == at:
            return None
        pts = []
        for j in xsel:
            e = _area_edge(ys, img[:, j], ref, reach_px)
            if e is not None:
                pts.append((xs[j], e))
        if len(pts) < max(8, 0.6 * xsel.size):
            return None
        x, y = np.array(pts).T
        keep = np.ones(x.size, bool)
        for _ in range(2):
            b, a = np.polyfit(x[keep], y[keep], 1)
            res = np.abs(y - (a + b * x))
            keep = res <= max(0.5, 2.5 * np.median(res[keep]))
        if keep.sum() < max(8, 0.6 * xsel.size):
            return None
        slopes.append(float(np.polyfit(x[keep], y[keep], 1)[0]))
    a0, a1 = np.arctan(slopes)
    if abs(a0 - a1) > np.deg2rad(max_taper_deg):
        return None  # one side's edge is something beside the body's (a shadow's, a neighbour's)
    turn = 0.5 * float(a0 + a1)
    return turn if abs(turn) <= np.deg2rad(max_deg) else None


def _trim_ground_ends(
    aligned: np.ndarray, rim: np.ndarray, slack: float, trimmed: tuple[bool, bool, bool, bool], gap: int = 2, min_share: float = 0.5
) -> np.ndarray:
    """Clear the plain ground a moving body's masks grew over at its two ends.

    On an end no shadow was cut from (``trimmed``, see :func:`_trim_cast_shadow`),
    the run of ``rim`` pixels (plain ground, see :func:`_ground_rim`) from each
    line's end inwards is the masks' growth when it is no deeper than the ``slack``
    a mask may grow (in samples) on the median line; at least ``min_share`` of the
    lines must start with one. Each line of the central half across loses its run
    (no deeper than that median plus ``gap`` samples): those lines give the length
    and nothing else, so the width and the centre line are measured as before. A
    deeper run is a body part as grey as the road (a truck's cab), kept.

    Args:
        aligned: ``(h, w)`` coverage on the body-aligned grid (columns along the body).
        rim: ``(h, w)`` bool on the same grid.
    """
    core = aligned >= 0.5
    lines = np.flatnonzero(core.any(axis=1))
    if lines.size < 4:
        return aligned
    central = np.zeros(aligned.shape[0], bool)
    central[_central(lines)] = True
    first, last = _extent(core)
    col = np.arange(aligned.shape[1])[None, :]
    out = aligned
    for side in (0, 1):
        if trimmed[side]:
            continue
        run = _edge_runs(rim, first, last, gap, None, reverse=bool(side))
        if (run > 0).sum() < min_share * lines.size:
            continue
        depth = float(np.median(run[run > 0]))
        if depth > slack:
            continue
        cut = np.minimum(run, depth + gap)
        clear = (col < (first + cut)[:, None]) if side == 0 else (col > (last - cut)[:, None])
        out = np.where(clear & ((cut > 0) & central)[:, None], 0.0, out)
    return out


def _side_rim_depths(core: np.ndarray, rim: np.ndarray, gap: int) -> np.ndarray:
    """Median depth (samples) of the ``rim`` run from the low and the high row side of ``core`` inwards.

    ``core`` and ``rim`` are ``(h, w)`` bool on the body-aligned grid (columns along
    the body); the median is over the central half of the columns. A run may begin
    and pause ``gap`` samples (see :func:`_edge_runs`). ``(2,)`` float.
    """
    lines = np.flatnonzero(core.any(axis=0))
    if lines.size < 4:
        return np.zeros(2)
    mid = _central(lines)
    first, last = _extent(core.T)
    return np.array([float(np.median(_edge_runs(rim.T, first, last, gap, reverse=side)[mid])) for side in (False, True)])


def _witnessed_edge(t: np.ndarray, d: np.ndarray, start: float, limit: float, k: int, gap: int | None = None, min_share: float = 0.3) -> float | None:
    """Where a body that moved meets the ground on one side: the median over lines of the step from body to ground.

    ``d`` is ``(lines, len(t))``, each line's share of body pixels (held still while
    the ground slid under them) less its share of ground pixels (which followed it),
    sampled at ``t``. From ``start`` (inside the body) towards ``limit``, a line's
    ground begins at its first sample of ``d <= -0.5`` followed by ``k`` samples of
    mean ``<= -0.5``; its body ends at the last sample before that of ``d >= 0.5``
    preceded by ``k`` samples of mean ``>= 0.5``, at most ``gap`` samples (``2 k``
    when None) before it. The step is midway between the two crossings (an edge pixel
    mixes both and passes neither test). Over plain ground neither test holds and
    nothing is witnessed. None unless at least ``min_share`` of the lines (and 3) have a step.
    """
    if limit < start:  # walk towards smaller t
        t, d, start, limit = -t[::-1], d[:, ::-1], -start, -limit
        flip = -1.0
    else:
        flip = 1.0
    gap = 2 * k if gap is None else gap
    n, m = d.shape
    if m < 2 * k + 2:
        return None
    c = np.concatenate([np.zeros((n, 1), d.dtype), np.cumsum(d, axis=1)], axis=1)
    idx = np.arange(m)
    lo, hi = np.clip(idx - k + 1, 0, m), np.clip(idx + k, 0, m)
    before = (c[:, idx + 1] - c[:, lo]) / (idx + 1 - lo)
    after = (c[:, hi] - c[:, idx]) / np.maximum(hi - idx, 1)
    inside = (t >= start) & (t <= limit)
    ground = (d <= -0.5) & (after <= -0.5) & inside[None] & (idx >= 1)[None] & (idx + k <= m)[None]
    body = (d >= 0.5) & (before >= 0.5) & (t >= start)[None] & (idx + 1 < m)[None]
    has = ground.any(axis=1)
    g = np.argmax(ground, axis=1)
    bmask = body & (idx[None] < g[:, None]) & (idx[None] >= (g - gap)[:, None])
    has &= bmask.any(axis=1)
    if has.sum() < max(3, min_share * n):
        return None
    rows = np.flatnonzero(has)
    g = g[rows]
    b = m - 1 - np.argmax(bmask[rows, ::-1], axis=1)
    step = t[1] - t[0]
    db, db1 = d[rows, b], d[rows, b + 1]
    tb = t[b] + np.clip((db - 0.5) / np.maximum(db - db1, 1e-6), 0.0, 1.0) * step
    dg0, dg = d[rows, g - 1], d[rows, g]
    tg = t[g - 1] + np.clip((dg0 + 0.5) / np.maximum(dg0 - dg, 1e-6), 0.0, 1.0) * step
    return flip * float(np.median(0.5 * (tb + tg)))


def _resampled(mask: np.ndarray | None, mapx: np.ndarray, mapy: np.ndarray) -> np.ndarray | None:
    """A bool map resampled on the grid ``(mapx, mapy)`` (outside: False); None stays None."""
    if mask is None:
        return None
    return cv2.remap(np.asarray(mask, np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0) >= 0.5


def _symmetry_axis(
    image: np.ndarray, mask: np.ndarray, centre: tuple[float, float], angle: float,
    search_deg: float = 4.0, step_deg: float = 0.25, shift_px: float = 3.0, shift_share: float = 0.08,
) -> tuple[float, float] | None:
    """Axis angle (radians, within ``search_deg`` of ``angle``, through ``centre``) about which ``image`` mirrors best inside ``mask``.

    The chip is resampled in the axis frame for each trial turn (every fourth step
    first, then every step around the best of those); the mirror line may also
    slide across by up to ``shift_px``, or ``shift_share`` of the mask's rows where
    that is more, in quarter-pixel steps. The best turn is refined by a parabola
    through its neighbours. Returns ``(angle, ncc)``, or None when no trial
    correlates (NCC < 0.5) or the best turn lies at the end of the search (no clear
    optimum inside it).
    """
    h, w = image.shape
    half = 0.5 * np.hypot(h, w)
    xs = np.arange(-half, half + 1.0)
    # half-pixel rows: a mirror about y = o (a multiple of 0.25) is a row flip and shift
    ys = np.arange(-(h // 2) - 3.0, h // 2 + 3.75, 0.5)
    X, Y = np.meshgrid(xs, ys)
    # the centre (of a map that may hold part of a shadow band) sits off the body's centre line by
    # a share of the body's width: the line slides that far too (more than shift_px on big chips)
    rows_on = np.flatnonzero(np.asarray(mask).any(axis=1))
    reach = max(shift_px, shift_share * (rows_on[-1] - rows_on[0] + 1)) if rows_on.size else shift_px
    shifts = np.arange(-np.floor(reach), np.floor(reach) + 1e-9, 1.0)
    rows = np.arange(ys.size)

    def score(t: float) -> float:
        ca, sa = np.cos(angle + t), np.sin(angle + t)
        mx = (centre[0] + ca * X - sa * Y).astype(np.float32)
        my = (centre[1] + sa * X + ca * Y).astype(np.float32)
        a = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ma = cv2.remap(mask.astype(np.float32), mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.5

        def mirrored(o: float) -> float:
            # row i (y = ys[0] + i / 2) mirrors to y' = 2 o - y, row 4 (o - ys[0]) - i
            j = int(round(4.0 * (o - ys[0]))) - rows
            ok = (j >= 0) & (j < ys.size)
            sel = ma[ok] & ma[j[ok]]
            return _ncc(a[ok][sel], a[j[ok]][sel]) if sel.sum() >= 100 else -1.0  # half-pixel rows: 50 pixels

        # whole-pixel slides first, then quarter pixels around the best of them
        coarse = {float(o): mirrored(o) for o in shifts}
        o0 = max(coarse, key=coarse.get)
        fine = [o for o in np.arange(o0 - 0.75, o0 + 0.76, 0.25) if abs(o) <= reach + 1e-9 and float(o) not in coarse]
        return max([coarse[o0]] + [mirrored(o) for o in fine])

    # coarse turns first (4 steps apart), then every step around the best of them
    step = np.deg2rad(step_deg)
    n = int(round(search_deg / step_deg))
    coarse = np.arange(-n, n + 1, 4)
    if coarse[-1] != n:
        coarse = np.append(coarse, n)
    cs = np.array([score(i * step) for i in coarse])
    k0 = int(coarse[int(np.argmax(cs))])
    fine = np.arange(max(k0 - 4, -n), min(k0 + 4, n) + 1)
    fs = {int(i): float(cs[list(coarse).index(i)]) if i in coarse else score(i * step) for i in fine}
    k = max(fs, key=fs.get)
    if fs[k] < 0.5 or k in (-n, n):
        return None
    off = _peak_offset(fs.get(k - 1, fs[k]), fs[k], fs.get(k + 1, fs[k]))
    return float(angle + (k + off) * step), float(fs[k])


def _edge_axis(image: np.ndarray, core: np.ndarray, near: float, sigma: float = 1.5, grow: int = 7) -> tuple[float, float] | None:
    """The axis of a box-shaped body from its image's edges: ``(angle, strength)`` (radians, within 45 degrees of ``near``).

    Seen from above, a vehicle's outline, its roof and windows and its cast shadow
    are edges along and across one axis: the gradient directions, folded four
    times (``exp(4 i phi)``) and weighted by the squared gradient, average to that
    axis. ``strength`` in [0, 1] is how well they agree (1: every edge on the axis
    or across it). Only pixels within ``grow`` of the map's core count.
    """
    if core.sum() < 20:
        return None
    g = cv2.GaussianBlur(np.asarray(image, np.float32), (0, 0), sigma)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1)
    sel = cv2.dilate(core.astype(np.uint8), np.ones((2 * grow + 1,) * 2, np.uint8)).astype(bool)
    w = (gx * gx + gy * gy)[sel].astype(np.float64)
    if w.sum() <= 0:
        return None
    z = (w * np.exp(4j * np.arctan2(gy[sel], gx[sel]))).sum()
    a = float(np.angle(z)) / 4.0
    a += np.round((near - a) / (np.pi / 2)) * (np.pi / 2)
    return a, float(abs(z) / w.sum())


def _extrapolate(poses: list[tuple[float, np.ndarray]], t: float, velocity: np.ndarray) -> np.ndarray:
    """Centre at time ``t`` on the straight line in time through ``poses`` ``(time, centre (2,))``.

    With one pose: that centre moved by ``velocity`` (px/s).
    """
    if len(poses) == 1:
        t0, c0 = poses[0]
        return c0 + velocity * (t - t0)
    ts = np.array([p[0] for p in poses])
    design = np.stack([np.ones_like(ts), ts - ts[0]], axis=1)
    coef, *_ = np.linalg.lstsq(design, np.array([p[1] for p in poses]), rcond=None)
    return np.array([1.0, t - ts[0]]) @ coef


def _peak_offset(a: float, b: float, c: float) -> float:
    """Sub-sample offset (in samples) of the peak at ``b`` through its neighbours ``a``, ``c`` (a parabola; 0: no peak)."""
    den = a - 2 * b + c
    return 0.5 * (a - c) / den if den < 0 else 0.0


def _mirror_axis(
    img: np.ndarray, core: np.ndarray, ys: np.ndarray, xsel: np.ndarray, start: float, search: float, margin_px: float = 3.0, min_contrast: float = 0.1
) -> float | None:
    """Across-axis position (in ``ys`` units) about which the image rows of the body's core mirror best.

    Only rows at least ``margin_px`` inside the core, whose mirror rows are too,
    are compared: the core's edge rows hold the body's outline against what lies
    beside it (its cast shadow on one side, lit ground on the other, a mask grown
    further over one than the other), and those differ from side to side; the
    roof and windows inside mirror whatever the ground. Where they do not mirror
    clearly (best NCC under 0.5, at the end of the search, or less than
    ``min_contrast`` above the worst: a flat roof), or the core is too thin to
    leave the margin, the whole core is compared, its outline anchoring the line.
    """
    step = ys[1] - ys[0]
    cols = np.flatnonzero(xsel)
    if cols.size < 4:
        return None
    rows_core = core[:, cols].mean(axis=1) >= 0.5
    r = int(round(margin_px / step))
    if r > 0:
        # the body's rows from its first to its last (a row band the masks missed is body too), less the margin
        on = np.flatnonzero(rows_core)
        if on.size < 8 or on[-1] - on[0] + 1 - 2 * r < 8:
            return _mirror_axis(img, core, ys, xsel, start, search, 0.0)
        rows_core = np.zeros_like(rows_core)
        rows_core[on[0] + r : on[-1] - r + 1] = True
    if rows_core.sum() < 8:
        return None
    patch = img[:, cols]
    scores, cands = [], np.arange(start - search, start + search + 1e-9, step)
    for y in cands:
        # row index i mirrors to 2 * y - ys[i]
        src = (2.0 * y - ys - ys[0]) / step
        ok = rows_core & (src >= 0) & (src <= ys.size - 1)
        if r > 0:
            ok[ok] &= rows_core[np.clip(np.round(src[ok]).astype(int), 0, ys.size - 1)]
        if ok.sum() < 8:
            scores.append(-1.0)
            continue
        i0 = np.clip(np.floor(src[ok]).astype(int), 0, ys.size - 2)
        f = (src[ok] - i0)[:, None]
        mirrored = (1 - f) * patch[i0] + f * patch[i0 + 1]
        scores.append(_ncc(patch[ok], mirrored))
    scores = np.array(scores)
    k = int(np.argmax(scores))
    if r > 0 and (scores[k] < 0.5 or k in (0, scores.size - 1) or scores[k] - scores.min() < min_contrast):
        # nothing inside across the body mirrors clearly (a flat roof): its outline must do
        return _mirror_axis(img, core, ys, xsel, start, search, 0.0)
    if scores[k] < 0.5 or k in (0, scores.size - 1):
        return None
    return float(cands[k] + _peak_offset(scores[k - 1], scores[k], scores[k + 1]) * step)


def _edge_near(
    t: np.ndarray, profile: np.ndarray, at: float, search: float, inward_only: bool = False, inside: int = 1, max_inward: float | None = None,
    max_outward: float | None = None, outermost: float | None = None,
) -> float:
    """Position of the strongest step of ``profile`` within ``search`` of ``at`` (parabolic peak), else ``at``.

    ``profile`` is ``(n,)`` grey or ``(n, C)`` colour samples at ``t``; a colour
    profile steps by the length of its colour's change. The step is the strongest
    peak of the gradient inside the window: where the gradient rises on past the
    window's end (a soft shadow's outer edge beyond it), a weaker peak inside still
    counts. A step counts when it is clear of the profile's flat parts (twice their median
    gradient) and at least a tenth of the profile's strongest step: where the body
    and what lies beyond it look alike (a dark windscreen against its cast shadow),
    the image holds no edge and the coverage's own edge ``at`` stands.

    ``inward_only``: search only on the body's side of ``at`` (``inside`` = +1: larger
    ``t``, -1: smaller), plus one pixel: used where a cast shadow was cut from that
    side, whose outer edge must not be taken for the body's. ``max_inward``: search
    no further than that on the body's side of ``at`` (None: ``search``);
    ``max_outward`` the same on the other side. ``outermost``: of the peaks at least
    this fraction of the strongest, the one furthest from the body (``inside``):
    the body's outline, where a step inside it (a roof's, a window's edge) is
    stronger; for a side no shadow may lie on, or one searched inward from a cut shadow.
    """
    dt = float(t[1] - t[0]) if t.size > 1 else 0.25
    # blurred by 0.375 px whatever the sampling (1.5 samples at a quarter pixel); the thresholds below are relative;
    # a red body on its grey shadow steps in red, hardly in grey
    prof = np.asarray(profile, np.float32).reshape(t.size, -1).T
    g = np.sqrt(sum(np.gradient(cv2.GaussianBlur(ch.reshape(1, -1), (0, 0), max(0.375 / dt, 0.5)).ravel()) ** 2 for ch in prof))
    near = np.abs(t - at) <= search
    if inward_only:
        near &= inside * (t - at) >= -1.0
    if max_inward is not None:
        near &= inside * (t - at) <= max_inward
    if max_outward is not None:
        near &= inside * (t - at) >= -max_outward
    sel = np.flatnonzero(near)
    if sel.size < 3:
        return at
    # the strongest peak of the gradient in the window: a sample on the window's end is one only where the
    # gradient falls beyond it (else it rises on outside: the ramp of a shadow's soft outer edge, a step
    # beyond the window), and a weaker peak inside the window still counts
    lo, hi = np.append(g[0], g[:-1]), np.append(g[1:], g[-1])
    peaks = sel[(g[sel] > lo[sel]) & (g[sel] >= hi[sel])]
    if peaks.size == 0:
        return at
    i = peaks[np.argmax(g[peaks])]
    if outermost is not None:
        strong = peaks[g[peaks] >= outermost * g[i]]
        i = strong[np.argmin(inside * t[strong])]
    if i == 0 or i == g.size - 1 or g[i] < max(2.0 * np.median(g), 0.1 * g.max()) + 1e-6:
        return at  # no clear edge inside the window (the body's own steps are ten times stronger)
    off = _peak_offset(g[i - 1], g[i], g[i + 1])
    return float(t[i] + off * (t[1] - t[0]))


def _crossings(t: np.ndarray, profile: np.ndarray) -> tuple[float, float]:
    """First and last 0.5 crossings of a 0 -> 1 -> 0 profile, linearly interpolated."""
    above = profile >= 0.5
    idx = np.flatnonzero(above)
    if idx.size == 0:
        return 0.0, 0.0
    i0, i1 = idx[0], idx[-1]

    def cross(a: int, b: int) -> float:
        pa, pb = profile[a], profile[b]
        if pb == pa:
            return float(t[b])
        return float(t[a] + (0.5 - pa) / (pb - pa) * (t[b] - t[a]))

    lo = cross(i0 - 1, i0) if i0 > 0 else float(t[0])
    hi = cross(i1, i1 + 1) if i1 + 1 < t.size else float(t[-1])
    return lo, hi


_SHADOW_BINS = np.arange(0.0, 1.0, 0.01)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.size < 2:
        return 0.0
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 1e-9 else 0.0


def _ground_gain(img: np.ndarray, back: np.ndarray, fg: np.ndarray, min_pixels: int = 50) -> float:
    """Brightness of the ground around a vehicle relative to the background plate (1: as in the plate).

    A cloud shadow, vignetting or the camera's exposure scale the whole
    neighbourhood; a vehicle's cast shadow dims that scaled ground once more by
    the capture's one shadow factor. The gain is the median ratio image /
    background over the chip's pixels outside the blob (``fg`` below 0.02).
    """
    out = np.asarray(fg) < 0.02
    if out.sum() < min_pixels:
        return 1.0
    gi = channel_mean(img) if img.ndim == 3 else img
    gb = channel_mean(back) if back.ndim == 3 else back
    r = gi[out] / np.maximum(gb[out], 4.0)
    return float(np.clip(np.median(r), 0.2, 5.0))


def _shadow_pixels(img: np.ndarray, back: np.ndarray, ratio: tuple[float, float], gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Shadow candidates: the background dimmed by a bounded, colour-neutral factor, with no new edges.

    Returns ``(candidate, ratio)``: bool ``(h, w)`` and the brightness ratio image /
    background relative to the ground's ``gain`` around the vehicle (see :func:`_ground_gain`),
    so the ratio of a cast shadow is the same under a cloud and in the sun.
    A dark, flat vehicle part passes this test too; the capture-wide shadow ratio
    (:meth:`OrientedBoxFitter.shadow_ratio_estimate`) separates the two.

    Args:
        img, back: ``(h, w, 3)`` BGR (or ``(h, w)`` grey) float chips of the frame and the background.
        ratio: ``(lo, hi)`` bounds of image / background brightness in a shadow.

    A shadow scales every channel by about the same factor (skylight makes it a
    little bluer, allowed for) and keeps the background's edges, only weaker; a
    vehicle brings its own colour or its own edges.
    """
    lo, hi = ratio
    img = np.asarray(img, dtype=np.float32)
    back = np.asarray(back, dtype=np.float32) * np.float32(gain)
    if img.ndim == 3:
        r = img / np.maximum(back, 4.0)
        lum = channel_mean(r)
        # every channel dimmed by the same factor, within the grey levels that 4:2:0 chroma
        # and compression noise leave in dark pixels (a ratio alone amplifies them there)
        dev = channel_max(np.abs(img - lum[..., None] * back))
        gi, gb = channel_mean(img), channel_mean(back)
        neutral = dev <= 0.2 * lum * gb + 10.0
    else:
        lum = img / np.maximum(back, 4.0)
        neutral = np.ones(img.shape, bool)
        gi, gb = img, back
    dim = (lum >= lo) & (lum <= hi)
    edges_i = np.abs(cv2.Laplacian(gi, cv2.CV_32F, ksize=3))
    edges_b = np.abs(cv2.Laplacian(gb, cv2.CV_32F, ksize=3))
    k = (5, 5)
    flat = cv2.blur(edges_i, k) <= cv2.blur(edges_b, k) * np.maximum(lum, 0.3) * 1.5 + 6.0
    return dim & neutral & flat, lum


def merge_fragments(blobs: Blobs, max_length_px: float, max_width_px: float, gap_px: int = 2, min_fill: float = 0.65) -> Blobs:
    """Join blobs that touch (within ``gap_px``) when their union is one vehicle-sized, well-filled rectangle.

    A detector cuts a vehicle whose roof matches the road into pieces; two vehicles
    side by side or nose to tail make a union too wide, or a rectangle they fill
    poorly. Area, size and edge fields of merged blobs are recomputed in pixels
    where the ground scale is not known here (``area_m2`` etc. keep the sum / max).
    """
    boxes = [b.astype(int) for b in blobs.boxes_xyxy]
    masks = list(blobs.masks)
    edge = list(np.asarray(blobs.touches_edge, dtype=bool))
    area = list(np.asarray(blobs.area_m2, dtype=np.float64))
    merged_any = True
    while merged_any:
        merged_any = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] > b[2] + gap_px or b[0] > a[2] + gap_px or a[1] > b[3] + gap_px or b[1] > a[3] + gap_px:
                    continue
                u0, v0 = min(a[0], b[0]), min(a[1], b[1])
                u1, v1 = max(a[2], b[2]), max(a[3], b[3])
                m = np.zeros((v1 - v0, u1 - u0), bool)
                m[a[1] - v0 : a[3] - v0, a[0] - u0 : a[2] - u0] |= masks[i]
                m[b[1] - v0 : b[3] - v0, b[0] - u0 : b[2] - u0] |= masks[j]
                closed = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((2 * gap_px + 1,) * 2, np.uint8)).astype(bool)
                _, _, L, W = _mask_rectangle(closed, np.zeros(2))
                if L > max_length_px or W > max_width_px or closed.sum() < min_fill * L * W:
                    continue
                boxes[i] = np.array([u0, v0, u1, v1])
                masks[i] = closed
                edge[i] = edge[i] or edge[j]
                area[i] = area[i] + area[j]
                del boxes[j], masks[j], edge[j], area[j]
                merged_any = True
                break
            if merged_any:
                break
    if len(boxes) == len(blobs):
        return blobs
    n = len(boxes)
    cents = np.array([[np.nonzero(m)[1].mean() + b[0], np.nonzero(m)[0].mean() + b[1]] for b, m in zip(boxes, masks)]).reshape(n, 2)
    z = np.full(n, np.nan)
    return Blobs(blobs.frame, blobs.time_s, np.array(boxes, dtype=np.float64).reshape(n, 4), tuple(masks),
                 np.array(area), z, z.copy(), np.array(edge, bool), cents)  # fmt: skip


def _same_place(c: np.ndarray, width_px: float, row: tuple) -> bool:
    """Whether box ``row`` (centre, forward, length, width, ...) sits where a box of centre ``c`` would."""
    return bool(np.linalg.norm(np.asarray(row[0]) - c) < 0.5 * min(width_px, row[3]))


def _nearest_blob(coarse: OrientedBoxes, c0: np.ndarray, gate: float, taken: np.ndarray) -> int:
    if len(coarse) == 0:
        return -1
    d = np.linalg.norm(coarse.center_px - c0, axis=1)
    d[taken] = np.inf
    i = int(np.argmin(d))
    return i if d[i] <= gate else -1


def _blob_label_lookup(blobs: Blobs, shape):
    def lookup(c: np.ndarray) -> int:
        u, v = c
        for i in range(len(blobs)):
            u0, v0, u1, v1 = blobs.boxes_xyxy[i]
            if u0 <= u < u1 and v0 <= v < v1:
                m = blobs.masks[i]
                r, col = int(v - v0), int(u - u0)
                if 0 <= r < m.shape[0] and 0 <= col < m.shape[1] and m[r, col]:
                    return i
        best, bi = np.inf, -1
        for i in range(len(blobs)):
            d = np.linalg.norm(blobs.centroid_px[i] - c)
            u0, v0, u1, v1 = blobs.boxes_xyxy[i]
            if u0 - 2 <= u <= u1 + 2 and v0 - 2 <= v <= v1 + 2 and d < best:
                best, bi = d, i
        return bi

    return lookup


def _blob_shared(blobs: Blobs, bi: int, priors, k: int) -> bool:
    """Whether another prior's predicted centre lies in blob ``bi``'s box (the blob holds two vehicles)."""
    if priors is None:
        return False
    u0, v0, u1, v1 = blobs.boxes_xyxy[bi]
    for j in range(len(priors.track_id)):
        if j == k:
            continue
        u, v = priors.center_px[j]
        if u0 <= u < u1 and v0 <= v < v1:
            return True
    return False


def _covered_fraction(blobs: Blobs, i: int, rows: list[tuple]) -> float:
    """Fraction of blob ``i``'s pixels inside the union of the boxes in ``rows``."""
    m = blobs.masks[i]
    vv, uu = np.nonzero(m)
    if uu.size == 0 or not rows:
        return 0.0
    u = uu + blobs.boxes_xyxy[i, 0]
    v = vv + blobs.boxes_xyxy[i, 1]
    inside = np.zeros(u.size, bool)
    for c, f, L, Wd, *_ in rows:
        du, dv = u - c[0], v - c[1]
        along = du * f[0] + dv * f[1]
        across = -du * f[1] + dv * f[0]
        inside |= (np.abs(along) <= L / 2 + 2) & (np.abs(across) <= Wd / 2 + 2)
    return float(inside.mean())


def _boxes_from_rows(rows: list[tuple]) -> OrientedBoxes:
    n = len(rows)
    if n == 0:
        z = np.zeros(0)
        return OrientedBoxes(np.zeros((0, 2)), np.zeros((0, 2)), z, z, z, np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, int))
    cols = list(zip(*rows))
    return OrientedBoxes(
        center_px=np.asarray(cols[0], dtype=np.float64).reshape(n, 2),
        forward_px=np.asarray(cols[1], dtype=np.float64).reshape(n, 2),
        length_px=np.asarray(cols[2], dtype=np.float64),
        width_px=np.asarray(cols[3], dtype=np.float64),
        score=np.asarray(cols[4], dtype=np.float64),
        truncated=np.asarray(cols[5], dtype=bool),
        occluded=np.asarray(cols[6], dtype=bool),
        blob_index=np.asarray(cols[7], dtype=int),
    )
