"""Detections -> true oriented boxes -> tracks -> ground -> ``tracks.parquet``.

:func:`track_frames` runs the fitter and the tracker over the detected frames and
returns :class:`PlateTracks`: one row per track per frame in plate pixels, each
track with one rigid body (centre offset, axis, length, width inside its template
frame) applied to every row, the front decided once from motion.
:func:`tracks_table` maps those rows to the ground frame through the capture's
GroundMap (corners and the body's front/rear/side mid-points are mapped, so a
tilted, perspective plate stays exact), classifies each track by its size and
fills the motion columns. :func:`run_extract` wires it to the capture spec and
writes ``tracks.parquet`` and ``extract.json`` atomically.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from threadpoolctl import threadpool_limits

from truebox.generator.extract.fit import OrientedBoxFitter
from truebox.generator.extract.track import Tracker, TrackStates
from truebox.generator.extract.types import Blobs
from truebox.generator.geometry import wrap_angle
from truebox.generator.groundmap import GroundMap
from truebox.schemas import tracks as T

__all__ = ["PlateTracks", "FrameInput", "track_frames", "merge_rigid_pieces", "tracks_table", "classify", "run_extract"]


@dataclass(frozen=True)
class FrameInput:
    """What the fitter needs of one detected frame (plate pixels)."""

    frame: int
    time_s: float
    image: np.ndarray  # (H, W, 3) BGR or (H, W) grey plate image, or a lazy BGR one (front.PlateView)
    blobs: Blobs
    valid_mask: np.ndarray | None = None  # (H, W) bool
    background: np.ndarray | None = None  # (H, W[, 3]) background plate


@dataclass(frozen=True)
class PlateTracks:
    """Tracks in plate pixels, one row per track per frame where the track was measured.

    Attributes:
        frame, time_s, track_id: ``(n,)`` row keys (track ids 1.. in order of appearance).
        center_px: ``(n, 2)`` body centre C.
        angle_rad: ``(n,)`` plate angle of the body's forward axis (continuous per track).
        length_px, width_px: ``(n,)`` the track's body size (one value per track).
        score: ``(n,)`` template match score in [0, 1] (0: coarse box from the blob only).
        truncated, occluded: ``(n,)`` bool.
        front_known: ``(n,)`` bool, the track's front was decided from its motion.
        plate_size: ``(width, height)`` of the plate.
    """

    frame: np.ndarray
    time_s: np.ndarray
    track_id: np.ndarray
    center_px: np.ndarray
    angle_rad: np.ndarray
    length_px: np.ndarray
    width_px: np.ndarray
    score: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray
    front_known: np.ndarray
    plate_size: tuple[int, int]

    def __len__(self) -> int:
        return int(self.frame.shape[0])


class _Rows:
    """Per-track row store while the frames stream by."""

    def __init__(self):
        self.rows: dict[int, list[list]] = {}
        self.confirmed: set[int] = set()
        self.front_known: dict[int, bool] = {}
        self.at_frame: dict[int, list[tuple[int, np.ndarray]]] = {}  # frame -> (track, centre) of its rows

    def add(self, frame: int, states: TrackStates, templated: np.ndarray) -> None:
        for i in range(len(states)):
            tid = int(states.track_id[i])
            if states.flipped[i]:
                for r in self.rows.get(tid, ()):
                    r[3] += np.pi
            if states.confirmed[i]:
                self.confirmed.add(tid)
            self.front_known[tid] = bool(states.front_known[i])
            if not states.measured[i]:
                continue
            self.rows.setdefault(tid, []).append([
                frame, states.time_s, states.center_px[i].copy(), float(states.angle_rad[i]),
                float(states.length_px[i]), float(states.width_px[i]), float(states.score[i]),
                bool(states.truncated[i]), bool(states.occluded[i]), bool(templated[i]), False,
            ])  # fmt: skip
            self.at_frame.setdefault(frame, []).append((tid, states.center_px[i].copy()))

    def rewound(self, tid: int, rows: list[list]) -> None:
        """Put a track's rows aligned back over earlier frames in place of its rows there (or before them)."""
        mine = self.rows.setdefault(tid, [])
        frames = {r[0] for r in rows}
        mine[:] = sorted([r for r in mine if r[0] not in frames] + rows, key=lambda r: r[0])
        for r in rows:
            entries = [e for e in self.at_frame.get(r[0], []) if e[0] != tid]
            self.at_frame[r[0]] = entries + [(tid, r[2].copy())]

    def held_by_other(self, tid: int, frame: int, center: np.ndarray, radius: float, ended: set[int]) -> bool:
        """Whether another track has a row at ``frame`` within ``radius`` px of ``center``.

        A track in ``ended`` that was never confirmed does not count: it is not reported.
        """
        return any(
            t != tid and (t in self.confirmed or t not in ended) and float(np.hypot(*(c - center))) < radius
            for t, c in self.at_frame.get(frame, ())
        )


