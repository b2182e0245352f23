import cv2
import numpy as np
import pytest

from truebox.generator.geometry import box_corners
from truebox.generator.roadside.labels import FrameGeometry, LabelError, TrackSeries, label_frame, label_frames
from truebox.generator.spec import VehicleClass
from truebox.schemas import tracks as T

from ._camera import DIST, K, R_TRUE, SIZE, T_TRUE, tracks_table, true_calibration

CLASSES = {"car": VehicleClass(height_m=1.5), "truck": VehicleClass(max_length_m=20.0, height_m=3.5)}
CAR = {T.CLASS: "car", T.LENGTH_M: 4.6, T.WIDTH_M: 1.8}
TRUCK = {T.CLASS: "truck", T.LENGTH_M: 10.0, T.WIDTH_M: 2.5}


def _static(track_id, x, y, yaw, body=CAR, times=(0.0, 0.25, 0.5, 0.75, 1.0)):
    return [{T.FRAME: i, T.TIME_S: t, T.TRACK_ID: track_id, T.X_M: x, T.Y_M: y, T.YAW_RAD: yaw, **body} for i, t in enumerate(times)]


def _corners_3d(x, y, yaw, length, width, height):
    foot = box_corners(np.array([[x, y]]), np.array([yaw]), length, width)[0]
    return np.vstack([np.column_stack([foot, np.zeros(4)]), np.column_stack([foot, np.full(4, height)])])


def _cv_project(pts, dist=DIST):
    out, _ = cv2.projectPoints(pts, cv2.Rodrigues(R_TRUE)[0], T_TRUE, K, dist)
    return out[:, 0]


def _one(rows, t=0.5, rectified=False, calib=None):
    calib = calib or true_calibration()
    return label_frame(TrackSeries.from_table(tracks_table(rows)), calib, t, CLASSES, rectified=rectified)


@pytest.mark.parametrize("rectified", [False, True])
def test_cuboid_matches_opencv_projection_of_the_true_pose(rectified):
    lab = _one(_static(3, 2.0, 10.0, 0.3), rectified=rectified)
    assert lab.track_id.tolist() == [3] and lab.class_name.tolist() == ["car"]
    ref = _cv_project(_corners_3d(2.0, 10.0, 0.3, 4.6, 1.8, 1.5), np.zeros(5) if rectified else DIST)
    np.testing.assert_allclose(lab.cuboid_px[0], ref, atol=1e-3)
    np.testing.assert_array_equal(lab.quad_px[0], lab.cuboid_px[0, :4])
    np.testing.assert_allclose(lab.center_cam_m[0], R_TRUE @ [2.0, 10.0, 0.75] + T_TRUE, atol=1e-9)
    np.testing.assert_allclose(lab.size_lwh_m[0], [4.6, 1.8, 1.5])
    assert lab.distance_m[0] == pytest.approx(np.linalg.norm(lab.center_cam_m[0]))
    assert lab.truncation[0] == 0.0 and lab.visible_fraction[0] == 1.0 and lab.occlusion_level[0] == 0


def test_yaw_in_camera_frame_follows_kitti_rotation_y():
    np.testing.assert_allclose(_one(_static(1, -3.0, 10.0, 0.0)).yaw_cam_rad, [0.0], atol=1e-12)
    np.testing.assert_allclose(_one(_static(2, 4.0, 12.0, np.pi / 2)).yaw_cam_rad, [-np.pi / 2], atol=1e-12)


def test_bbox_is_the_tight_box_of_the_curved_silhouette():
    # A truck across the near part of the view: its bottom edge bows down under the barrel lens.
    lab = _one(_static(1, 0.0, -12.0, 0.0, TRUCK))
    pts3 = _corners_3d(0.0, -12.0, 0.0, 10.0, 2.5, 3.5)
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    f = np.linspace(0, 1, 2001)[:, None]
    dense = _cv_project(np.vstack([pts3[a] + f * (pts3[b] - pts3[a]) for a, b in edges]))
    inside = (dense[:, 0] >= 0) & (dense[:, 0] <= SIZE[0]) & (dense[:, 1] >= 0) & (dense[:, 1] <= SIZE[1])
    ref = np.r_[dense[inside].min(0), dense[inside].max(0)]
    corners_only = np.r_[lab.cuboid_px[0].min(0), lab.cuboid_px[0].max(0)]
    np.testing.assert_allclose(lab.bbox_xyxy[0], ref, atol=0.05)
    assert np.abs(lab.bbox_xyxy[0] - corners_only).max() > 0.3  # corners alone would be wrong


def test_truncation_at_the_image_edge_and_objects_outside_dropped():
    rows = _static(1, -13.5, -8.0, 0.0) + _static(2, 0.0, 8.0, 0.0) + _static(3, -40.0, 8.0, 0.0) + _static(4, 0.0, -30.0, 0.0)
    lab = _one(rows)
    assert lab.track_id.tolist() == [1, 2]  # 3 is outside the view, 4 behind the camera
    assert 0.1 < lab.truncation[0] < 0.9 and lab.bbox_xyxy[0, 0] == 0.0
    assert lab.truncation[1] == 0.0
    assert lab.cuboid_px[0, :, 0].min() < 0  # the corners themselves are not clipped


def test_car_behind_a_truck_is_occluded():
    rows = _static(1, 0.0, 12.0, np.pi / 2, TRUCK) + _static(2, 0.3, 22.0, np.pi / 2)
    lab = _one(rows)
    by_id = dict(zip(lab.track_id.tolist(), range(len(lab))))
    truck, car = by_id[1], by_id[2]
    assert lab.visible_fraction[truck] == 1.0 and lab.occlusion_level[truck] == 0
    assert lab.visible_fraction[car] < 0.3 and lab.occlusion_level[car] == 2
    # Side by side nobody hides anybody.
    apart = _one(_static(1, -6.0, 12.0, np.pi / 2, TRUCK) + _static(2, 5.0, 22.0, np.pi / 2))
    assert apart.visible_fraction.min() == 1.0


