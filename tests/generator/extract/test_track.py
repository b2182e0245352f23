"""Tracker on oriented boxes made here: ids, front from motion, continuous yaw, coasting."""

from __future__ import annotations

import numpy as np
import pytest

from truebox.generator.extract.track import Tracker
from truebox.generator.extract.types import OrientedBoxes


def boxes(centers, angles, L=80.0, W=35.0, occluded=None) -> OrientedBoxes:
    c = np.asarray(centers, float).reshape(-1, 2)
    a = np.asarray(angles, float)
    n = len(c)
    return OrientedBoxes(c, np.stack([np.cos(a), np.sin(a)], 1), np.full(n, L), np.full(n, W), np.full(n, 0.9),
                         np.zeros(n, bool), np.zeros(n, bool) if occluded is None else np.asarray(occluded), np.arange(n))  # fmt: skip


def test_front_is_decided_from_motion_and_kept_when_stopped():
    tr = Tracker(min_hits=2)
    flips = 0
    for k in range(60):
        x = 300.0 - 6.0 * min(k, 30)  # drives left, then stands
        # the box's forward sign is arbitrary (pointing right)
        st = tr.update(boxes([[x, 100.0]], [0.0]), k / 30.0)
        flips += int(st.flipped.sum())
    assert flips == 1
    assert st.front_known[0]
    assert st.forward_px[0] @ [-1.0, 0.0] > 0.99  # front points the way it drove
    assert len(np.unique(st.track_id)) == 1


def test_an_entering_vehicle_boxed_across_its_motion_gets_its_front_once_the_box_follows_the_motion():
    tr = Tracker(min_hits=2)
    flips = 0
    for k in range(30):
        x, y = 1270.0 - 5.0 * k, 250.0 + 0.2 * k  # drives left in from the right edge
        # while little of it shows, its box is wider than long: the box's axis lies across the motion
        across = k < 8
        st = tr.update(boxes([[x, y]], [np.pi / 2 if across else 0.0], L=20.0 if across else 80.0), k / 30.0)
        flips += int(st.flipped.sum())
        if across:
            assert not st.front_known[0]
    assert flips == 1 and st.front_known[0]
    assert st.forward_px[0] @ [-1.0, 0.0] > 0.99  # front points the way it drove


def test_yaw_stays_continuous_through_a_half_turn():
    tr = Tracker(min_hits=1)
    angles = []
    for k in range(90):
        a = np.deg2rad(2.0 * k)
        box_a = a + (np.pi if k % 7 == 3 else 0.0)  # boxes come with either sign
        st = tr.update(boxes([[200 + 60 * np.sin(a), 200 - 60 * np.cos(a)]], [box_a]), k / 30.0)
        angles.append(st.angle_rad[0])
    d = np.diff(np.unwrap(angles))
    assert np.abs(d).max() < np.deg2rad(5)
    assert np.unwrap(angles)[-1] - np.unwrap(angles)[0] == pytest.approx(np.deg2rad(178), abs=np.deg2rad(2))


def test_ids_survive_swapped_order_and_a_short_gap():
    tr = Tracker(min_hits=1, max_coast_s=1.0)
    for k in range(40):
        a_pos = [100.0 + 4 * k, 100.0]
        b_pos = [500.0 - 4 * k, 140.0]
        if 15 <= k < 25:  # b hidden for a third of a second
            st = tr.update(boxes([a_pos], [0.0]), k / 30.0)
            continue
        order = [a_pos, b_pos] if k % 2 else [b_pos, a_pos]
        st = tr.update(boxes(order, [0.0, np.pi]), k / 30.0)
        ids = {tuple(np.round(c)): i for c, i in zip(st.center_px[st.measured], st.track_id[st.measured])}
        if k == 0:
            first = (ids[tuple(np.round(a_pos))], ids[tuple(np.round(b_pos))])
        else:
            assert (ids[tuple(np.round(a_pos))], ids[tuple(np.round(b_pos))]) == first


def test_unmatched_track_is_dropped_after_coasting():
    tr = Tracker(min_hits=1, max_coast_s=0.2)
    for k in range(5):
        tr.update(boxes([[50.0 + k, 50.0]], [0.0]), k / 30.0)
    st = tr.update(boxes(np.zeros((0, 2)), np.zeros(0)), 5 / 30.0)
    assert len(st) == 1 and not st.measured[0]
    st = tr.update(boxes(np.zeros((0, 2)), np.zeros(0)), 1.0)
    assert len(st) == 0


def test_bad_box_arrays_are_rejected():
    tr = Tracker()
    bad = OrientedBoxes(np.zeros((2, 2)), np.zeros((1, 2)), np.ones(2), np.ones(2), np.ones(2), np.zeros(2, bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match="forward_px"):
        tr.update(bad, 0.0)
