import csv
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from truebox.generator.geometry import apply_homography, box_corners, wrap_angle
from truebox.generator.spec import load_spec
from truebox.generator.synth import load_truth, load_truth_frames, render_capture
from truebox.schemas import tracks as T

TINY = dict(size=(192, 108), seconds=0.6, fps=20.0, roadside=False, gps=False, preset="ultrafast", threads=1)


@pytest.mark.parametrize("fixture", ["synth_capture_small", "synth_random_small"])
def test_capture_spec_is_valid(request, fixture):
    path = request.getfixturevalue(fixture)
    spec = load_spec(path)
    assert spec.truth is not None and spec.truth.is_file()
    assert spec.seed is not None
    assert spec.roadside is not None and spec.roadside.truth.is_file()
    assert spec.roadside.correspondences.shape[0] >= 13
    assert spec.drone.background.is_file() and spec.drone.video.is_file()
    gm = spec.ground.ground_map()
    assert gm.residuals_m.max() < 1e-6


def test_truth_corners_are_pose_and_size_through_the_ground_map(synth_capture_small):
    spec = load_spec(synth_capture_small)
    gm = spec.ground.ground_map()
    tb = load_truth(synth_capture_small).to_pandas()
    assert set(tb["class"]) == {"truck", "car"}
    truck = tb[tb["class"] == "truck"]
    assert truck["length_m"].iloc[0] == pytest.approx(10.5)
    corners_g = box_corners(tb[[T.X_M, T.Y_M]].to_numpy(), tb[T.YAW_RAD].to_numpy(), tb[T.LENGTH_M].to_numpy(), tb[T.WIDTH_M].to_numpy())
    expect = gm.to_plate(corners_g).reshape(-1, 8)
    got = np.stack(tb[T.CORNERS_PX].to_numpy())
    np.testing.assert_allclose(got, expect, atol=1e-6)
    np.testing.assert_allclose(tb[[T.CENTER_U_PX, T.CENTER_V_PX]].to_numpy(), gm.to_plate(tb[[T.X_M, T.Y_M]].to_numpy()), atol=1e-6)
    # FL is ahead-left of the centre: positive along the yaw, positive across it
    fl = gm.to_ground(got[:, 0:2]) - tb[[T.X_M, T.Y_M]].to_numpy()
    yaw = tb[T.YAW_RAD].to_numpy()
    assert ((fl[:, 0] * np.cos(yaw) + fl[:, 1] * np.sin(yaw)) > 0).all()
    assert ((-fl[:, 0] * np.sin(yaw) + fl[:, 1] * np.cos(yaw)) > 0).all()


def test_truth_kinematics_are_consistent(synth_capture_small):
    spec = load_spec(synth_capture_small)
    tb = load_truth(synth_capture_small).to_pandas()
    truck = tb[tb[T.TRACK_ID] == 1].sort_values(T.FRAME)
    t = truck[T.TIME_S].to_numpy()
    for p in ("", "T_", "R_"):
        x, y = truck[p + T.X_M].to_numpy(), truck[p + T.Y_M].to_numpy()
        vx, vy = truck[p + T.VX_MPS].to_numpy(), truck[p + T.VY_MPS].to_numpy()
        # central differences of position at 30 fps agree with the exact velocity to O(dt^2)
        np.testing.assert_allclose(np.gradient(x, t)[1:-1], vx[1:-1], atol=0.03)
        np.testing.assert_allclose(np.gradient(y, t)[1:-1], vy[1:-1], atol=0.03)
        np.testing.assert_allclose(truck[p + T.SPEED_MPS], np.hypot(vx, vy), atol=1e-12)
        np.testing.assert_allclose(truck[p + T.V_LON_MPS], truck[T.V_LON_MPS], atol=1e-9)
        heading = np.arctan2(vy, vx)
        np.testing.assert_allclose(wrap_angle(truck[p + T.SLIP_RAD] - (heading - truck[T.YAW_RAD])), 0.0, atol=1e-9)
    yaw = np.unwrap(truck[T.YAW_RAD].to_numpy())
    np.testing.assert_allclose(np.gradient(yaw, t)[1:-1], truck[T.YAW_RATE_RADPS].to_numpy()[1:-1], atol=2e-3)
    assert truck[T.YAW_RATE_RADPS].max() > 0.1  # the capture holds part of the left turn
    # reference points sit at their offsets along the body axis
    off = spec.vehicles.reference_points["T"]
    np.testing.assert_allclose(truck["T_x_m"], truck[T.X_M] + off * np.cos(truck[T.YAW_RAD]), atol=1e-9)
    # the standing car: zero speed, heading and slip undefined
    car = tb[tb[T.CLASS] == "car"]
    assert (car[T.SPEED_MPS] == 0).all() and car[T.HEADING_RAD].isna().all() and car[T.SLIP_RAD].isna().all()


