"""BackgroundModel (plate, temporal median of registered frames) and local_gain."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from truebox.generator.extract.background import BackgroundModel, local_gain
from truebox.generator.extract.types import Frame, Registration

W, H = 320, 192


def _road(seed=0):
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.normal(0, 1, (H // 8, W // 8, 3)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    return np.clip(110 + 20 * base, 0, 255).astype(np.uint8)


def test_from_plate_checks_and_expands_grey():
    bg = BackgroundModel.from_plate(np.full((10, 20), 7, np.uint8))
    assert bg.image.shape == (10, 20, 3) and bg.valid.all() and bg.size == (20, 10)
    with pytest.raises(ValueError, match="uint8"):
        BackgroundModel.from_plate(np.zeros((10, 20, 3), np.float32))


def test_median_removes_moving_vehicles_and_undoes_registration():
    road = _road()
    rng = np.random.default_rng(1)
    pairs = []
    for k in range(9):
        tx, ty = float(rng.uniform(-6, 6)), float(rng.uniform(-4, 4))
        Hpf = np.array([[1, 0, tx], [0, 1, ty], [0, 0, 1.0]])  # plate <- frame
        frame = cv2.warpAffine(road, np.array([[1, 0, -tx], [0, 1, -ty]]), (W, H), borderMode=cv2.BORDER_REFLECT)
        x = 20 + 30 * k  # a car in a different place in every sample
        cv2.rectangle(frame, (x, 80), (x + 40, 100), (250, 250, 250), -1)
        pairs.append((Frame(k, k / 10, frame), Registration(Hpf, 100, 0.0, True)))
    pairs.append((Frame(99, 9.9, np.zeros_like(road)), Registration(np.eye(3), 0, np.nan, False, "bad")))
    bg = BackgroundModel.from_median(pairs, plate_size=(W, H))
    assert bg.source == "median" and bg.n_samples == 9
    inner = (slice(10, H - 10), slice(10, W - 10))
    err = np.abs(bg.image[inner].astype(int) - road[inner].astype(int))
    assert np.percentile(err, 99) <= 3
    assert bg.valid[inner].all()


def test_median_needs_enough_frames():
    pairs = [(Frame(0, 0.0, _road()), Registration(np.eye(3), 100, 0.0, True))]
    with pytest.raises(ValueError, match="only 1 registered frames"):
        BackgroundModel.from_median(pairs)


def test_local_gain_follows_a_cloud_shadow_and_ignores_a_vehicle():
    road = _road().astype(np.float32)
    gain_true = np.ones((H, W), np.float32)
    gain_true[:, W // 2 :] = 0.6  # shadow edge down the middle
    frame = road * gain_true[..., None]
    frame[90:104, 60:100] = 250.0  # a bright car, 40 x 14 px
    g = local_gain(frame, road, np.ones((H, W), bool), window_px=61)
    assert g.shape == (H, W, 3)
    assert np.allclose(g[:, : W // 2 - 35], 1.0, atol=0.05)
    assert np.allclose(g[:, W // 2 + 35 :], 0.6, atol=0.05)
    assert np.allclose(g[90:104, 60:100], 1.0, atol=0.08)  # the car did not move the median


def test_local_gain_follows_vignetting_up_to_the_edge_of_coverage():
    road = _road().astype(np.float32)
    xx = np.arange(W, dtype=np.float32)[None, :]
    gain_true = np.broadcast_to(1.0 - 0.5 * (xx / W) ** 2, (H, W))  # darker towards the right
    frame = road * gain_true[..., None]
    valid = np.zeros((H, W), bool)
    valid[:, : W - 40] = True  # the frame does not cover the last 40 columns
    g = local_gain(frame, road, valid, window_px=61)
    edge = slice(W - 60, W - 40)
    assert np.allclose(g[20:-20, edge, 0], gain_true[20:-20, edge], atol=0.04)


def test_gain_code_from_uint8_tables_matches_the_float_log_ratio():
    from truebox.generator.extract.background import GAIN_CODE_SCALE, gain_code

    road = _road()
    frame = np.clip(road.astype(np.float32) * 0.7, 0, 255).astype(np.uint8)  # everything in shade
    valid = np.ones((H, W), bool)
    code8 = gain_code(frame, road, valid, 31, 15)
    codef = gain_code(frame.astype(np.float32), road.astype(np.float32), valid, 31, 15)
    assert code8.dtype == np.uint8 and np.abs(code8.astype(int) - codef.astype(int)).max() <= 1
    gain = np.exp((np.median(code8) - 128.0) / GAIN_CODE_SCALE)
    assert gain == pytest.approx(0.7 * (np.median(road) + 8 / 0.7) / (np.median(road) + 8), abs=0.02)
    with pytest.raises(ValueError, match="equal"):
        gain_code(frame[:, :-1], road, valid, 31)


def test_neutral_median_keeps_a_whole_window_at_the_image_edge_and_ignores_unknown_pixels():
    from truebox.generator.extract.background import neutral_median

    rng = np.random.default_rng(4)
    code = rng.integers(5, 15, (60, 80)).astype(np.uint8)  # the noise level of empty ground
    code[20:40, 0:8] = 200  # a vehicle at the left edge: 8 of the 11 columns a cut window keeps there
    valid = np.ones(code.shape, bool)
    med = neutral_median(code, valid, 21)
    assert med[30, 0] < 20 and med[30, 5] < 20  # the square moved inside holds 8 of 21 columns of it
    assert cv2.medianBlur(code, 21)[30, 0] == 200  # a window cut at the edge is mostly that vehicle
    assert np.array_equal(med[10:50, 10:70], cv2.medianBlur(code, 21)[10:50, 10:70])  # inside: the plain median
    # unknown pixels (bright, outside the frame's coverage) do not pull it either
    code2 = code.copy()
    code2[:, 60:] = 255
    valid2 = valid.copy()
    valid2[:, 60:] = False
    assert np.all(neutral_median(code2, valid2, 21)[:, 40:60] < 20)
    assert np.array_equal(code2[:, 60:], np.full((60, 20), 255, np.uint8))  # the input is left as it is
    with pytest.raises(ValueError, match="window_px"):
        neutral_median(code, valid, 20)