def track_frames(
    frames: Iterable[FrameInput],
    *,
    fitter: OrientedBoxFitter | None = None,
    tracker: Tracker | None = None,
    min_rows: int = 3,
    min_confidence: float = 0.7,
    on_frame: Callable[[FrameInput, TrackStates, OrientedBoxFitter], None] | None = None,
    rewind_frames: int = 20,
    rewind_after: int = 8,
) -> PlateTracks:
    """Fit and track every frame; return the tracks with their rigid bodies applied.

    Args:
        frames: detected frames in time order.
        fitter, tracker: the stages (defaults when None; the tracker's plate size
            is taken from the first frame).
        min_rows: tracks with fewer template-matched rows are dropped (flicker, clutter).
        min_confidence: tracks whose median template score is lower are dropped.
        on_frame: called after each frame with its input, the track states and
            the fitter (for overlays).
        rewind_frames: the last this many frames are kept; a new track's template,
            once it has ``rewind_after`` aligned rows (or when the track ends, or the
            frames do), is aligned back over those of them before its first aligned
            row (see :meth:`OrientedBoxFitter.rewind`): the frames where it had only
            its blob's rectangle, or no blob yet. 0: never.
    """
    fitter = fitter or OrientedBoxFitter()
    store = _Rows()
    plate_size = (0, 0)
    last_time = -np.inf
    # (frame, time, image, valid mask packed to bits or None, its shape) of the last frames
    recent: deque[tuple] = deque(maxlen=max(0, int(rewind_frames)))
    velocity: dict[int, np.ndarray] = {}
    rewound: set[int] = set()
    ended: set[int] = set()  # tracks the tracker has dropped

    def rewind(tid: int) -> None:
        rewound.add(tid)
        rows = store.rows.get(tid, [])
        aligned = [r for r in rows if r[9]]
        if not aligned or not recent:
            return
        first = aligned[0]
        earlier = [k for k in reversed(recent) if k[0] < first[0]]
        if not earlier:
            return
        history = [(r[1], r[2], r[3]) for r in aligned]
        radius = 0.5 * first[5]
        frames_back = (
            (t, image, None if bits is None else np.unpackbits(bits, count=shape[0] * shape[1]).reshape(shape).view(bool))
            for _, t, image, bits, shape in earlier
        )  # unpacked one by one, as far as the rewind goes
        found = fitter.rewind(
            tid, history, frames_back, velocity.get(tid),
            stop=lambda i, c: store.held_by_other(tid, earlier[i][0], c, radius, ended),
        )  # fmt: skip
        store.rewound(tid, [
            [earlier[i][0], earlier[i][1], c, a, first[4], first[5], score, trunc, occ, True, True]
            for i, c, a, score, occ, trunc in found
        ])  # fmt: skip

    for fr in frames:
        if fr.time_s <= last_time:
            raise ValueError(f"frame {fr.frame}: time {fr.time_s} s is not after the previous frame's {last_time} s")
        last_time = fr.time_s
        h, w = fr.image.shape[:2]
        if tracker is None:
            tracker = Tracker(plate_size=(w, h))
        plate_size = (w, h)
        priors = tracker.predict(fr.time_s)
        boxes = fitter.fit(fr.image, fr.blobs, priors, valid_mask=fr.valid_mask, background=fr.background)
        states = tracker.update(boxes, fr.time_s)
        for i in np.flatnonzero(states.flipped):
            fitter.rotate_template(int(states.track_id[i]))
        templated = np.array([fitter.has_template(int(t)) for t in states.track_id], dtype=bool)
        store.add(fr.frame, states, templated)
        if recent.maxlen:
            ids = [int(t) for t in states.track_id]
            present = set(ids)
            for i, tid in enumerate(ids):
                velocity[tid] = states.velocity_pxps[i]
                if templated[i] and tid not in rewound and sum(r[9] for r in store.rows.get(tid, ())) >= rewind_after:
                    rewind(tid)
            for tid in [t for t in velocity if t not in present]:
                if tid not in rewound and fitter.has_template(tid):
                    rewind(tid)  # ended before it had rewind_after rows (its template is retired on the next frame)
                del velocity[tid]
                ended.add(tid)
        if on_frame is not None:
            on_frame(fr, states, fitter)
        if recent.maxlen:
            release = getattr(fr.image, "release", None)
            if release is not None:
                release()  # a kept frame holds its decoded planes, not their colour conversion too
            mask = None if fr.valid_mask is None else np.asarray(fr.valid_mask, dtype=bool)
            bits = None if mask is None else np.packbits(mask, axis=None)
            recent.append((fr.frame, fr.time_s, fr.image, bits, None if mask is None else mask.shape))
    for tid in list(velocity):
        if tid not in rewound and fitter.has_template(tid):
            rewind(tid)
    plate = _assemble(store, fitter, plate_size, min_rows, min_confidence)
    return merge_rigid_pieces(plate, fitter.max_length_px) if fitter.max_length_px > 0 else plate


