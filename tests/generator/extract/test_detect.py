"""MotionDetector on seeded scenes: vehicles found and measured, distractors and ghosts rejected."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from truebox.generator.extract.background import BackgroundModel
from truebox.generator.extract.detect import MotionDetector
from truebox.generator.groundmap import GroundMap
from truebox.generator.spec import VehicleClass

W, H = 800, 480
PPM = 10.0  # plate pixels per metre
CLASSES = {"car": VehicleClass(), "truck": VehicleClass(max_length_m=20.0, height_m=3.5)}


def _road(seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.normal(0, 1, (H // 6, W // 6, 3)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    img = np.clip(105 + 12 * base + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    cv2.line(img, (0, H // 2), (W, H // 2), (225, 225, 225), 2)  # lane paint
    return img


def _car(img, centre, length_m, width_m, angle_deg, colour):
    rect = (centre, (length_m * PPM, width_m * PPM), angle_deg)
    cv2.fillConvexPoly(img, np.round(cv2.boxPoints(rect)).astype(np.int32), colour)
    a = np.deg2rad(angle_deg)
    ahead = np.array([np.cos(a), np.sin(a)])
    # dark windscreen glass across the body
    wind = (tuple(np.array(centre) + 0.8 * PPM * ahead), (0.5 * PPM, 0.8 * width_m * PPM), angle_deg)
    cv2.fillConvexPoly(img, np.round(cv2.boxPoints(wind)).astype(np.int32), (40, 40, 45))
    # a road-coloured sunroof: a hole the fill must close
    roof = (tuple(np.array(centre) - 0.5 * PPM * ahead), (0.4 * PPM, 0.4 * PPM), angle_deg)
    cv2.fillConvexPoly(img, np.round(cv2.boxPoints(roof)).astype(np.int32), (105, 105, 105))


def _noisy(img, rng, sigma=2.0):
    return np.clip(img.astype(np.float32) + rng.normal(0, sigma, img.shape), 0, 255).astype(np.uint8)


def _detector(plate, **kw):
    return MotionDetector(BackgroundModel.from_plate(plate), GroundMap.from_scale(PPM), CLASSES, **kw)


def _centres(blobs):
    return sorted(tuple(np.round(c).astype(int)) for c in blobs.centroid_px)


def test_vehicles_found_and_measured_in_metres():
    plate = _road()
    rng = np.random.default_rng(1)
    frame = plate.copy()
    _car(frame, (200, 120), 4.5, 1.8, 20, (215, 215, 220))
    _car(frame, (560, 360), 12.0, 2.5, -5, (60, 60, 150))  # truck
    blobs = _detector(plate).detect(_noisy(frame, rng), 3, 0.3)
    assert len(blobs) == 2 and blobs.frame == 3 and blobs.time_s == 0.3
    order = np.argsort(blobs.length_m)
    # blob extents include the edge blur, about 0.2 m on each side
    assert blobs.length_m[order] == pytest.approx([4.9, 12.4], abs=0.5)
    assert blobs.width_m[order] == pytest.approx([2.2, 2.9], abs=0.4)
    assert blobs.area_m2[order[0]] == pytest.approx(4.9 * 2.2, rel=0.2)
    u0, v0, u1, v1 = blobs.boxes_xyxy[order[0]]
    assert u0 <= 200 - 18 and u1 >= 200 + 18 and v0 <= 110 and v1 >= 130
    m = blobs.masks[order[0]]
    assert m.shape == (int(v1 - v0), int(u1 - u0)) and m.dtype == bool
    assert m.sum() == pytest.approx(4.9 * 2.2 * PPM * PPM, rel=0.25)
    assert not blobs.touches_edge.any()


def test_two_vehicles_side_by_side_stay_two():
    plate = _road()
    frame = plate.copy()
    _car(frame, (400, 200), 4.5, 1.8, 0, (215, 215, 220))
    _car(frame, (400, 223), 4.5, 1.8, 0, (70, 70, 160))  # 0.5 m gap
    blobs = _detector(plate).detect(_noisy(frame, np.random.default_rng(2)), 0, 0.0)
    assert len(blobs) == 2
    c = sorted(_centres(blobs), key=lambda uv: uv[1])  # top to bottom (their u differ by sub-pixel noise)
    assert abs(c[0][1] - 200) <= 3 and abs(c[1][1] - 223) <= 3


def test_pedestrian_crowd_and_cyclist_shadow_are_not_vehicles():
    plate = _road()
    rng = np.random.default_rng(3)
    frame = plate.copy()
    for _ in range(40):  # a crowd: 0.5 m people, about 0.4 m apart
        c = (int(300 + rng.integers(0, 60)), int(150 + rng.integers(0, 50)))
        cv2.circle(frame, c, 2, tuple(int(v) for v in rng.integers(0, 255, 3)), -1)
    cv2.ellipse(frame, (600, 100), (9, 2), 30, 0, 360, (60, 60, 60), -1)  # a bicycle's shadow
    cv2.line(frame, (100, 400), (180, 400), (255, 255, 255), 1)  # a paint glint
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0)
    assert len(blobs) == 0


def test_cloud_shadow_is_not_a_vehicle_and_a_car_inside_it_is_found():
    plate = _road()
    rng = np.random.default_rng(4)
    frame = plate.astype(np.float32)
    xx = np.arange(W, dtype=np.float32)[None, :]
    shade = 1.0 - 0.4 / (1.0 + np.exp(-(xx - 420.0) / 6.0))  # a sharp-edged shadow over the right half
    frame = frame * shade[..., None]
    frame = np.clip(frame, 0, 255).astype(np.uint8)
    _car(frame, (640, 300), 4.5, 1.8, 60, (40, 110, 40))  # shaded green car
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0)
    assert len(blobs) == 1
    assert np.hypot(*(blobs.centroid_px[0] - (640, 300))) < 4


def test_parked_vehicle_in_plate_is_not_detected_and_its_ghost_is_suppressed():
    road = _road()
    plate = road.copy()
    _car(plate, (150, 380), 4.5, 1.8, 0, (40, 40, 170))  # parked when the plate was taken
    det = _detector(plate)
    rng = np.random.default_rng(5)
    parked = plate.copy()
    assert len(det.detect(_noisy(parked, rng), 0, 0.0)) == 0
    left = road.copy()  # the parked car has gone: the plate now shows a car where the road is
    _car(left, (500, 120), 4.5, 1.8, 0, (210, 210, 210))  # and another car drives past
    for k in range(1, 6):
        blobs = det.detect(_noisy(left, rng), k, k / 10)
        assert len(blobs) == 1, k
        assert np.hypot(*(blobs.centroid_px[0] - (500, 120))) < 4


def test_stopped_vehicle_not_in_plate_stays_detected():
    plate = _road()
    det = _detector(plate)
    rng = np.random.default_rng(6)
    frame = plate.copy()
    _car(frame, (300, 300), 4.5, 1.8, 45, (200, 200, 60))
    for k in range(8):
        assert len(det.detect(_noisy(frame, rng), k, k / 10)) == 1, k


def test_edge_roi_and_bad_inputs():
    plate = _road()
    frame = plate.copy()
    _car(frame, (12, 240), 4.5, 1.8, 0, (220, 220, 220))  # cut by the plate edge
    _car(frame, (600, 240), 4.5, 1.8, 0, (220, 220, 220))
    valid = np.ones((H, W), bool)
    blobs = _detector(plate).detect(frame, 0, 0.0, valid_mask=valid)
    assert len(blobs) == 2 and blobs.touches_edge.sum() == 1
    assert len(_detector(plate, roi=(300, 0, 500, 480)).detect(frame, 0, 0.0)) == 1
    with pytest.raises(ValueError, match="frame 7: plate_image"):
        _detector(plate).detect(frame[:100], 7, 0.0)
    with pytest.raises(ValueError, match="frame 7: valid_mask"):
        _detector(plate).detect(frame, 7, 0.0, valid_mask=valid[:10])


def _grass(seed=0) -> np.ndarray:
    """Ground with fine texture (grass, gravel): what a cast shadow keeps and a vehicle body hides."""
    rng = np.random.default_rng(seed)
    fine = cv2.resize(rng.normal(0, 1, (H // 2, W // 2, 1)).astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    return np.clip(np.array([70, 110, 90], np.float32) + 30 * fine[..., None] + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)


def _shadow(img, centre, length_m, width_m, angle_deg, gain=0.55):
    m = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(m, np.round(cv2.boxPoints((centre, (length_m * PPM, width_m * PPM), angle_deg))).astype(np.int32), 1)
    out = img.astype(np.float32)
    out[m > 0] *= gain
    return np.clip(out, 0, 255).astype(np.uint8)


def test_gain_ramp_at_the_edge_of_coverage_is_not_a_vehicle():
    plate = _road()
    rng = np.random.default_rng(7)
    edge = W - 30  # the frame covers the plate up to here
    valid = np.ones((H, W), bool)
    valid[:, edge:] = False
    xx = np.arange(W, dtype=np.float32)[None, :]
    yy = np.arange(H, dtype=np.float32)[:, None]
    # a smooth brightening rising steeply into part of the coverage edge, faster than
    # the illumination estimate follows (vignetting, glare)
    ramp = 1.0 + 0.7 * np.clip((xx - (edge - 60)) / 60.0, 0, 1) ** 2 * np.exp(-0.5 * ((yy - 160.0) / 40.0) ** 2)
    frame = np.clip(plate.astype(np.float32) * ramp[..., None], 0, 255).astype(np.uint8)
    _car(frame, (300, 300), 4.5, 1.8, 30, (200, 60, 60))
    frame = _noisy(frame, rng)
    frame[:, edge:] = 0
    assert len(_detector(plate, ground_ncc=None).detect(frame, 0, 0.0, valid)) == 2  # without the test: a false blob
    blobs = _detector(plate).detect(frame, 0, 0.0, valid)
    assert len(blobs) == 1
    assert np.hypot(*(blobs.centroid_px[0] - (300, 300))) < 4


def test_cast_shadow_is_not_a_vehicle_and_a_car_keeps_its_pixels():
    plate = _grass()
    rng = np.random.default_rng(8)
    frame = _shadow(plate, (200, 150), 4.5, 1.8, 0)  # the shadow of a vehicle outside the view
    frame = _shadow(frame, (560, 330), 4.5, 1.8, 20)
    _car(frame, (560, 310), 4.5, 1.8, 20, (200, 200, 205))  # a car with its shadow beside it
    assert len(_detector(plate, ground_ncc=None).detect(_noisy(frame, rng), 0, 0.0)) == 2
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0)
    assert len(blobs) == 1
    car = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(car, np.round(cv2.boxPoints(((560, 310), (45, 18), 20))).astype(np.int32), 1)
    u0, v0, u1, v1 = blobs.boxes_xyxy[0].astype(int)
    mask = np.zeros((H, W), bool)
    mask[v0:v1, u0:u1] = blobs.masks[0]
    assert mask[car > 0].mean() > 0.97  # the fitter gets the whole body


def test_car_standing_on_a_crossing_is_not_taken_for_a_ghost():
    plate = _road()
    for x in range(200, 420, 20):  # zebra stripes that cross the car's outline
        cv2.rectangle(plate, (x, 250), (x + 9, 330), (230, 230, 230), -1)
    det = _detector(plate)
    rng = np.random.default_rng(9)
    frame = plate.copy()
    _car(frame, (300, 290), 4.5, 1.8, 0, (110, 110, 115))  # road-grey car: its own outline is faint
    for k in range(8):
        assert len(det.detect(_noisy(frame, rng), k, k / 10)) == 1, k


def test_shadow_arriving_before_its_vehicle_is_not_reported_and_an_entering_car_is():
    plate = _road()
    rng = np.random.default_rng(10)
    frame = _shadow(plate, (12, 150), 3.5, 1.6, 0)  # the vehicle itself is still outside the view
    _car(frame, (W - 12, 330), 4.5, 1.8, 0, (200, 200, 60))  # a car half in view: glass and paint show
    frame = _noisy(frame, rng)
    assert len(_detector(plate, ground_ncc=None).detect(frame, 0, 0.0)) == 2
    blobs = _detector(plate).detect(frame, 0, 0.0)
    assert len(blobs) == 1 and bool(blobs.touches_edge[0])
    assert blobs.centroid_px[0][0] > W - 40 and abs(blobs.centroid_px[0][1] - 330) < 4


def test_white_car_with_road_dark_windows_is_not_cut_in_two():
    # Plain asphalt; the glass is the road's grey and spans all but the body's thin
    # sides, so bonnet and boot are two strong cores with weak glass between them, as a
    # gap between two cars would be. Work grid at plate resolution, unblurred: the
    # sides stay thin enough for the opening to part the cores.
    rng = np.random.default_rng(11)
    plate = np.clip(100 + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)
    frame = plate.copy()
    body = ((400, 240), (4.6 * PPM, 1.8 * PPM), 0)
    cv2.fillConvexPoly(frame, np.round(cv2.boxPoints(body)).astype(np.int32), (235, 235, 235))
    cv2.rectangle(frame, (392, 233), (408, 247), (96, 96, 100), -1)  # 1.6 m of glass and roof, 0.2 m white sides
    frame = _noisy(frame, rng)
    kw = dict(work_px_per_m=PPM, blur_frame=False)
    halves = _detector(plate, cut_max_strong=1.0, **kw).detect(frame, 0, 0.0)  # the median rule alone
    blobs = _detector(plate, **kw).detect(frame, 0, 0.0)
    assert len(halves) == 2 and np.all(halves.length_m < 2.6)  # what the fraction rule prevents
    assert len(blobs) == 1
    assert blobs.length_m[0] == pytest.approx(4.6, abs=0.3)


def test_lighting_reused_between_estimates_follows_an_exposure_step():
    plate = _road()
    rng = np.random.default_rng(12)
    fresh, reused = _detector(plate, light_every=1), _detector(plate, light_every=3)
    for k, (gain, x) in enumerate([(1.0, 200), (1.25, 204), (0.8, 208), (1.0, 212)]):  # exposure jumps each frame
        frame = plate.copy()
        _car(frame, (x, 150), 4.5, 1.8, 0, (200, 60, 60))
        frame = _noisy(np.clip(frame.astype(np.float32) * gain, 0, 255).astype(np.uint8), rng)
        a, b = fresh.detect(frame, k, k / 10), reused.detect(frame, k, k / 10)
        assert len(a) == len(b) == 1, k
        assert np.abs(a.boxes_xyxy - b.boxes_xyxy).max() <= 2, k
    with pytest.raises(ValueError, match="light_every"):
        _detector(plate, light_every=0)


def test_shadow_parted_from_its_vehicle_is_not_a_vehicle():
    # Plain asphalt (no texture for the shadow to keep): the shadow is told from a
    # body only by its even grey dimming, which counts beside a vehicle-sized blob.
    rng = np.random.default_rng(12)
    plate = np.clip(100 + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)
    frame = plate.copy()
    _car(frame, (400, 240), 4.5, 1.8, 0, (200, 200, 205))
    frame = _shadow(frame, (397, 240 + 9 + 6.5 + 7.5), 4.2, 1.5, 0, gain=0.5)  # 0.65 m of road between them
    frame = _noisy(frame, rng)
    alone = _detector(plate, beside_m=0).detect(frame, 0, 0.0)
    assert len(alone) == 2  # two blobs: the shadow on its own passes the ground test
    blobs = _detector(plate).detect(frame, 0, 0.0)
    assert len(blobs) == 1
    assert np.hypot(*(blobs.centroid_px[0] - (400, 240))) < 3
    assert blobs.length_m[0] == pytest.approx(4.9, abs=0.4)


def test_trailer_is_not_cut_off_its_cab_along_its_own_shadow():
    # A white trailer over a white crossing band (no difference there) and its dark
    # shadow along its side, parted by a pixel of road: the two-way distance is weak
    # on that edge, and a line along it and across the band would cut the trailer's
    # rear off the rest (cab and shadow).
    rng = np.random.default_rng(13)
    plate = np.clip(100 + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)
    cv2.rectangle(plate, (300, 190), (500, 201), (230, 230, 230), -1)
    frame = _shadow(plate, (421, 190), 1.5, 9.0, 0, gain=0.5)
    cv2.rectangle(frame, (388, 140), (412, 214), (235, 235, 235), -1)  # trailer, rear up
    cv2.rectangle(frame, (388, 215), (412, 234), (40, 110, 40), -1)  # cab
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0)
    assert len(blobs) == 1
    assert blobs.length_m[0] == pytest.approx(9.5, abs=0.5)


def test_a_failed_ground_test_is_repeated_only_for_a_blob_that_stays_put():
    det = _detector(_road())
    det._rejected = [(100, 50, 140, 70, 1, 600)]  # tested and failed one frame ago
    assert det._rejected_entry((100, 50, 140, 70), 610) == (100, 50, 140, 70, 1, 600)  # a shadow that stays
    assert det._rejected_entry((102, 50, 142, 70), 600) is None  # 2 px on: a vehicle driving on is tested afresh
    assert det._rejected_entry((100, 50, 140, 70), 660) is None  # its area changed: something came out of it
    det._rejected = [(100, 50, 140, 70, 3, 600)]
    assert det._rejected_entry((100, 50, 140, 70), 600) is None  # the verdict is kept 3 frames at most


class _PlateSource:
    """A frame already on the plate grid that hands the detector its work grid whole or in parts (as front's does)."""

    def __init__(self, frame, det):
        self.work = cv2.resize(frame, det.work_size, interpolation=cv2.INTER_AREA)
        self.boxes = []

    def full(self):
        self.boxes.append(None)
        return self.work, np.ones(self.work.shape[:2], bool)

    def valid(self):
        return np.ones(self.work.shape[:2], bool)

    def warp(self, box):
        x0, y0, x1, y1 = box
        self.boxes.append(box)
        return self.work[y0:y1, x0:x1].copy()

    def coarse(self):
        h, w = self.work.shape[:2]
        pad = cv2.copyMakeBorder(self.work, 0, h % 2, 0, w % 2, cv2.BORDER_REPLICATE)
        return cv2.resize(pad, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)


def _same(a, b):
    return len(a) == len(b) and np.array_equal(a.boxes_xyxy, b.boxes_xyxy) and all(np.array_equal(x, y) for x, y in zip(a.masks, b.masks))


def test_tile_path_gives_the_blobs_of_the_whole_grid_and_finds_a_car_that_appears():
    plate = _road(5)
    rng = np.random.default_rng(21)
    whole, tiles = _detector(plate, tile_path=False), _detector(plate)
    n_parts = 0
    for k in range(9):
        frame = plate.copy()
        _car(frame, (150 + 9 * k, 120), 4.5, 1.8, 5, (215, 215, 220))
        _car(frame, (600 - 7 * k, 350), 12.0, 2.5, -3, (60, 60, 150))
        if k >= 4:  # appears in the middle of the road, far from anything seen before, between lighting estimates
            _car(frame, (420, 60), 4.5, 1.8, 90, (40, 130, 40))
        frame = _noisy(frame, rng)
        src = _PlateSource(frame, tiles)
        a, b = whole.detect(src.work, k, k / 10), tiles.detect(src, k, k / 10)
        assert _same(a, b), k
        assert len(b) == (3 if k >= 4 else 2), k
        if k % 3:  # between lighting estimates: parts only, far less than the grid
            assert None not in src.boxes and src.boxes, k
            ww, wh = tiles.work_size
            assert sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in src.boxes) < 0.5 * ww * wh, k
            n_parts += 1
        else:
            assert src.boxes == [None], k
    assert n_parts == 6
    assert any(abs(c[0] - 420) < 5 and abs(c[1] - 60) < 5 for c in _centres(b))


