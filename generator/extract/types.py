"""Data objects passed between the extraction stages (frozen; arrays with named shapes and units)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One decoded drone frame.

    Attributes:
        index: frame index in the container (dropped frames leave gaps).
        time_s: presentation time from the container PTS, seconds.
        image: ``(H, W, 3)`` uint8 BGR, or ``(H, W)`` uint8 grey.
    """

    index: int
    time_s: float
    image: np.ndarray


@dataclass(frozen=True)
class Registration:
    """Frame -> plate registration of one frame.

    Attributes:
        H_plate_from_frame: ``(3, 3)``; ``[u, v, 1]_plate ~ H @ [x, y, 1]_frame``.
        inliers: feature matches that support H.
        residual_px: RMS reprojection error of the inliers, plate pixels.
        ok: False when the frame could not be registered; such a frame is skipped.
    """

    H_plate_from_frame: np.ndarray
    inliers: int
    residual_px: float
    ok: bool
    reason: str = ""


@dataclass(frozen=True)
class Blobs:
    """Moving-object detections of one frame, in plate pixels.

    Attributes:
        frame: frame index; time_s: its time.
        boxes_xyxy: ``(n, 4)`` float64 axis-aligned detection boxes ``[u0, v0, u1, v1]``
            (u1, v1 exclusive), plate pixels.
        masks: n boolean arrays, each the blob's mask cropped to its box
            (shape ``(v1 - v0, u1 - u0)``).
        area_m2: ``(n,)`` blob area on the ground.
        length_m: ``(n,)`` blob extent along its major axis, metres.
        width_m: ``(n,)`` across it.
        touches_edge: ``(n,)`` bool, the blob touches the plate/ROI edge.
        centroid_px: ``(n, 2)`` blob centroids, plate pixels.
    """

    frame: int
    time_s: float
    boxes_xyxy: np.ndarray
    masks: tuple[np.ndarray, ...]
    area_m2: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    touches_edge: np.ndarray
    centroid_px: np.ndarray

    def __len__(self) -> int:
        return int(self.boxes_xyxy.shape[0])

    @classmethod
    def empty(cls, frame: int, time_s: float) -> "Blobs":
        z = np.zeros(0)
        return cls(frame, time_s, np.zeros((0, 4)), (), z, z, z, np.zeros(0, bool), np.zeros((0, 2)))


@dataclass(frozen=True)
class OrientedBoxes:
    """Oriented vehicle boxes of one frame, in plate pixels.

    Attributes:
        center_px: ``(n, 2)`` box centres C.
        forward_px: ``(n, 2)`` unit vectors from C towards the front, plate pixels
            (v down, so the plate angle atan2(dv, du) is clockwise on screen).
        length_px, width_px: ``(n,)`` box size along / across forward.
        score: ``(n,)`` alignment score in [0, 1] (NCC of the template match).
        truncated, occluded: ``(n,)`` bool flags.
        blob_index: ``(n,)`` int, which blob each box came from (-1 if predicted).
    """

    center_px: np.ndarray
    forward_px: np.ndarray
    length_px: np.ndarray
    width_px: np.ndarray
    score: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray
    blob_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    def __len__(self) -> int:
        return int(self.center_px.shape[0])