def merge_rigid_pieces(
    plate: PlateTracks, max_length_px: float, *, min_common: int = 10, max_turn_deg: float = 3.0, tolerance: float = 0.15
) -> PlateTracks:
    """Join tracks that are pieces of one vehicle: they move as one rigid body, end to end.

    A detector may cut a vehicle in two where its colour meets the road's (a
    tractor's cab and a pale trailer), and each piece becomes a track with its own
    template. Two tracks are one vehicle when, on at least ``min_common`` common
    frames, their headings agree within ``max_turn_deg``, the second one's centre
    stays fixed in the first one's body frame (spread below ``tolerance`` of the
    narrower width), the two boxes meet end to end (a gap or overlap within
    ``tolerance`` of that width, their axes within a third of it) and together
    they are no longer than ``max_length_px``. Two vehicles following each other
    keep a gap and never hold it to a few centimetres. The joined track is the
    union box of the two, on every frame either piece was seen (the other piece's
    place from the fixed offset); ids are renumbered by first appearance.

    Args:
        plate: tracks in plate pixels.
        max_length_px: the longest vehicle the capture's classes allow, plate pixels.
    """
    ids = list(dict.fromkeys(plate.track_id.tolist()))
    if len(ids) < 2:
        return plate
    rows = {t: np.flatnonzero(plate.track_id == t) for t in ids}
    parent = {t: t for t in ids}
    joined: dict[int, tuple] = {}  # follower -> (leader, offset in the leader's body frame, its (length, width) there)
    for a_i, ta in enumerate(ids):
        for tb in ids[a_i + 1 :]:
            if parent[ta] != ta or parent[tb] != tb:
                continue
            # the leader is the piece with the clearer axis (the longer for its width)
            lead, fol = (ta, tb) if plate.length_px[rows[ta][0]] / plate.width_px[rows[ta][0]] >= plate.length_px[rows[tb][0]] / plate.width_px[rows[tb][0]] else (tb, ta)
            if any(v[0] == fol for v in joined.values()):
                continue  # a piece that already holds others leads, it does not follow
            ra, rb = rows[lead], rows[fol]
            common, ia, ib = np.intersect1d(plate.frame[ra], plate.frame[rb], return_indices=True)
            if common.size < min_common:
                continue
            ia, ib = ra[ia], rb[ib]
            turn = np.abs(np.angle(np.exp(2j * (plate.angle_rad[ib] - plate.angle_rad[ia]))) / 2.0)
            la, wa = plate.length_px[ra[0]], plate.width_px[ra[0]]
            lb, wb = plate.length_px[rb[0]], plate.width_px[rb[0]]
            if np.rad2deg(turn).max() > max_turn_deg:
                # a near-square piece (a cab) may have taken its axis across: compare it turned by 90 degrees
                if lb > 1.25 * wb or np.rad2deg(np.abs(turn - np.pi / 2)).max() > max_turn_deg:
                    continue
                lb, wb = wb, lb
            a = plate.angle_rad[ia]
            d = plate.center_px[ib] - plate.center_px[ia]
            along = np.cos(a) * d[:, 0] + np.sin(a) * d[:, 1]
            across = -np.sin(a) * d[:, 0] + np.cos(a) * d[:, 1]
            wmin = min(wa, wb)
            if max(along.std(), across.std()) > tolerance * wmin:
                continue
            gap = abs(along.mean()) - 0.5 * (la + lb)
            if abs(gap) > tolerance * wmin or abs(across.mean()) > wmin / 3.0:
                continue
            if abs(along.mean()) + 0.5 * (la + lb) > max_length_px:
                continue
            parent[fol] = lead
            joined[fol] = (lead, np.array([along.mean(), across.mean()]), (lb, wb))
    if not joined:
        return plate
    out = {k: [] for k in ("frame", "time", "center", "angle", "L", "W", "score", "trunc", "occ", "id", "front")}
    for t in ids:
        if parent[t] != t:
            continue
        parts = [(t, np.zeros(2), (plate.length_px[rows[t][0]], plate.width_px[rows[t][0]]))]
        parts += [(f, off, size) for f, (lead, off, size) in joined.items() if lead == t]
        # the union box in the leader's body frame: along [lo, hi], across [ylo, yhi]
        lo = min(o[0] - 0.5 * sz[0] for _, o, sz in parts)
        hi = max(o[0] + 0.5 * sz[0] for _, o, sz in parts)
        ylo = min(o[1] - 0.5 * sz[1] for _, o, sz in parts)
        yhi = max(o[1] + 0.5 * sz[1] for _, o, sz in parts)
        mid = np.array([0.5 * (lo + hi), 0.5 * (ylo + yhi)])
        by_frame: dict[int, list] = {}
        for p, off, _ in parts:  # the leader first: its own rows win
            for r in rows[p]:
                by_frame.setdefault(int(plate.frame[r]), []).append((r, off))
        lead_angle = dict(zip(plate.frame[rows[t]].tolist(), plate.angle_rad[rows[t]].tolist()))
        for fr in sorted(by_frame):
            r, off = by_frame[fr][0]
            # the heading is the leader's; a follower seen alone lends its place, turned onto the leader's axis
            a = lead_angle.get(fr, _nearest_angle(plate, rows[t], fr))
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            c_lead = plate.center_px[r] - R @ off
            group = [q for q, _ in by_frame[fr]]
            out["frame"].append(fr)
            out["time"].append(plate.time_s[r])
            out["center"].append(c_lead + R @ mid)
            out["angle"].append(a)
            out["L"].append(hi - lo)
            out["W"].append(yhi - ylo)
            out["score"].append(max(plate.score[q] for q in group))
            out["trunc"].append(any(plate.truncated[q] for q in group))
            out["occ"].append(any(plate.occluded[q] for q in group))
            out["id"].append(t)
            out["front"].append(any(plate.front_known[q] for q in group))
    first = {}
    for fr, t in zip(out["frame"], out["id"]):
        first[t] = min(first.get(t, fr), fr)
    renum = {t: k for k, t in enumerate(sorted(first, key=lambda t: (first[t], t)), start=1)}
    n = len(out["frame"])
    order = np.lexsort((np.array([renum[t] for t in out["id"]]), np.asarray(out["frame"])))
    return PlateTracks(
        frame=np.asarray(out["frame"], dtype=np.int64)[order],
        time_s=np.asarray(out["time"], dtype=np.float64)[order],
        track_id=np.array([renum[t] for t in out["id"]], dtype=np.int64)[order],
        center_px=np.asarray(out["center"], dtype=np.float64).reshape(n, 2)[order],
        angle_rad=np.asarray(out["angle"], dtype=np.float64)[order],
        length_px=np.asarray(out["L"], dtype=np.float64)[order],
        width_px=np.asarray(out["W"], dtype=np.float64)[order],
        score=np.asarray(out["score"], dtype=np.float64)[order],
        truncated=np.asarray(out["trunc"], dtype=bool)[order],
        occluded=np.asarray(out["occ"], dtype=bool)[order],
        front_known=np.asarray(out["front"], dtype=bool)[order],
        plate_size=plate.plate_size,
    )


