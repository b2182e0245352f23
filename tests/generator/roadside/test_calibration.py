import json
from dataclasses import replace
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest

from truebox.generator.geometry import apply_homography
from truebox.generator.roadside.calibration import CalibrationError, RoadsideCalibration, calibrate, calibrate_points
from truebox.generator.roadside.homography import CorrespondenceError
from truebox.generator.roadside.labels import TrackSeries, label_frame
from truebox.generator.roadside.lens import LensModel
from truebox.generator.roadside.pose import PoseError, camera_angles
from truebox.generator.spec import SpecError, VehicleClass, parse_spec
from truebox.schemas import tracks as T

from ._camera import DIST, H_GROUND_FROM_PLATE, K, PX_PER_M, R_TRUE, SIZE, T_TRUE, ground_points, pinhole_scene, tracks_table


def _correspondences(rng, n=13, noise=1.0, misclick=(5, 30.0)):
    g = ground_points(rng, n)
    plate = apply_homography(np.linalg.inv(H_GROUND_FROM_PLATE), g)
    raw, _ = cv2.projectPoints(np.column_stack([g, np.zeros(n)]), cv2.Rodrigues(R_TRUE)[0], T_TRUE, K, DIST)
    raw = raw[:, 0] + rng.normal(0, noise, (n, 2))
    if misclick is not None:
        i, d = misclick
        raw[i] += [d * 0.8, d * 0.6]
    return np.column_stack([plate, raw])


def _spec(tmp_path, corr):
    raw = {
        "name": "t",
        "drone": {"video": "d.mp4", "background": "median"},
        "ground": {"px_per_m": PX_PER_M, "origin_px": [1000.0, 1000.0]},
        "roadside": {
            "video": "r.mp4", "image_size": list(SIZE),
            "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
            "distortion": DIST.tolist(), "correspondences": corr.tolist(), "time_offset_s": 0.25,
        },
    }  # fmt: skip
    return parse_spec(raw, tmp_path / "capture.json", check_files=False)


def _box_points():
    """Cuboid corners of a few vehicles across the view, ground frame."""
    pts = []
    for x, y in ((-6, 2), (0, 10), (5, 20), (-3, -4)):
        for dz in (0.0, 1.5):
            pts += [[x - 2.3, y - 0.9, dz], [x + 2.3, y - 0.9, dz], [x + 2.3, y + 0.9, dz], [x - 2.3, y + 0.9, dz]]
    return np.array(pts)


def test_calibrate_spec_recovers_the_camera(tmp_path):
    rng = np.random.default_rng(11)
    spec = _spec(tmp_path, _correspondences(rng))
    calib = calibrate(spec)
    assert calib.inliers.sum() == 12 and not calib.inliers[5]
    assert calib.time_offset_s == 0.25
    a = calib.angles
    assert a.height_m == pytest.approx(8.0, abs=0.2)
    assert np.degrees(a.pitch_rad) == pytest.approx(18.0, abs=0.5)
    assert calib.focal_from_h_px == pytest.approx(1000.0, rel=0.1)
    pts = _box_points()
    ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(R_TRUE)[0], T_TRUE, K, DIST)
    got = calib.lens.project(calib.ground_to_camera(pts))
    rmse = np.sqrt(np.mean(np.sum((got - ref[:, 0]) ** 2, axis=1)))
    assert rmse < 1.5


def test_save_and_load(tmp_path):
    calib = calibrate(_spec(tmp_path, _correspondences(np.random.default_rng(12))))
    path = calib.save(tmp_path / "out" / "calibration.json")
    back = RoadsideCalibration.load(path)
    np.testing.assert_allclose(back.R, calib.R)
    np.testing.assert_array_equal(back.inliers, calib.inliers)
    assert back.image_size == SIZE and not list((tmp_path / "out").glob(".*"))
    assert back.height_sigma_m == pytest.approx(calib.height_sigma_m) and 0 < calib.height_sigma_m < 0.2
    assert back.pitch_sigma_rad == pytest.approx(calib.pitch_sigma_rad) and 0 < calib.pitch_sigma_rad < np.radians(0.5)


def test_load_rejects_other_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"K": 1}')
    with pytest.raises(CalibrationError, match="x.json: not a roadside calibration file"):
        RoadsideCalibration.load(p)


