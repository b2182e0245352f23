"""Tracker: stable ids, continuous yaw and a front decided once from motion.

Association is a Hungarian assignment (``scipy.optimize.linear_sum_assignment``)
of the frame's oriented boxes to the tracks' motion predictions (constant
velocity and yaw rate), on centre distance normalised by the track's size plus
the axial angle difference. Boxes come from :class:`OrientedBoxFitter`, which
already splits merged blobs by the tracks' templates, so two vehicles that
touch keep their own boxes and ids.

A track's plate angle is kept continuous: each box's forward sign is chosen to
agree with the prediction, so a 180 degree jump cannot happen frame to frame.
The front is decided once, when the track has moved a clear distance from where
it started along its box's axis (a box whose axis lies across the motion, as an
entering vehicle's may while little of it shows, waits): if it moved backwards
relative to its forward axis, the whole track turns around
(``TrackStates.flipped`` tells the caller to turn the earlier rows and the
template). A vehicle that then stops keeps its front.

Plate pixels throughout (u right, v down); angles are plate angles
``atan2(dv, du)``; times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from truebox.generator.extract.types import OrientedBoxes

__all__ = ["Tracker", "TrackStates"]


@dataclass(frozen=True)
class TrackStates:
    """Track states at one time, plate pixels.

    Attributes:
        time_s: the time these states are for.
        track_id: ``(n,)`` int64.
        center_px: ``(n, 2)`` centre (of the box the fitter reports).
        forward_px: ``(n, 2)`` unit forward vectors.
        angle_rad: ``(n,)`` continuous (unwrapped) plate angle of forward.
        length_px, width_px: ``(n,)`` box size.
        velocity_pxps: ``(n, 2)`` centre velocity, px/s.
        yaw_rate_radps: ``(n,)`` plate-angle rate, rad/s (clockwise on screen).
        score: ``(n,)`` match score of the box, 0 while coasting.
        truncated, occluded: ``(n,)`` bool flags of the box.
        blob_index: ``(n,)`` blob the box lay on, -1 for none.
        measured: ``(n,)`` bool, a box was matched this time (else predicted).
        confirmed: ``(n,)`` bool, the track has enough matches to be reported.
        front_known: ``(n,)`` bool, the front has been decided from motion.
        flipped: ``(n,)`` bool, the front was turned around at this update.
        box_index: ``(n,)`` the matched box in the update's input, -1 for none.
    """

    time_s: float
    track_id: np.ndarray
    center_px: np.ndarray
    forward_px: np.ndarray
    angle_rad: np.ndarray
    length_px: np.ndarray
    width_px: np.ndarray
    velocity_pxps: np.ndarray
    yaw_rate_radps: np.ndarray
    score: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray
    blob_index: np.ndarray
    measured: np.ndarray
    confirmed: np.ndarray
    front_known: np.ndarray
    flipped: np.ndarray
    box_index: np.ndarray

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


class _Track:
    __slots__ = (
        "id", "center", "angle", "length", "width", "velocity", "omega", "time", "start", "hits",
        "confirmed", "front_known", "score", "truncated", "occluded", "blob", "last_seen", "travel",
    )  # fmt: skip

    def __init__(self, tid: int, box: OrientedBoxes, j: int, time_s: float):
        self.id = tid
        self.center = box.center_px[j].astype(np.float64).copy()
        self.angle = float(np.arctan2(box.forward_px[j, 1], box.forward_px[j, 0]))
        self.length = float(box.length_px[j])
        self.width = float(box.width_px[j])
        self.velocity = np.zeros(2)
        self.omega = 0.0
        self.time = time_s
        self.start = self.center.copy()
        self.hits = 1
        self.confirmed = False
        self.front_known = False
        self.score = float(box.score[j])
        self.truncated = bool(box.truncated[j])
        self.occluded = bool(box.occluded[j])
        self.blob = int(box.blob_index[j]) if len(box.blob_index) else -1
        self.last_seen = time_s
        self.travel = 0.0

    def predicted(self, time_s: float) -> tuple[np.ndarray, float]:
        dt = time_s - self.time
        # the turn rate is extrapolated a short while only: a hidden vehicle is assumed to go straight
        return self.center + self.velocity * dt, self.angle + self.omega * min(dt, 0.3)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class Tracker:
    """Associates oriented boxes over time.

    Args:
        min_hits: matches before a track is confirmed.
        max_coast_s: how long a track survives without a box (occlusion), seconds.
        gate: match gate as a fraction of the track's length (centre distance).
        min_gate_px: the gate never shrinks below this, pixels.
        angle_weight: cost of a 90 degree axial angle difference, in gate units.
        min_travel_px: distance from the start after which the front is decided.
        min_front_cos: the front is decided only while the box's axis lies within
            ``acos(min_front_cos)`` of the direction moved from the start (60 deg).
        smoothing: weight of a new velocity / yaw-rate measurement (0..1].
        plate_size: ``(width, height)`` of the plate; a coasting track whose
            prediction leaves it is dropped at once.
    """

    def __init__(
        self,
        *,
        min_hits: int = 3,
        max_coast_s: float = 2.0,
        gate: float = 0.5,
        min_gate_px: float = 8.0,
        angle_weight: float = 0.5,
        min_travel_px: float = 20.0,
        min_front_cos: float = 0.5,
        smoothing: float = 0.5,
        plate_size: tuple[int, int] | None = None,
    ):
        if not 0 < smoothing <= 1:
            raise ValueError(f"smoothing: expected a weight in (0, 1], got {smoothing}")
        self.min_hits = int(min_hits)
        self.max_coast_s = float(max_coast_s)
        self.gate = float(gate)
        self.min_gate_px = float(min_gate_px)
        self.angle_weight = float(angle_weight)
        self.min_travel_px = float(min_travel_px)
        self.min_front_cos = float(min_front_cos)
        self.smoothing = float(smoothing)
        self.plate_size = plate_size
        self._tracks: list[_Track] = []
        self._next_id = 1

    def predict(self, time_s: float) -> TrackStates:
        """The live tracks' states predicted to ``time_s`` (nothing changes)."""
        rows = [(t, *t.predicted(time_s)) for t in self._tracks]
        return self._states(time_s, rows, {}, set())

    def update(self, boxes: OrientedBoxes, time_s: float) -> TrackStates:
        """Match the boxes of the frame at ``time_s``; returns every live track's state."""
        n = len(boxes)
        for name in ("center_px", "forward_px"):
            arr = getattr(boxes, name)
            if arr.shape != (n, 2):
                raise ValueError(f"boxes.{name}: expected shape ({n}, 2), got {arr.shape}")
        preds = [t.predicted(time_s) for t in self._tracks]
        matched: dict[int, int] = {}
        if self._tracks and n:
            cost = np.full((len(self._tracks), n), 1e6)
            box_angle = np.arctan2(boxes.forward_px[:, 1], boxes.forward_px[:, 0])
            for i, (t, (c, a)) in enumerate(zip(self._tracks, preds)):
                gate = max(self.gate * max(t.length, t.width), self.min_gate_px)
                d = np.linalg.norm(boxes.center_px - c, axis=1) / gate
                axial = np.abs(_wrap(2.0 * (box_angle - a))) / 2.0  # 0..pi/2, sign-free
                cost[i] = d + self.angle_weight * axial / (np.pi / 2)
            rows, cols = linear_sum_assignment(cost)
            for i, j in zip(rows, cols):
                if cost[i, j] <= 1.0:
                    matched[i] = j
        flipped: set[int] = set()
        for i, t in enumerate(self._tracks):
            if i in matched:
                if self._correct(t, boxes, matched[i], time_s, preds[i]):
                    flipped.add(t.id)
        keep = []
        for i, t in enumerate(self._tracks):
            if i in matched:
                keep.append(t)
                continue
            if not t.confirmed or time_s - t.last_seen > self.max_coast_s:
                continue
            c, _ = preds[i]
            if self.plate_size is not None:
                w, h = self.plate_size
                if not (0 <= c[0] < w and 0 <= c[1] < h):
                    continue
            keep.append(t)
        taken = set(matched.values())
        box_of = {self._tracks[i].id: j for i, j in matched.items()}
        for j in range(n):
            if j not in taken:
                t = _Track(self._next_id, boxes, j, time_s)
                self._next_id += 1
                keep.append(t)
                box_of[t.id] = j
        self._tracks = keep
        rows = []
        for t in self._tracks:
            if t.id in box_of:
                rows.append((t, t.center, t.angle))
            else:
                rows.append((t, *t.predicted(time_s)))
        return self._states(time_s, rows, box_of, flipped)

    def _correct(self, t: _Track, boxes: OrientedBoxes, j: int, time_s: float, pred) -> bool:
        c_pred, a_pred = pred
        a_meas = float(np.arctan2(boxes.forward_px[j, 1], boxes.forward_px[j, 0]))
        diff = float(_wrap(a_meas - a_pred))
        if abs(diff) > np.pi / 2:  # the box's sign is arbitrary; keep the track's
            diff = float(_wrap(diff + np.pi))
        angle = a_pred + diff
        c = boxes.center_px[j].astype(np.float64)
        dt = time_s - t.time
        if dt > 0 and not boxes.occluded[j]:
            # a partly hidden box's pose is the least sure: it must not steer the prediction
            v = (c - t.center) / dt
            w = (angle - t.angle) / dt
            k = 1.0 if t.hits == 1 else self.smoothing
            t.velocity = k * v + (1 - k) * t.velocity
            t.omega = k * w + (1 - k) * t.omega
        t.travel = float(np.linalg.norm(c - t.start))
        t.center, t.angle, t.time, t.last_seen = c, angle, time_s, time_s
        t.length, t.width = float(boxes.length_px[j]), float(boxes.width_px[j])
        t.score = float(boxes.score[j])
        t.truncated = bool(boxes.truncated[j])
        t.occluded = bool(boxes.occluded[j])
        t.blob = int(boxes.blob_index[j]) if len(boxes.blob_index) else -1
        t.hits += 1
        if t.hits >= self.min_hits:
            t.confirmed = True
        if not t.front_known and t.travel > max(self.min_travel_px, 0.3 * t.length):
            moved = c - t.start
            along = float(moved @ [np.cos(t.angle), np.sin(t.angle)])
            # a box whose axis lies across the motion (a vehicle entering at the edge, its visible
            # part wider than long) cannot tell front from rear: wait until the axis follows the motion
            if abs(along) >= self.min_front_cos * float(np.linalg.norm(moved)):
                t.front_known = True
                if along < 0:
                    t.angle += np.pi
                    return True
        return False

    def _states(self, time_s: float, rows, box_of: dict[int, int], flipped: set[int]) -> TrackStates:
        n = len(rows)
        tracks = [r[0] for r in rows]
        center = np.array([r[1] for r in rows], dtype=np.float64).reshape(n, 2)
        angle = np.array([r[2] for r in rows], dtype=np.float64)
        measured = np.array([t.id in box_of for t in tracks], dtype=bool)
        return TrackStates(
            time_s=float(time_s),
            track_id=np.array([t.id for t in tracks], dtype=np.int64),
            center_px=center,
            forward_px=np.stack([np.cos(angle), np.sin(angle)], axis=-1).reshape(n, 2),
            angle_rad=angle,
            length_px=np.array([t.length for t in tracks], dtype=np.float64),
            width_px=np.array([t.width for t in tracks], dtype=np.float64),
            velocity_pxps=np.array([t.velocity for t in tracks], dtype=np.float64).reshape(n, 2),
            yaw_rate_radps=np.array([t.omega for t in tracks], dtype=np.float64),
            score=np.array([t.score if m else 0.0 for t, m in zip(tracks, measured)], dtype=np.float64),
            truncated=np.array([t.truncated for t in tracks], dtype=bool),
            occluded=np.array([t.occluded for t in tracks], dtype=bool),
            blob_index=np.array([t.blob if m else -1 for t, m in zip(tracks, measured)], dtype=np.int64),
            measured=measured,
            confirmed=np.array([t.confirmed for t in tracks], dtype=bool),
            front_known=np.array([t.front_known for t in tracks], dtype=bool),
            flipped=np.array([t.id in flipped for t in tracks], dtype=bool),
            box_index=np.array([box_of.get(t.id, -1) for t in tracks], dtype=np.int64),
        )