def _nearest_angle(plate: PlateTracks, rows: np.ndarray, frame: int) -> float:
    """The heading of the track's row nearest in frames to ``frame``."""
    return float(plate.angle_rad[rows[np.argmin(np.abs(plate.frame[rows] - frame))]])


def _assemble(
    store: _Rows, fitter: OrientedBoxFitter, plate_size: tuple[int, int], min_rows: int, min_confidence: float,
    min_travel_px: float = 3.0,
) -> PlateTracks:
    cols: dict[str, list] = {k: [] for k in ("frame", "time", "center", "angle", "L", "W", "score", "trunc", "occ", "id", "front")}
    tracks = []
    for tid, rows in store.rows.items():
        if tid not in store.confirmed or len(rows) < min_rows:
            continue
        aligned = np.array([r[6] for r in rows if r[9] and not r[10]])
        # a vehicle is seen whole and matched by its own template on most of its rows;
        # flicker, ghosts and clutter cut by the edge are not (rows aligned back over
        # earlier frames do not count: they only extend a track found going forward)
        if aligned.size < min_rows or np.median(aligned) < min_confidence:
            continue
        tracks.append((rows[0][1], tid))
    for new_id, (_, tid) in enumerate(sorted(tracks), start=1):
        rows = store.rows[tid]
        templated = np.array([r[9] for r in rows])
        # the axis from the rows aligned going forward: a rewound row's angle is held, not measured
        forward = templated & ~np.array([r[10] for r in rows], dtype=bool)
        body = fitter.body_of(tid, _axis_from_motion(rows, forward))
        coarse_l = np.array([r[4] for r in rows])
        coarse_w = np.array([r[5] for r in rows])
        turn = 0.0
        if not store.front_known.get(tid, False):
            # never moved far enough to decide online: decide on the whole track's displacement
            c0, c1 = np.asarray(rows[0][2]), np.asarray(rows[-1][2])
            moved = c1 - c0
            if np.linalg.norm(moved) >= min_travel_px and moved @ [np.cos(rows[-1][3]), np.sin(rows[-1][3])] < 0:
                turn = np.pi
            store.front_known[tid] = bool(np.linalg.norm(moved) >= min_travel_px)
        if body is not None and body.frames > 0:
            offset, dtheta, L, W = body.offset_px, body.angle_rad, body.length_px, body.width_px
        else:
            full = ~np.array([r[7] for r in rows])
            pick = full if full.any() else np.ones(len(rows), bool)
            offset, dtheta = np.zeros(2), 0.0
            L, W = float(np.median(coarse_l[pick])), float(np.median(coarse_w[pick]))
        angles = np.array([r[3] for r in rows]) + turn
        times = np.array([r[1] for r in rows])
        if turn:
            offset = -np.asarray(offset)  # the same body seen from a template frame turned around
        for r, tpl in zip(rows, templated):
            c, a = np.asarray(r[2], dtype=np.float64), float(r[3]) + turn
            if tpl:
                ca, sa = np.cos(a), np.sin(a)
                c = c + np.array([ca * offset[0] - sa * offset[1], sa * offset[0] + ca * offset[1]])
                a = a + dtheta
            else:
                # a blob's rectangle (a sliver at the edge, a shadowed first sight) has no reliable
                # axis: take the nearest aligned row's
                if templated.any():
                    near = np.flatnonzero(templated)[np.argmin(np.abs(times[templated] - r[1]))]
                    a_new = angles[near] + dtheta
                    a_new = a + float(np.angle(np.exp(1j * (a_new - a))))
                else:
                    a_new = a
                if r[7]:
                    c = _anchor_truncated(c, a, r[4], r[5], a_new, L, plate_size)
                a = a_new
            cols["frame"].append(r[0])
            cols["time"].append(r[1])
            cols["center"].append(c)
            cols["angle"].append(a)
            cols["L"].append(L)
            cols["W"].append(W)
            cols["score"].append(r[6])
            cols["trunc"].append(r[7])
            cols["occ"].append(r[8])
            cols["id"].append(new_id)
            cols["front"].append(store.front_known.get(tid, False))
        k = len(rows)
        cols["center"][-k:] = list(_join_truncated_runs(times, np.array(cols["center"][-k:]), templated, np.array([r[7] for r in rows], bool)))
    n = len(cols["frame"])
    order = np.lexsort((np.asarray(cols["id"], dtype=np.int64), np.asarray(cols["frame"], dtype=np.int64))) if n else np.zeros(0, int)

    def arr(key, dtype):
        return np.asarray(cols[key], dtype=dtype)[order] if n else np.zeros(0, dtype)

    return PlateTracks(
        frame=arr("frame", np.int64),
        time_s=arr("time", np.float64),
        track_id=arr("id", np.int64),
        center_px=np.asarray(cols["center"], dtype=np.float64).reshape(n, 2)[order],
        angle_rad=arr("angle", np.float64),
        length_px=arr("L", np.float64),
        width_px=arr("W", np.float64),
        score=arr("score", np.float64),
        truncated=arr("trunc", bool),
        occluded=arr("occ", bool),
        front_known=arr("front", bool),
        plate_size=plate_size,
    )


