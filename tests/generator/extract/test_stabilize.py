"""Stabilizer against known homographies: accuracy, moving objects, refinements, failures."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from truebox.generator.extract.stabilize import Stabilizer, valid_mask_for, warp_to_plate
from truebox.generator.extract.types import Frame, Registration
from truebox.generator.geometry import apply_homography

W, H = 640, 384


def _plate(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.normal(0, 1, (H // 8, W // 8, 3)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    img = np.clip(110 + 25 * base + rng.normal(0, 4, (H, W, 3)), 0, 255).astype(np.uint8)
    for _ in range(20):
        p1 = tuple(int(v) for v in rng.integers(0, [W, H]))
        p2 = tuple(int(v) for v in rng.integers(0, [W, H]))
        cv2.line(img, p1, p2, (235, 235, 235), 2)
    return img


def _H(rot_deg, scale, tilt_deg, tx, ty) -> np.ndarray:
    """plate <- frame: rotation, scale and a gimbal-like tilt about the image centre, then a shift."""
    a = np.deg2rad(rot_deg)
    c = np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1.0]])
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    P = np.eye(3)
    P[2, 0] = np.tan(np.deg2rad(tilt_deg)) / W
    T = np.array([[1, 0, W / 2 + tx], [0, 1, H / 2 + ty], [0, 0, 1.0]])
    return T @ P @ R @ np.diag([scale, scale, 1.0]) @ c


def _frame(plate, Hpf, rng, index=0, gain=1.0, cars=0):
    img = cv2.warpPerspective(plate, np.linalg.inv(Hpf), (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    for _ in range(cars):
        x, y = (int(v) for v in rng.integers(40, [W - 100, H - 60]))
        cv2.rectangle(img, (x, y), (x + 60, y + 24), tuple(int(v) for v in rng.integers(0, 255, 3)), -1)
    img = np.clip(img.astype(np.float32) * gain + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    return Frame(index, index / 30.0, img)


def _err(H_est, H_true) -> float:
    g = np.stack(np.meshgrid(np.linspace(0.1 * W, 0.9 * W, 12), np.linspace(0.1 * H, 0.9 * H, 8)), -1).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((apply_homography(H_est, g) - apply_homography(H_true, g)) ** 2, axis=1))))


@pytest.fixture(scope="module")
def plate():
    return _plate(0)


@pytest.mark.parametrize("method,k", [("orb", 1), ("sift", 1), ("orb", 2)])
def test_sequence_registers_to_a_tenth_of_a_pixel(plate, method, k):
    rng = np.random.default_rng(1)
    stab = Stabilizer(plate, method=method, refine_downscale=k)
    assert stab.refine_downscale == k
    for i in range(4 if (method, k) == ("orb", 1) else 2):
        Ht = _H(2.0 * np.sin(i), 1 + 0.01 * np.cos(i), 4.0 * np.sin(i / 2 + 1), 6 * i, -3 * i)
        reg = stab.estimate(_frame(plate, Ht, rng, i, gain=1.0 + 0.05 * i, cars=4))
        assert reg.ok, reg.reason
        assert reg.inliers >= 40
        assert _err(reg.H_plate_from_frame, Ht) < 0.1


def test_ecc_refinement_and_coarse_only(plate):
    rng = np.random.default_rng(2)
    Ht = _H(1.0, 1.005, 2.0, 8, 5)
    fr = _frame(plate, Ht, rng)
    ecc = Stabilizer(plate, refine="ecc", ecc_scale=0.5).estimate(fr)
    assert ecc.ok, ecc.reason
    assert _err(ecc.H_plate_from_frame, Ht) < 0.3
    coarse = Stabilizer(plate, refine=None, downscale=1.0).estimate(fr)
    assert coarse.ok
    assert _err(coarse.H_plate_from_frame, Ht) < 3.0


def test_moving_mask_excludes_points(plate):
    stab = Stabilizer(plate)
    everything = np.ones((H, W), bool)
    reg = stab.estimate(_frame(plate, _H(0.5, 1, 0, 2, 1), np.random.default_rng(3)), moving_mask_plate=everything)
    assert not reg.ok
    with pytest.raises(ValueError, match="moving_mask_plate"):
        stab.estimate(_frame(plate, np.eye(3), np.random.default_rng(3)), moving_mask_plate=np.ones((3, 3), bool))


def test_frame_of_another_scene_is_not_registered(plate):
    stab = Stabilizer(plate)
    reg = stab.estimate(_frame(_plate(99), np.eye(3), np.random.default_rng(4)))
    assert not reg.ok
    assert reg.reason
    with pytest.raises(ValueError, match="unregistered"):
        warp_to_plate(np.zeros((H, W, 3), np.uint8), reg, (W, H))


def test_plain_plate_is_refused():
    with pytest.raises(ValueError, match="too plain"):
        Stabilizer(np.full((H, W, 3), 90, np.uint8))


def test_warp_and_valid_mask_cover_the_frame_footprint():
    Ht = np.array([[1.0, 0, 100], [0, 1.0, 50], [0, 0, 1]])
    reg = Registration(Ht, 100, 0.0, True)
    img = np.full((100, 200, 3), 200, np.uint8)
    out = warp_to_plate(img, reg, (W, H))
    assert out.shape == (H, W, 3)
    assert out[60:140, 110:290].min() == 200 and out[:40].max() == 0
    m = valid_mask_for(reg, (200, 100), (W, H), margin_px=2)
    assert m[55:145, 105:295].all() and not m[:50].any() and not m[:, :100].any()


def test_a_region_of_the_warp_is_that_crop_of_the_whole(plate):
    Hpf = _H(3.0, 1.02, 4.0, 7.3, -5.1)
    img = cv2.warpPerspective(plate, np.linalg.inv(Hpf), (plate.shape[1], plate.shape[0]))
    reg = Registration(Hpf, 100, 0.0, True)
    size = (plate.shape[1], plate.shape[0])
    whole = warp_to_plate(img, reg, size)
    for box in [(0, 0, 64, 64), (37, 11, 190, 97), (size[0] - 50, size[1] - 30, size[0], size[1])]:
        x0, y0, x1, y1 = box
        part = warp_to_plate(img, reg, size, region=box)
        assert part.shape == whole[y0:y1, x0:x1].shape
        # the same samples, up to the rounding of the shifted coordinates in the interpolation table
        assert np.abs(part.astype(int) - whole[y0:y1, x0:x1]).max() <= 1
    with pytest.raises(ValueError, match="region"):
        warp_to_plate(img, reg, size, region=(10, 10, size[0] + 1, 20))