def test_tile_path_leaves_for_the_whole_grid_on_a_busy_frame():
    plate = _road(6)
    rng = np.random.default_rng(22)
    whole, tiles = _detector(plate, tile_path=False), _detector(plate, max_tile_fraction=0.1)
    for k in range(3):
        frame = plate.copy()
        for j in range(6):
            _car(frame, (80 + 120 * j + 5 * k, 120 + 40 * (j % 3)), 4.5, 1.8, 0, (215, 215, 220))
        frame = _noisy(frame, rng)
        src = _PlateSource(frame, tiles)
        a, b = whole.detect(src.work, k, 0.0), tiles.detect(src, k, 0.0)
        assert _same(a, b) and len(b) == 6, k
        assert None in src.boxes, k  # too much of the grid in candidates: warped whole
    with pytest.raises(ValueError, match="max_tile_fraction"):
        _detector(plate, max_tile_fraction=1.5)


def test_rounded_median_and_its_margin_are_those_of_numpy():
    from truebox.generator.extract.detect import _rounded_median

    rng = np.random.default_rng(23)
    for t in range(400):
        n = int(rng.integers(1, 40))
        d = (rng.normal(0, 2, (3, n)) + rng.uniform(-3, 3)).round().astype(np.int16)
        m, margin = _rounded_median(d)
        want = np.round(np.median(d, axis=1)).astype(np.int16)  # halves to even
        assert np.array_equal(m, want), t
        below, upto = (d <= want[:, None] - 1).mean(axis=1), (d <= want[:, None]).mean(axis=1)
        assert margin == pytest.approx(min(0.5, float(np.minimum(0.5 - below, upto - 0.5).min()))), t
    assert _rounded_median(np.array([[1, 2, 2, 3]], np.int16)) == (np.array([2], np.int16), 0.25)
    assert _rounded_median(np.array([[1, 2]], np.int16))[1] == 0.0  # between two values: too close to call