def _axis_from_motion(
    rows: list[list], templated: np.ndarray, min_chords: int = 5, min_turn_deg: float = 0.5, max_slip_deg: float = 0.3,
    max_span: int = 300,
) -> float | None:
    """The body axis relative to the template frame, from the direction of motion on straight stretches.

    A point of a rigid body driving straight moves along the body axis, so the
    angle between the template centre's displacement and the template's axis is
    the template's tilt on the body: the median over chords of the track, each
    from a row to the first later row at least a quarter of the body's length
    (and a fifth of its width) away, so that the chord's direction is precise to
    a fraction of a degree however slowly the vehicle creeps.

    On a curve the centre does not move along the axis: it slips by about its
    distance to the rear axle times the curvature. A chord counts only where its
    template turned by at most ``min_turn_deg`` and the slip that turn allows
    (half the body's length times the turn over the distance) stays under
    ``max_slip_deg``. A chord spans at most ``max_span`` rows (10 s at 30 fps;
    over longer it would hardly stay straight). Returns None when fewer than
    ``min_chords`` chords count (a vehicle that stood, crept less than a quarter
    of its length, or kept turning): the image then gives the axis.
    """
    idx = np.flatnonzero(templated)
    if idx.size < 2 * min_chords:
        return None
    c = np.array([rows[i][2] for i in idx], dtype=np.float64)
    a = np.unwrap(np.array([rows[i][3] for i in idx], dtype=np.float64))
    length = float(np.median([rows[i][4] for i in idx]))
    width = float(np.median([rows[i][5] for i in idx]))
    baseline = max(0.25 * length, 0.2 * width, 1.0)
    # each chord ends at the first later row a baseline away
    ends = np.full(idx.size, -1)
    for i in range(idx.size - 1):
        far = np.flatnonzero(np.hypot(*(c[i + 1 : i + 1 + max_span] - c[i]).T) >= baseline)
        if far.size:
            ends[i] = i + 1 + far[0]
    i = np.flatnonzero(ends >= 0)
    if i.size < min_chords:
        return None
    j = ends[i]
    d = c[j] - c[i]
    moved = np.hypot(d[:, 0], d[:, 1])
    turn = np.abs(a[j] - a[i])
    slip = turn * 0.5 * length / moved
    ok = (turn <= np.deg2rad(min_turn_deg)) & (slip <= np.deg2rad(max_slip_deg))
    if ok.sum() < min_chords:
        return None
    heading = np.arctan2(d[ok, 1], d[ok, 0])
    diff = heading - 0.5 * (a[i][ok] + a[j][ok])
    axial = np.angle(np.exp(2j * diff)) / 2.0  # driving backwards is the same axis
    return float(np.median(axial))


def _join_truncated_runs(t: np.ndarray, c: np.ndarray, templated: np.ndarray, truncated: np.ndarray, k: int = 5) -> np.ndarray:
    """``c (n, 2)`` with each run of truncated rows that had no template shifted onto the aligned rows beside it.

    Such a row's centre is anchored on the end of its blob's rectangle inside the
    plate (`_anchor_truncated`), but the blob takes in the cast shadow, which may
    lie ahead of or beside the body: the anchored centres are off by the same
    amount all along the run (the shadow moves with the vehicle), and the track
    jumps where the template takes over. The shift is the median difference,
    over the run's ``k`` rows nearest to the aligned ones, between the line
    through the ``k`` aligned rows next to the run (position over time) and
    the anchored centres. A run with fewer than 3 aligned rows beside it stays.
    """
    c = np.array(c, dtype=np.float64, copy=True)
    lone = truncated & ~templated
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lone.astype(np.int8), [0]])))
    for s, e in zip(edges[::2], edges[1::2]):
        # the aligned rows that follow (or precede) the run without a break, up to k of them
        after = np.arange(e, min(e + k, len(c)))
        after = after[: int(np.cumprod(templated[after]).sum())]
        before = np.arange(s - 1, max(s - 1 - k, -1), -1)
        before = before[: int(np.cumprod(templated[before]).sum())]
        side, near = (after, np.arange(e - 1, max(e - 1 - k, s - 1), -1)) if len(after) >= len(before) else (before, np.arange(s, min(s + k, e)))
        if len(side) < 3:
            continue
        slope, start = np.polyfit(t[side], c[side], 1)  # one line per coordinate
        c[s:e] += np.median(slope * t[near, None] + start - c[near], axis=0)
    return c