def test_truth_schema_and_frames_table(synth_capture_small):
    tbl = load_truth(synth_capture_small)
    spec = load_spec(synth_capture_small)
    assert tbl.schema.equals(T.tracks_schema(list(spec.vehicles.reference_points)), check_metadata=False)
    frames = load_truth_frames(synth_capture_small)
    assert frames.num_rows == 75
    H0 = np.asarray(frames.column("H_plate_from_frame")[0].as_py()).reshape(3, 3)
    np.testing.assert_allclose(H0, np.eye(3), atol=1e-12)
    Hs = np.stack([np.asarray(h).reshape(3, 3) for h in frames.column("H_plate_from_frame").to_pylist()])
    shift = np.abs(apply_homography(Hs[-1], np.array([[320.0, 180.0]])) - [320.0, 180.0]).max()
    assert 0.0 < shift < 40.0  # the drone hovers: it drifts, a little


def test_drone_video_decodes_with_exact_timestamps(synth_capture_small):
    import av

    spec = load_spec(synth_capture_small)
    with av.open(str(spec.drone.video)) as c:
        st = c.streams.video[0]
        assert (st.codec_context.name, st.width, st.height) == ("h264", 640, 360)
        times = [float(f.time) for f in c.decode(video=0)]
    assert len(times) == 75
    np.testing.assert_allclose(times, np.arange(75) / 30.0, atol=1e-6)


def test_dropped_frames_leave_gaps(tmp_path):
    import av

    path = render_capture("mcity", tmp_path, seed=5, dropped_frames=0.2, **TINY)
    frames = load_truth_frames(path).to_pandas()
    dropped = frames["dropped"].to_numpy()
    assert dropped.any() and not dropped[0]
    tb = load_truth(path).to_pandas()
    assert not set(tb[T.FRAME]) & set(frames.loc[dropped, "frame"])
    np.testing.assert_allclose(tb[T.TIME_S], tb[T.FRAME] / 20.0, atol=1e-12)
    with av.open(str(path.parent / "drone.mp4")) as c:
        idx = [round(float(f.time) * 20.0) for f in c.decode(video=0)]
    assert idx == frames.loc[~dropped, "frame"].tolist()


def test_same_seed_same_truth_bytes_other_seed_differs(tmp_path):
    a = render_capture("random", tmp_path / "a", seed=11, n_vehicles=3, **TINY)
    b = render_capture("random", tmp_path / "b", seed=11, n_vehicles=3, **TINY)
    c = render_capture("random", tmp_path / "c", seed=12, n_vehicles=3, **TINY)
    ta, tb, tc = ((p.parent / "truth.parquet").read_bytes() for p in (a, b, c))
    assert ta == tb
    assert ta != tc
    assert (a.parent / "truth_frames.parquet").read_bytes() == (b.parent / "truth_frames.parquet").read_bytes()


def test_gps_log_parses_and_tracks_the_reference_point(synth_capture_small):
    import pymap3d

    spec = load_spec(synth_capture_small)
    truth = json.loads((spec.root / "gps_truth.json").read_text())
    with open(spec.gps.file, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time_s", "lat", "lon", "speed_mps", "heading_deg", "fix"]
    t = np.array([float(r["time_s"]) for r in rows])
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-6)
    lat, lon = np.array([float(r["lat"]) for r in rows]), np.array([float(r["lon"]) for r in rows])
    e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, spec.gps.origin_lat, spec.gps.origin_lon, 0.0)
    err = np.stack([e, n], -1) - np.asarray(truth["true_xy_m"]) - np.asarray(truth["drift_m"])
    assert np.abs(err).max() < 6 * truth["sigma_m"]
    # the truth at the drone frame nearest a GPS sample agrees with it
    tb = load_truth(synth_capture_small).to_pandas()
    truck = tb[tb[T.TRACK_ID] == truth["track_id"]]
    drone_t = t - truth["clock_offset_s"]
    inside = (drone_t > truck[T.TIME_S].min()) & (drone_t < truck[T.TIME_S].max())
    x_at = np.interp(drone_t[inside], truck[T.TIME_S], truck["T_x_m"])
    np.testing.assert_allclose(x_at, np.asarray(truth["true_xy_m"])[inside, 0], atol=0.02)