def test_partly_occluded_level():
    lab = _one(_static(1, 0.0, 12.0, np.pi / 2, TRUCK) + _static(2, 2.2, 22.0, np.pi / 2))
    car = lab.track_id.tolist().index(2)
    assert 0.5 <= lab.visible_fraction[car] < 0.95 and lab.occlusion_level[car] == 1


def _moving(yaw0, yaw_rate, speed=15.0, fps=60.0, n=60, track_id=7):
    rows = []
    for i in range(n):
        t = i / fps
        yaw = yaw0 + yaw_rate * t
        rows.append({T.FRAME: i, T.TIME_S: t, T.TRACK_ID: track_id, T.X_M: -10 + speed * t, T.Y_M: 10.0,
                     T.YAW_RAD: float(np.arctan2(np.sin(yaw), np.cos(yaw))), T.SPEED_MPS: speed + t, **CAR})  # fmt: skip
    return rows


def test_time_interpolation_is_linear_and_unwraps_yaw():
    series = TrackSeries.from_table(tracks_table(_moving(np.pi - 0.15, 1.8)))
    t = 10.5 / 60.0  # between drone frames 10 and 11, where yaw crosses +-pi
    (st,) = series.states_at(np.array([t]))
    assert st.x_m[0] == pytest.approx(-10 + 15 * t)
    expected_yaw = np.pi - 0.15 + 1.8 * t
    assert abs(np.angle(np.exp(1j * (st.yaw_rad[0] - expected_yaw)))) < 1e-9
    assert st.kinematics[T.SPEED_MPS][0] == pytest.approx(15 + t)


def test_roadside_clock_offset_and_track_span():
    calib = true_calibration(time_offset_s=0.2)
    series = TrackSeries.from_table(tracks_table(_moving(0.0, 0.0)))
    labs = label_frames(series, calib, np.array([0.1, 0.3, 0.7, 1.2, 1.3]), CLASSES)
    assert [len(x) for x in labs] == [0, 1, 1, 0, 0]  # drone span is [0, 59/60] s
    assert labs[1].drone_time_s == pytest.approx(0.1)
    assert labs[1].x_m[0] == pytest.approx(-10 + 15 * 0.1)
    single = label_frame(series, calib, 0.3, CLASSES)
    np.testing.assert_allclose(single.cuboid_px, labs[1].cuboid_px)


def test_no_interpolation_across_a_gap():
    rows = _static(1, 0.0, 10.0, 0.0, times=(0.0, 0.1, 2.0, 2.1))
    series = TrackSeries.from_table(tracks_table(rows), max_gap_s=0.5)
    assert [len(s) for s in series.states_at(np.array([0.05, 1.0, 2.05]))] == [1, 0, 1]


def test_rectified_geometry_must_match():
    series = TrackSeries.from_table(tracks_table(_static(1, 0.0, 10.0, 0.0)))
    calib = true_calibration()
    with pytest.raises(ValueError, match="other pixel kind"):
        label_frame(series, calib, 0.5, CLASSES, rectified=True, geometry=FrameGeometry(calib))


def test_missing_column():
    table = tracks_table(_static(1, 0.0, 10.0, 0.0)).drop_columns([T.YAW_RAD])
    with pytest.raises(LabelError, match=r"missing columns \['yaw_rad'\]"):
        TrackSeries.from_table(table)


def test_repeated_time_in_a_track():
    with pytest.raises(LabelError, match=r"track 4 has two rows at time 1.0 s"):
        TrackSeries.from_table(tracks_table(_static(4, 0.0, 10.0, 0.0, times=(0.0, 1.0, 1.0))))


def test_not_finite_pose():
    with pytest.raises(LabelError, match=r"column 'x_m' is not finite in 5 rows \(first: track 5"):
        TrackSeries.from_table(tracks_table(_static(5, np.nan, 10.0, 0.0)))


def test_unknown_class():
    rows = _static(9, 0.0, 10.0, 0.0, body={T.CLASS: "bus", T.LENGTH_M: 12.0, T.WIDTH_M: 2.5})
    with pytest.raises(LabelError, match=r"class 'bus' of track 9 is not in vehicles.classes \(car, truck\)"):
        _one(rows)


def test_truncation_is_the_share_of_the_silhouette_outside_the_frame():
    # Rectified pixels: the silhouette is the convex hull of the projected corners; raster it finely.
    lab = _one(_static(1, -13.5, -8.0, 0.3), rectified=True)
    hull = cv2.convexHull(lab.cuboid_px[0].astype(np.float32)).reshape(-1, 2).astype(np.float64)
    scale, pad = 8, 400
    canvas = np.zeros(((SIZE[1] + 2 * pad) * scale // 4, (SIZE[0] + 2 * pad) * scale // 4), np.uint8)
    pts = np.round((hull + pad) * scale / 4 * 16).astype(np.int32)
    cv2.fillPoly(canvas, [pts], 1, lineType=cv2.LINE_8, shift=4)
    x0, y0 = pad * scale // 4, pad * scale // 4
    inside = canvas[y0 : y0 + SIZE[1] * scale // 4, x0 : x0 + SIZE[0] * scale // 4].sum()
    expected = 1.0 - inside / canvas.sum()
    assert 0.1 < expected < 0.95
    assert lab.truncation[0] == pytest.approx(expected, abs=0.01)
    assert lab.bbox_xyxy[0, 0] == 0.0 and lab.bbox_xyxy[0, 2] == pytest.approx(hull[:, 0].max(), abs=1e-3)