def test_robust_calibration_beats_the_plain_dlt():
    rng = np.random.default_rng(13)
    corr = _correspondences(rng)
    lens = LensModel(K, DIST)
    robust = calibrate_points(corr, H_GROUND_FROM_PLATE, lens, SIZE)
    plain = calibrate_points(corr, H_GROUND_FROM_PLATE, lens, SIZE, ransac=False, refine=False, pnp=False)
    assert np.flatnonzero(~robust.inliers).tolist() == [5] and plain.inliers.all()
    pts = _box_points()
    ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(R_TRUE)[0], T_TRUE, K, DIST)
    err = [np.sqrt(np.mean(np.sum((c.lens.project(c.ground_to_camera(pts)) - ref[:, 0]) ** 2, 1))) for c in (robust, plain)]
    assert err[0] < err[1]


def test_roadside_point_outside_the_image():
    corr = _correspondences(np.random.default_rng(14), misclick=None)
    corr[7, 2] = 1400.0
    with pytest.raises(CorrespondenceError, match=r"roadside.correspondences: destination points outside the 1280x720 image at rows \[7\]"):
        calibrate_points(corr, H_GROUND_FROM_PLATE, LensModel(K, DIST), SIZE)


def test_spec_without_roadside(tmp_path):
    raw = {"name": "t", "drone": {"video": "d.mp4", "background": "median"}, "ground": {"px_per_m": 20.0}}
    spec = parse_spec(raw, tmp_path / "c.json", check_files=False)
    with pytest.raises(CalibrationError, match="has no roadside section"):
        calibrate(spec)


def test_fisheye_camera():
    rng = np.random.default_rng(15)
    d = np.array([0.08, -0.02, 0.004, -0.001])
    g = ground_points(rng, 13)
    plate = apply_homography(np.linalg.inv(H_GROUND_FROM_PLATE), g)
    raw, _ = cv2.fisheye.projectPoints(np.column_stack([g, np.zeros(13)]).reshape(-1, 1, 3), cv2.Rodrigues(R_TRUE)[0], T_TRUE, K, d)
    corr = np.column_stack([plate, raw[:, 0] + rng.normal(0, 0.5, (13, 2))])
    calib = calibrate_points(corr, H_GROUND_FROM_PLATE, LensModel(K, d, fisheye=True), SIZE)
    assert calib.fisheye and calib.inliers.all()
    assert calib.angles.height_m == pytest.approx(8.0, abs=0.15)
    assert np.linalg.norm(calib.camera_center_m - [0.0, -25.0, 8.0]) < 0.3


def test_many_correspondences_use_random_subsets_deterministically():
    corr = _correspondences(np.random.default_rng(16), n=30, misclick=(11, 40.0))
    lens = LensModel(K, DIST)
    a = calibrate_points(corr, H_GROUND_FROM_PLATE, lens, SIZE)
    b = calibrate_points(corr, H_GROUND_FROM_PLATE, lens, SIZE)
    assert np.flatnonzero(~a.inliers).tolist() == [11]
    np.testing.assert_array_equal(a.R, b.R)


# -- K unknown: focal length estimated ------------------------------------------------------


@pytest.mark.parametrize("focal_px", [700.0, 1000.0, 1500.0])
@pytest.mark.parametrize("pitch_deg", [10.0, 20.0, 35.0])
def test_focal_length_recovered_when_k_is_unknown(focal_px, pitch_deg):
    rng = np.random.default_rng(int(focal_px + pitch_deg))
    K_true, R_true, t_true, corr = pinhole_scene(rng, focal_px, pitch_deg, height_m=6.0 + pitch_deg / 5)
    corr[4, 2:] += [24.0, -18.0]  # a 30 px mis-click
    calib = calibrate_points(corr, H_GROUND_FROM_PLATE, None, SIZE)
    assert calib.focal_estimated and np.flatnonzero(~calib.inliers).tolist() == [4]
    f = calib.K[0, 0]
    assert calib.K[1, 1] == f and calib.K[0, 2] == 639.5 and calib.K[1, 2] == 359.5 and not calib.dist.any()
    assert abs(f / focal_px - 1) < 0.03
    assert 0 < calib.focal_sigma_px < 0.03 * focal_px and abs(f - focal_px) < 4 * calib.focal_sigma_px
    a, true = calib.angles, camera_angles(R_true, t_true)
    assert a.height_m == pytest.approx(true.height_m, rel=0.03)
    assert np.degrees(a.pitch_rad) == pytest.approx(pitch_deg, abs=0.5)