def _anchor_truncated(c, a_rect, rect_len, rect_wid, a, length, plate_size) -> np.ndarray:
    """Centre of a box cut by the plate edge.

    The visible part is the rectangle (``c``, ``a_rect``, ``rect_len`` x ``rect_wid``);
    along the body axis ``a`` its end farther inside the plate is a true end of the
    vehicle, and the centre lies ``length / 2`` behind (or ahead of) it.
    """
    fr = np.array([np.cos(a_rect), np.sin(a_rect)])
    pr = np.array([-fr[1], fr[0]])
    corners = np.array([c + fr * rect_len / 2 * i + pr * rect_wid / 2 * j for i in (1, -1) for j in (1, -1)])
    f = np.array([np.cos(a), np.sin(a)])
    along = (corners - c) @ f
    mid_across = c  # the rectangle's centre line is the body's centre line
    ends = (mid_across + f * along.max(), mid_across + f * along.min())
    w, h = plate_size

    def inset(p):
        return min(p[0], p[1], w - 1 - p[0], h - 1 - p[1])

    if inset(ends[0]) >= inset(ends[1]):
        return ends[0] - f * length / 2.0
    return ends[1] + f * length / 2.0


def classify(length_m: float, width_m: float, classes: dict) -> str:
    """The class whose size bounds hold the body, ``vehicle`` if none fits.

    The tightest ``max_length_m`` wins; classes whose bounds are the same (a truck
    and a bus often are: size alone cannot tell them apart) go to the one listed
    first in ``vehicles.classes``.
    """
    fits = [
        (c.max_length_m, order, name)
        for order, (name, c) in enumerate(classes.items())
        if c.min_length_m <= length_m <= c.max_length_m and c.min_width_m <= width_m <= c.max_width_m
    ]
    if fits:
        return min(fits)[2]
    return "vehicle"