def test_rectangle_from_the_outline_is_the_rectangle_of_all_pixels():
    from truebox.generator.extract.detect import _rect_size

    rng = np.random.default_rng(24)
    for t in range(300):
        m = np.zeros((40, 90), np.uint8)
        rect = ((45 + rng.uniform(-5, 5), 20 + rng.uniform(-3, 3)), (rng.uniform(1, 80), rng.uniform(1, 25)), rng.uniform(0, 180))
        cv2.fillConvexPoly(m, np.round(cv2.boxPoints(rect)).astype(np.int32), 1)
        m[rng.random(m.shape) < rng.uniform(0, 0.3)] = 0  # holes and ragged edges
        n, lab = cv2.connectedComponents(m, connectivity=4)
        if n < 2:
            continue
        crop = lab == 1 + np.argmax(np.bincount(lab.ravel())[1:])
        ys, xs = np.nonzero(crop)
        assert _rect_size(crop) == cv2.minAreaRect(np.stack([xs, ys], 1).astype(np.float32))[1], t


def test_grey_car_beside_its_shadow_is_found():
    # Plain asphalt; a car painted a little darker than the road (its body dims the
    # ground evenly, as a shadow would) with its cast shadow against one side.
    rng = np.random.default_rng(14)
    plate = np.clip(100 + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)
    frame = _shadow(plate, (400, 240 + 9 + 6), 4.5, 1.2, 0, gain=0.5)
    cv2.rectangle(frame, (378, 231), (422, 249), (88, 88, 90), -1)  # body, 4.5 m x 1.9 m
    cv2.rectangle(frame, (390, 234), (412, 246), (45, 42, 40), 2)  # the window ring round the roof
    cv2.line(frame, (384, 231), (384, 249), (70, 70, 72), 1)  # the boot lid's edge
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0)
    assert len(blobs) == 1
    assert abs(blobs.centroid_px[0][0] - 400) < 4 and 235 <= blobs.centroid_px[0][1] <= 252