def test_roadside_truth_reprojects_correspondences(synth_capture_small):
    import cv2

    spec = load_spec(synth_capture_small)
    rt = json.loads(spec.roadside.truth.read_text())
    K, dist = np.asarray(rt["K"]), np.asarray(rt["distortion"])
    np.testing.assert_allclose(K, spec.roadside.K)
    H = np.asarray(rt["H_road_undistorted_from_plate"])
    # the noise-free pairs reproject exactly through the true H and lens
    true = np.asarray(rt["correspondences_true"])
    und = cv2.undistortPoints(true[:, None, 2:4], K, dist, P=K,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)).reshape(-1, 2)  # fmt: skip
    np.testing.assert_allclose(apply_homography(H, true[:, :2]), und, atol=0.02)
    # the published pairs are those plus hand-picking noise (0.5 px plate, 1 px roadside) and one mis-click
    corr = spec.roadside.correspondences
    err_road = np.linalg.norm(corr[:, 2:4] - true[:, 2:4], axis=1)
    err_plate = np.linalg.norm(corr[:, :2] - true[:, :2], axis=1)
    bad = rt["misclick_index"]
    good = np.ones(len(corr), bool)
    if bad is not None:
        good[bad] = False
        assert 20.0 < err_road[bad] < 35.0
    assert err_road[good].max() < 5.0 and 0.3 < np.median(err_road[good]) < 2.5
    assert err_plate.max() < 2.5
    # H is K [r1 r2 t] times the ground map: the camera pose reproduces it
    R, t = np.asarray(rt["R_cam_from_world"]), np.asarray(rt["t_cam_from_world"])
    gm = spec.ground.ground_map()
    Hpose = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ gm.H_ground_from_plate
    np.testing.assert_allclose(Hpose / Hpose[2, 2], H, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(rt["camera_centre_m"]), -R.T @ t, atol=1e-9)
    assert 6.0 <= rt["camera_centre_m"][2] <= 10.0


def test_roadside_video_decodes(synth_random_small):
    import av

    spec = load_spec(synth_random_small)
    with av.open(str(spec.roadside.video)) as c:
        frames = [f.to_ndarray(format="bgr24") for f in c.decode(video=0)]
    assert len(frames) == int(2.5 * 30)
    assert frames[0].shape == (360, 640, 3)
    assert frames[0].std() > 10  # a scene, not a blank


def test_random_scene_has_the_promised_situations(synth_random_small):
    tb = load_truth(synth_random_small).to_pandas()
    assert tb[T.TRACK_ID].nunique() >= 4
    speeds = tb.groupby(T.TRACK_ID)[T.SPEED_MPS]
    assert (speeds.min() < 0.05).any()  # someone stands still
    # two vehicles side by side: same frame, lateral gap of about a lane, no overlap
    f = tb[tb[T.FRAME] == tb[T.FRAME].min()].set_index(T.TRACK_ID)
    d = np.hypot(f.loc[1, T.X_M] - f.loc[2, T.X_M], f.loc[1, T.Y_M] - f.loc[2, T.Y_M])
    assert 2.5 < d < 4.5
    assert tb[T.TRUNCATED].any()  # vehicles enter or leave the view


def test_bad_arguments_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        render_capture("nope", tmp_path)
    with pytest.raises(ValueError, match="dropped_frames"):
        render_capture("mcity", tmp_path, dropped_frames=0.9)
    with pytest.raises(ValueError, match="unknown scenario setting"):
        render_capture("mcity", tmp_path, wheels=3)


def test_truth_metadata_records_seed(synth_capture_small):
    meta = pq.read_schema(synth_capture_small.parent / "truth.parquet").metadata
    assert meta[b"truebox.synth.seed"] == b"7"


def test_tree_canopy_marks_the_truck_occluded(tmp_path):
    # late in the mcity story the truck drives south under the canopy that overhangs the exit lane
    path = render_capture("mcity", tmp_path, seed=2, start_s=10.0, size=(384, 216), seconds=1.5, fps=10.0,
                          roadside=False, gps=False, preset="ultrafast", threads=1)  # fmt: skip
    tb = load_truth(path).to_pandas()
    truck, car = tb[tb[T.CLASS] == "truck"], tb[tb[T.CLASS] == "car"]
    assert truck[T.OCCLUDED].any()
    assert not truck.loc[truck[T.OCCLUDED], T.VISIBLE].any()
    assert not car[T.OCCLUDED].any() and car[T.VISIBLE].all()
    assert (truck[T.VISIBLE] == (~truck[T.OCCLUDED] & ~truck[T.TRUNCATED])).all()


def test_random_vehicles_never_overlap(tmp_path):
    from truebox.generator.synth.scenarios import _boxes_overlap

    path = render_capture("random", tmp_path, seed=21, n_vehicles=8, **TINY)
    tb = load_truth(path).to_pandas()
    for _, f in tb.groupby(T.FRAME):
        c = box_corners(f[[T.X_M, T.Y_M]].to_numpy(), f[T.YAW_RAD].to_numpy(), f[T.LENGTH_M].to_numpy(), f[T.WIDTH_M].to_numpy())
        for i in range(len(c)):
            for j in range(i + 1, len(c)):
                assert not _boxes_overlap(c[i : i + 1], c[j : j + 1])[0]