def backfill_warmup(
    time_s: np.ndarray, track_id: np.ndarray, center_px: np.ndarray, angle_rad: np.ndarray,
    score: np.ndarray, truncated: np.ndarray, *, max_span_s: float = 0.25, n_fit: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a track's first rows, measured before its template existed, from its first confident rows.

    A track's first rows (``score == 0``: the coarse box of a blob that still holds
    the cast shadow) carry a body offset the template alignment removes later. When
    such rows lead a track for at most ``max_span_s`` and are not cut by the plate
    edge, their centre is replaced by the straight-line fit in time of the next
    ``n_fit`` confident rows, extrapolated back, and their angle by the median of
    those rows' angles. The angle is not extrapolated along its own trend: a new
    template's first angles settle as it is learned,
    and a line through them, carried back, adds that settling to the lead rows
    (degrees on a car that drove straight). A vehicle already turning keeps the
    lead rows off by its turn over up to ``max_span_s`` plus half the fitted rows
    (at most 2.1 deg at 0.1 rad/s). Their score stays 0, so they remain marked as
    not measured by the template.

    Args:
        time_s, track_id, score: ``(n,)``; truncated: ``(n,)`` bool.
        center_px: ``(n, 2)`` plate pixels; angle_rad: ``(n,)`` (continuous per track).

    Returns:
        New ``(n, 2)`` centres and ``(n,)`` angles.
    """
    center = np.array(center_px, dtype=np.float64, copy=True)
    angle = np.array(angle_rad, dtype=np.float64, copy=True)
    for tid in np.unique(track_id):
        rows = np.flatnonzero(track_id == tid)
        rows = rows[np.argsort(time_s[rows], kind="stable")]
        confident = np.flatnonzero(score[rows] > 0)
        if confident.size < n_fit or confident[0] == 0:
            continue
        lead = rows[: confident[0]]
        if truncated[lead].any() or time_s[rows[confident[0]]] - time_s[lead[0]] > max_span_s:
            continue
        fit = rows[confident[:n_fit]]
        t0 = time_s[fit[0]]
        dt = time_s[fit] - t0
        design = np.stack([np.ones_like(dt), dt], axis=1)
        coef, *_ = np.linalg.lstsq(design, center[fit], rcond=None)
        center[lead] = np.stack([np.ones(lead.size), time_s[lead] - t0], axis=1) @ coef
        angle[lead] = np.median(angle[fit])
    return center, angle


def tracks_table(
    tracks: PlateTracks,
    ground_map: GroundMap,
    *,
    classes: dict,
    reference_points: dict[str, float],
    kinematics=None,
) -> pa.Table:
    """The tracks table (``schemas.tracks``) of plate tracks, in the ground frame.

    Position is C mapped through the ground map; yaw is the ground direction from
    the mapped rear mid-point to the mapped front mid-point; length and width are
    the medians over the track of the mapped mid-point distances (one per track);
    corners are FL, FR, RR, RL in plate pixels, "left" being the side that maps to
    the ground's left of the heading. Motion columns come from
    ``generator.kinematics.add_kinematics`` with ``kinematics`` (a KinematicsSpec)
    when that package is present, else they are NaN.
    """
    n = len(tracks)
    schema = T.tracks_schema(list(reference_points))
    if n == 0:
        return schema.empty_table()
    c, angle = backfill_warmup(
        tracks.time_s, tracks.track_id, tracks.center_px, tracks.angle_rad, tracks.score, tracks.truncated
    )
    f = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    p = np.stack([-f[:, 1], f[:, 0]], axis=1)  # screen-clockwise of forward in (u, v)
    # the side that maps to the ground's left: the map's orientation decides
    g0 = ground_map.to_ground(c)
    gf = ground_map.to_ground(c + f) - g0
    gp = ground_map.to_ground(c + p) - g0
    cross = gf[:, 0] * gp[:, 1] - gf[:, 1] * gp[:, 0]
    left = p * np.where(cross > 0, 1.0, -1.0)[:, None]
    hl, hw = tracks.length_px[:, None] / 2.0, tracks.width_px[:, None] / 2.0
    corners = np.stack([c + f * hl + left * hw, c + f * hl - left * hw, c - f * hl - left * hw, c - f * hl + left * hw], axis=1)
    front_g = ground_map.to_ground(c + f * hl)
    rear_g = ground_map.to_ground(c - f * hl)
    left_g = ground_map.to_ground(c + left * hw)
    right_g = ground_map.to_ground(c - left * hw)
    axis = front_g - rear_g
    yaw = wrap_angle(np.arctan2(axis[:, 1], axis[:, 0]))
    len_row = np.linalg.norm(axis, axis=1)
    wid_row = np.linalg.norm(left_g - right_g, axis=1)
    ids = tracks.track_id
    length_m = np.empty(n)
    width_m = np.empty(n)
    cls = np.empty(n, dtype=object)
    for tid in np.unique(ids):
        sel = ids == tid
        full = sel & ~tracks.truncated & ~tracks.occluded
        pick = full if full.any() else sel
        L, W = float(np.median(len_row[pick])), float(np.median(wid_row[pick]))
        length_m[sel], width_m[sel] = L, W
        cls[sel] = classify(L, W, classes)
    visible = ~tracks.truncated & ~tracks.occluded
    nan = np.full(n, np.nan)
    data = {
        T.FRAME: tracks.frame, T.TIME_S: tracks.time_s, T.TRACK_ID: ids, T.CLASS: cls.tolist(),
        T.LENGTH_M: length_m, T.WIDTH_M: width_m, T.X_M: g0[:, 0], T.Y_M: g0[:, 1], T.YAW_RAD: yaw,
        T.CENTER_U_PX: c[:, 0], T.CENTER_V_PX: c[:, 1],
        T.CORNERS_PX: pa.FixedSizeListArray.from_arrays(pa.array(corners.reshape(-1)), 8),
        T.VISIBLE: visible, T.TRUNCATED: tracks.truncated, T.OCCLUDED: tracks.occluded,
        T.CONFIDENCE: tracks.score,
    }  # fmt: skip
    arrays = []
    for fld in schema:
        v = data.get(fld.name, nan)
        arrays.append(v.cast(fld.type) if isinstance(v, pa.Array) else pa.array(v, type=fld.type))
    table = pa.Table.from_arrays(arrays, schema=schema)
    add = _add_kinematics()
    if add is not None and kinematics is not None:
        table = add(table, kinematics, dict(reference_points)).cast(schema)
    return table


def _add_kinematics():
    if importlib.util.find_spec("truebox.generator.kinematics") is None:
        return None
    mod = importlib.import_module("truebox.generator.kinematics")
    return getattr(mod, "add_kinematics", None) or getattr(importlib.import_module("truebox.generator.kinematics.rigid"), "add_kinematics", None)


# -- the command's work ----------------------------------------------------------


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through ``write(tmp)`` to a temporary name in the same folder, then rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _versions() -> dict[str, str]:
    out = {}
    for name in ("truebox", "numpy", "scipy", "opencv-python-headless", "pyarrow", "av"):
        try:
            from importlib.metadata import version

            out[name] = version(name)
        except Exception:  # a missing distribution is recorded as absent, not fatal
            out[name] = "absent"
    return out


def _shadow_summary(fitter: OrientedBoxFitter, ground_map: GroundMap, plate_size: tuple[int, int]) -> dict:
    """The capture's cast shadow as the fitter found it: its brightness ratio and its direction.

    ``direction_plate``: unit plate vector from a vehicle towards its shadow (u right,
    v down); ``azimuth_deg``: the same on the ground, degrees counter-clockwise from +X
    (east), taken at the plate's centre. Each is None where the capture gave none (no
    clear shadow ratio, or fewer than two tracks whose shadows agree).
    """
    ratio = fitter.shadow_ratio_estimate()
    d = fitter.shadow_direction()
    out = {"ratio": None if ratio is None else round(float(ratio), 3), "direction_plate": None, "azimuth_deg": None}
    if d is not None:
        c = 0.5 * np.asarray(plate_size, dtype=np.float64)
        g = ground_map.to_ground(np.stack([c, c + 10.0 * np.asarray(d, dtype=np.float64)]))
        out["direction_plate"] = [round(float(d[0]), 4), round(float(d[1]), 4)]
        out["azimuth_deg"] = round(float(np.degrees(np.arctan2(g[1, 1] - g[0, 1], g[1, 0] - g[0, 0]))), 2)
    return out


def _registration_summary(regs: list) -> dict:
    if not regs:
        return {"frames": 0}
    ok = np.array([r.ok for r in regs], dtype=bool)
    res = np.array([r.residual_px for r in regs if r.ok], dtype=np.float64)
    inl = np.array([r.inliers for r in regs if r.ok], dtype=np.float64)
    reasons: dict[str, int] = {}
    for r in regs:
        if not r.ok:
            reasons[r.reason or "unknown"] = reasons.get(r.reason or "unknown", 0) + 1
    summary = {"frames": int(ok.size), "registered": int(ok.sum()), "skipped": int((~ok).sum()), "skip_reasons": reasons}
    if res.size:
        summary.update(
            residual_px_median=float(np.median(res)),
            residual_px_p95=float(np.percentile(res, 95)),
            inliers_min=int(inl.min()),
            inliers_median=float(np.median(inl)),
        )
    return summary


def _size_gate(spec, ground_map: GroundMap, plate_size: tuple[int, int], slack: float = 0.8) -> dict:
    """The smallest and largest vehicle the spec's classes allow, plate pixels at the plate centre (with some slack)."""
    classes = spec.vehicles.classes.values()
    if not classes:
        return {}
    m_per_px = float(ground_map.metres_per_pixel(np.array([[plate_size[0] / 2, plate_size[1] / 2]]))[0])
    return {
        "min_length_px": slack * min(c.min_length_m for c in classes) / m_per_px,
        "min_width_px": slack * min(c.min_width_m for c in classes) / m_per_px,
        "max_length_px": max(c.max_length_m for c in classes) / m_per_px / slack,
        "max_width_px": max(c.max_width_m for c in classes) / m_per_px / slack,
        "px_per_m": 1.0 / m_per_px,
    }