def test_structure_inside_a_blob_tells_a_body_from_dimmed_ground():
    # Textured ground; a blob 40 x 18 px. Dimmed ground (a shadow) keeps the ground's
    # fine texture, scaled down; a body has edges of its own inside its outline.
    rng = np.random.default_rng(15)
    ground = np.clip(100 + 6 * rng.normal(0, 1, (60, 80)), 0, 255).astype(np.float32)
    inside = np.zeros(ground.shape, bool)
    inside[21:39, 20:60] = True
    ring = ~cv2.dilate(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    noisy = lambda img: img + rng.normal(0, 2, img.shape).astype(np.float32)  # noqa: E731
    shadow = ground.copy()
    shadow[inside] *= 0.6
    body = ground.copy()
    body[inside] = 88.0
    cv2.rectangle(body, (30, 24), (50, 35), 40.0, 2)  # the window ring
    assert not MotionDetector._structured(noisy(shadow), ground, inside, ring)
    assert MotionDetector._structured(noisy(body), ground, inside, ring)
    # the body's outline alone is no structure: a flat blob dims evenly up to its edge
    flat = ground.copy()
    flat[inside] = 88.0
    assert not MotionDetector._structured(noisy(flat), ground, inside, ring)


def test_a_body_found_in_the_last_frame_does_not_turn_into_ground_in_place():
    plate = _road()
    det = _detector(plate)
    rng = np.random.default_rng(12)
    frame = plate.copy()
    _car(frame, (300, 300), 4.5, 1.8, 30, (190, 190, 195))
    assert len(det.detect(_noisy(frame, rng), 0, 0.0)) == 1
    # from now on the ground test finds no body in any blob (as it may, now and then, in a
    # standing car whose mask wavers over markings): the car found before stays, a new one does not
    det._has_body = lambda *a, **k: False
    for k in range(1, 12):
        if k == 5:
            _car(frame, (600, 120), 4.5, 1.8, 0, (60, 60, 150))
        blobs = det.detect(_noisy(frame, rng), k, k / 10)
        assert len(blobs) == 1, k
        assert np.hypot(*(blobs.centroid_px[0] - (300, 300))) < 4


def test_a_light_truck_at_the_plate_edge_is_masked_whole():
    # A light truck whose rear has just come in at the plate's left edge, a car on each
    # side of it at the same edge: together they fill most of the half of a noise window
    # that lies inside the plate there, and a window cut at the edge would raise the
    # threshold to theirs and leave the truck's rear out of its mask.
    plate = _road(3)
    rng = np.random.default_rng(5)
    frame = plate.copy()
    truck = ((2 + 40.0, 200.0), (80.0, 26.0), 0.0)  # 8 m x 2.6 m, its rear 2 px inside the edge
    cv2.fillConvexPoly(frame, np.round(cv2.boxPoints(truck)).astype(np.int32), (200, 200, 200))
    frame = _shadow(frame, (2 + 40.0, 182.0), 8.0, 1.2, 0.0)  # its shadow beside it
    cv2.fillConvexPoly(frame, np.round(cv2.boxPoints(((2 + 22.5, 235.0), (45.0, 18.0), 0.0))).astype(np.int32), (60, 70, 160))
    valid = np.ones((H, W), bool)
    valid[:, :1] = False  # the frame's coverage begins a pixel in
    blobs = _detector(plate).detect(_noisy(frame, rng), 0, 0.0, valid_mask=valid)
    body = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(body, np.round(cv2.boxPoints(((2 + 40.0, 200.0), (74.0, 20.0), 0.0))).astype(np.int32), 1)
    covered = np.zeros((H, W), bool)
    for (u0, v0, u1, v1), m in zip(blobs.boxes_xyxy.astype(int), blobs.masks):
        covered[v0:v1, u0:u1] |= m
    assert covered[body > 0].mean() > 0.97