def test_frames_show_the_truth_where_it_says(synth_capture_small):
    import av
    import cv2

    spec = load_spec(synth_capture_small)
    plate = cv2.imread(str(spec.drone.background)).astype(np.float32)
    frames = load_truth_frames(synth_capture_small).to_pandas()
    tb = load_truth(synth_capture_small).to_pandas()
    with av.open(str(spec.drone.video)) as c:
        images = [f.to_ndarray(format="bgr24") for f in c.decode(video=0)]
    h, w = plate.shape[:2]
    for k in (10, 60):
        H = np.asarray(frames.loc[k, "H_plate_from_frame"]).reshape(3, 3)
        warped = cv2.warpPerspective(images[k], H, (w, h)).astype(np.float32)
        # the true frame -> plate homography registers the frame on the plate (band-passed: the cloud shadow is smooth)
        def band(img):
            g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            return (cv2.GaussianBlur(g, (0, 0), 1.0) - cv2.GaussianBlur(g, (0, 0), 4.0))[20 : h - 20, 20 : w - 20]

        def ncc(x, y):
            x, y = x - x.mean(), y - y.mean()
            return float((x * y).sum() / np.sqrt((x * x).sum() * (y * y).sum()))

        ref = band(plate)
        aligned = ncc(band(warped), ref)
        off = ncc(band(cv2.warpPerspective(images[k], np.array([[1, 0, 1.0], [0, 1, 0], [0, 0, 1]]) @ H, (w, h)).astype(np.float32)), ref)
        assert aligned > 0.8 and aligned > off + 0.05
        # the truck covers its true box: inside the box the frame differs from the plate
        row = tb[(tb[T.FRAME] == k) & (tb[T.CLASS] == "truck")].iloc[0]
        quad = np.asarray(row[T.CORNERS_PX]).reshape(4, 2)
        inside = np.zeros((h, w), np.uint8)
        centre = quad.mean(axis=0)
        cv2.fillConvexPoly(inside, np.round(centre + (quad - centre) * 0.8).astype(np.int32), 1)
        diff = np.abs(warped - plate).sum(axis=2)
        assert (diff[inside > 0] > 30).mean() > 0.85


def test_size_and_gsd_keep_the_ground_extent(tmp_path):
    path = render_capture("mcity", tmp_path, seed=0, gsd=0.44, **{k: v for k, v in TINY.items() if k != "size"})
    spec = load_spec(path)
    gm = spec.ground.ground_map()
    assert float(gm.metres_per_pixel(np.array([[120.0, 67.0]]))[0]) == pytest.approx(0.44, rel=0.03)
    with pytest.raises(ValueError, match="gsd"):
        render_capture("mcity", tmp_path, gsd=-1.0)


def test_empty_random_scene_is_still_a_capture(tmp_path):
    path = render_capture("random", tmp_path, seed=1, n_vehicles=0, **TINY)
    assert load_truth(path).num_rows == 0
    assert load_spec(path).name == "synth-random-seed1"  # capture ids differ per seed


def test_relief_displacement_leans_tall_bodies_away_from_the_nadir(tmp_path):
    import av
    import cv2

    def truck_centroid(path):
        spec = load_spec(path)
        plate = cv2.imread(str(spec.drone.background)).astype(np.float32)
        H = np.asarray(load_truth_frames(path).to_pandas().loc[0, "H_plate_from_frame"]).reshape(3, 3)
        with av.open(str(spec.drone.video)) as c:
            img = next(iter(c.decode(video=0))).to_ndarray(format="bgr24")
        diff = np.abs(cv2.warpPerspective(img, H, plate.shape[1::-1]).astype(np.float32) - plate).sum(axis=2) > 60
        row = load_truth(path).to_pandas().query("frame == 0 and `class` == 'truck'").iloc[0]
        u0, v0 = row[T.CENTER_U_PX], row[T.CENTER_V_PX]
        vv, uu = np.nonzero(diff[int(v0) - 30 : int(v0) + 30, int(u0) - 80 : int(u0) + 80])
        return np.array([uu.mean() + int(u0) - 80, vv.mean() + int(v0) - 30]), np.array([u0, v0]), spec

    kw = dict(TINY, size=(768, 432), seed=3, start_s=1.0)
    flat_c, centre, _ = truck_centroid(render_capture("mcity", tmp_path / "flat", **kw))
    lean_c, centre2, spec = truck_centroid(render_capture("mcity", tmp_path / "lean", relief_altitude_m=40.0, **kw))
    np.testing.assert_allclose(centre, centre2)  # the truth is the footprint either way
    away = (centre - np.array([384.0, 216.0])) / np.linalg.norm(centre - np.array([384.0, 216.0]))
    gain_px = float((lean_c - flat_c) @ away)
    assert gain_px > 4.0  # the roof moves ~3 m (~25 px) for a 3.5 m truck ~35 m from the nadir seen from 40 m