def run_extract(spec, out_dir, *, overlay: bool = False, progress: bool = True) -> Path:
    """Extract the tracks of a capture: writes ``out_dir/tracks.parquet`` and ``out_dir/extract.json``.

    Args:
        spec: a loaded :class:`~truebox.generator.spec.CaptureSpec`.
        out_dir: output folder (created).
        overlay: also write ``overlay.mp4``, the plate view with boxes, ids and front marks.
        progress: show a progress bar.

    Returns:
        The path of ``tracks.parquet``. Nothing is left half-written when the run fails.

    BLAS runs on one thread meanwhile (restored after): decoding, registration and
    detection already keep the cores busy in threads of their own, and the
    fitter's many small products are slower split across threads that must wait
    for a core.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_extract(spec, out_dir, overlay=overlay, progress=progress)


def _run_extract(spec, out_dir, *, overlay: bool, progress: bool) -> Path:
    from truebox.generator.extract import front
    from truebox.generator.spec import spec_hash

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ground_map = spec.ground.ground_map(f"{spec.source}: ground")
    regs: list = []
    started = time.perf_counter()

    if spec.drone.background is not None:
        from truebox.generator.extract.background import BackgroundModel

        background = BackgroundModel.from_plate(front.load_plate(spec.drone.background))
    else:
        background = front.median_background(spec.drone.video, fps=spec.fps)
    plate_bg = background.image

    def frames():
        # detection runs in a thread of its own too, a frame or two ahead of the fitter
        stream = front.iter_detections(spec, progress=progress, background=background)
        for det in front.prefetch(stream, depth=2, name="truebox-detect"):
            regs.append(det.registration)
            if not det.registration.ok:
                continue
            yield FrameInput(
                frame=int(det.frame.index), time_s=float(det.frame.time_s), image=det.plate_view, blobs=det.blobs,
                valid_mask=det.valid_mask, background=plate_bg,
            )  # fmt: skip

    sink = None
    on_frame = None
    if overlay:
        from truebox.generator.extract.overlay import OverlayWriter

        fps = spec.fps or 30.0
        sink = OverlayWriter(out / "overlay.mp4", fps=fps)
        on_frame = sink.on_frame
    fitter = OrientedBoxFitter(**_size_gate(spec, ground_map, background.size))
    if sink is not None:
        with sink:
            plate = track_frames(frames(), fitter=fitter, on_frame=on_frame)
    else:
        plate = track_frames(frames(), fitter=fitter)
    table = tracks_table(
        plate, ground_map, classes=spec.vehicles.classes, reference_points=spec.vehicles.reference_points,
        kinematics=spec.kinematics,
    )  # fmt: skip
    meta = dict(table.schema.metadata or {})
    meta[b"truebox.spec_hash"] = spec_hash(spec.source).encode()
    table = table.replace_schema_metadata(meta)
    tracks_path = out / "tracks.parquet"
    import pyarrow.parquet as pq

    _atomic_write(tracks_path, lambda p: pq.write_table(table, p))
    per_track = {}
    if table.num_rows:
        ids = table[T.TRACK_ID].to_numpy()
        conf = table[T.CONFIDENCE].to_numpy()
        for tid in np.unique(ids):
            sel = ids == tid
            per_track[str(int(tid))] = {
                "rows": int(sel.sum()),
                "class": table[T.CLASS][int(np.flatnonzero(sel)[0])].as_py(),
                "length_m": float(table[T.LENGTH_M].to_numpy()[sel][0]),
                "width_m": float(table[T.WIDTH_M].to_numpy()[sel][0]),
                "confidence_mean": float(np.mean(conf[sel])),
                "confidence_min": float(np.min(conf[sel])),
                "template_rows": int((conf[sel] > 0).sum()),
                "front_from_motion": bool(plate.front_known[plate.track_id == tid].all()),
            }
    info = {
        "spec": str(spec.source),
        "spec_hash": spec_hash(spec.source),
        "name": spec.name,
        "versions": _versions(),
        "schema_version": T.SCHEMA_VERSION,
        "registration": _registration_summary(regs),
        "shadow": _shadow_summary(fitter, ground_map, background.size),
        "counts": {
            "frames": len(regs),
            "tracks": len(per_track),
            "rows": int(table.num_rows),
            "visible_rows": int(np.sum(table[T.VISIBLE].to_numpy(zero_copy_only=False))) if table.num_rows else 0,
        },
        "tracks": per_track,
        "seconds": round(time.perf_counter() - started, 3),
        "overlay": "overlay.mp4" if overlay else None,
    }
    _atomic_write(out / "extract.json", lambda p: p.write_text(json.dumps(info, indent=2)))
    return tracks_path