def test_estimated_k_reaches_the_labels():
    rng = np.random.default_rng(5)
    K_true, R_true, t_true, corr = pinhole_scene(rng, 1300.0, 15.0)
    calib = calibrate_points(corr, H_GROUND_FROM_PLATE, None, SIZE)
    truth = replace(calib, K=K_true, R=R_true, t=t_true)
    ground = apply_homography(H_GROUND_FROM_PLATE, corr[:4, :2])
    rows = [{T.FRAME: 0, T.TIME_S: 0.0, T.TRACK_ID: i, T.CLASS: "car", T.LENGTH_M: 4.6, T.WIDTH_M: 1.8,
             T.X_M: x, T.Y_M: y, T.YAW_RAD: 0.5 * i} for i, (x, y) in enumerate(ground)]  # fmt: skip
    series = TrackSeries.from_table(tracks_table(rows))
    classes = {"car": VehicleClass(height_m=1.5)}
    got, ref = (label_frame(series, c, 0.0, classes) for c in (calib, truth))
    assert got.track_id.tolist() == ref.track_id.tolist() and len(ref) == 4
    err = np.linalg.norm(got.cuboid_px - ref.cuboid_px, axis=-1)
    assert np.sqrt(np.mean(err**2)) < 1.5
    # The labels follow the calibration's K: another focal length moves them far.
    other_k = np.array([[1000.0, 0.0, 639.5], [0.0, 1000.0, 359.5], [0.0, 0.0, 1.0]])
    wrong = label_frame(series, replace(calib, K=other_k), 0.0, classes)
    assert np.sqrt(np.mean(np.linalg.norm(wrong.cuboid_px - ref.cuboid_px, axis=-1) ** 2)) > 10


def test_focal_not_pinned_down_near_straight_down():
    rng = np.random.default_rng(0)
    _, _, _, corr = pinhole_scene(rng, 1000.0, 82.0, height_m=20.0)
    with pytest.raises((PoseError, CalibrationError), match="roadside.correspondences: the (points do not pin down|focal length is not observable)"):
        calibrate_points(corr, H_GROUND_FROM_PLATE, None, SIZE)


def _spec_without_k(corr, **extra):
    raw = {
        "name": "t",
        "drone": {"video": "d.mp4", "background": "median"},
        "ground": {"px_per_m": PX_PER_M, "origin_px": [1000.0, 1000.0]},
        "roadside": {"video": "r.mp4", "image_size": list(SIZE), "correspondences": corr.tolist(), **extra},
    }
    return raw


def test_spec_without_intrinsics_estimates_the_focal_length(tmp_path):
    K_true, _, _, corr = pinhole_scene(np.random.default_rng(8), 900.0, 18.0)
    spec = parse_spec(_spec_without_k(corr), tmp_path / "capture.json", check_files=False)
    assert spec.roadside.intrinsics is None and spec.roadside.K is None
    calib = calibrate(spec)
    assert calib.focal_estimated and calib.K[0, 0] == pytest.approx(900.0, rel=0.03)
    back = RoadsideCalibration.load(calib.save(tmp_path / "calibration.json"))
    assert back.focal_estimated and back.focal_sigma_px == pytest.approx(calib.focal_sigma_px)
    assert not calibrate(_spec(tmp_path, _correspondences(np.random.default_rng(9)))).focal_estimated


@pytest.mark.parametrize("extra,key", [({"distortion": [-0.2, 0.05, 0, 0, 0]}, "distortion"), ({"fisheye": True}, "fisheye")])
def test_distortion_without_intrinsics_is_refused(tmp_path, extra, key):
    _, _, _, corr = pinhole_scene(np.random.default_rng(8), 900.0, 18.0)
    doc = _spec_without_k(corr, **extra)
    with pytest.raises(SpecError, match=rf"roadside\.{key}: needs roadside\.intrinsics"):
        parse_spec(doc, tmp_path / "capture.json", check_files=False)
    schema = json.loads((Path(__file__).resolve().parents[3] / "schemas" / "capture_spec.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    assert not validator.is_valid(doc)
    del doc["roadside"][key]
    assert validator.is_valid(doc)
    parse_spec(doc, tmp_path / "capture.json", check_files=False)
