"""iter_detections / detect_to_dir on a small seeded capture, and each bad input's error."""

from __future__ import annotations

import json

import av
import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from truebox.generator.extract.frames import CorruptVideoError
from truebox.generator.extract.front import (
    DETECTIONS_FILE,
    OVERLAY_FILE,
    REGISTRATION_FILE,
    RegistrationError,
    detect_to_dir,
    iter_detections,
)
from truebox.generator.geometry import apply_homography
from truebox.generator.spec import load_spec, parse_spec

W, H, PPM, FPS, N = 480, 288, 10.0, 10, 16


def _plate(seed):
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.normal(0, 1, (H // 6, W // 6, 3)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    img = np.clip(100 + 16 * base + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    for _ in range(10):
        p1 = tuple(int(v) for v in rng.integers(0, [W, H]))
        p2 = tuple(int(v) for v in rng.integers(0, [W, H]))
        cv2.line(img, p1, p2, (225, 225, 225), 2)
    return img


def _capture(root, seed=0, scene_seed=None, plate_scale=1.0):
    """drone.mp4 (two cars driving, the drone drifting and turning), plate.png, capture.json."""
    root.mkdir(parents=True, exist_ok=True)
    plate = _plate(seed)
    scene = plate if scene_seed is None else _plate(scene_seed)
    cv2.imwrite(str(root / "plate.png"), cv2.resize(plate, None, fx=plate_scale, fy=plate_scale))
    truth_H, truth_c = [], []
    with av.open(str(root / "drone.mp4"), "w") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height = W, H
        s.pix_fmt = "yuv420p"
        s.options = {"preset": "ultrafast", "crf": "14"}
        for i in range(N):
            canvas = scene.copy()
            cents = [(60 + 12 * i, 90), (420 - 9 * i, 200 - 1.5 * i)]
            for (cx, cy), ang, col in zip(cents, (0, 10), ((215, 215, 220), (40, 40, 160))):
                box = cv2.boxPoints(((cx, cy), (4.5 * PPM, 1.8 * PPM), ang))
                cv2.fillConvexPoly(canvas, np.round(box).astype(np.int32), col)
            a = np.deg2rad(1.5 * np.sin(i / 4))
            Hpf = np.array([[np.cos(a), -np.sin(a), 3 * np.sin(i / 3)], [np.sin(a), np.cos(a), 2 * np.cos(i / 5)], [0, 0, 1]])
            frame = cv2.warpPerspective(canvas, np.linalg.inv(Hpf), (W, H), borderMode=cv2.BORDER_REFLECT)
            truth_H.append(Hpf)
            truth_c.append(cents)
            for p in s.encode(av.VideoFrame.from_ndarray(frame, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    doc = {"name": "t", "drone": {"video": "drone.mp4", "background": "plate.png"}, "ground": {"px_per_m": PPM}}
    (root / "capture.json").write_text(json.dumps(doc))
    return root / "capture.json", np.array(truth_H), np.array(truth_c)


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return _capture(tmp_path_factory.mktemp("front") / "cap")


@pytest.fixture(scope="module")
def written(capture, tmp_path_factory):
    spec_path, _, _ = capture
    out = tmp_path_factory.mktemp("front-out") / "out"
    return out, detect_to_dir(load_spec(spec_path), out, overlay=True, progress=False)


def test_every_frame_registered_to_the_truth_and_both_cars_found(capture, written):
    _, truth_H, truth_c = capture
    out, summary = written
    assert summary["frames"] == N and summary["registered"] == N and summary["blobs"] == 2 * N
    assert summary["stopped_early_at_s"] is None
    reg = pq.read_table(out / REGISTRATION_FILE).to_pydict()
    assert reg["frame"] == list(range(N)) and all(reg["ok"])
    assert reg["time_s"] == pytest.approx([i / FPS for i in range(N)], abs=1e-6)
    g = np.stack(np.meshgrid(np.linspace(40, W - 40, 8), np.linspace(30, H - 30, 6)), -1).reshape(-1, 2)
    for i, h in zip(reg["frame"], reg["H_plate_from_frame"]):
        e = apply_homography(np.reshape(h, (3, 3)), g) - apply_homography(truth_H[i], g)
        assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.15, i
    det = pq.read_table(out / DETECTIONS_FILE).to_pydict()
    assert {"frame", "time_s", "blob", "box_xyxy_px", "area_m2", "length_m", "width_m", "touches_edge"} <= set(det)
    for i in range(N):
        cents = np.array([c for f, c in zip(det["frame"], det["centroid_px"]) if f == i])
        assert cents.shape == (2, 2), i
        dist = np.abs(np.sort(cents[:, 0]) - np.sort(truth_c[i][:, 0]))
        assert dist.max() < 4, i
    lengths = np.array(det["length_m"])
    assert abs(np.median(lengths) - 4.5) < 0.75 and lengths.min() > 3.5 and lengths.max() < 6.5
    with av.open(str(out / OVERLAY_FILE)) as c:
        assert sum(1 for _ in c.decode(video=0)) == N
    assert sorted(p.name for p in out.iterdir()) == sorted([REGISTRATION_FILE, DETECTIONS_FILE, OVERLAY_FILE])


def test_stream_yields_plate_images_on_demand(capture):
    spec_path, truth_H, _ = capture
    stream = iter_detections(load_spec(spec_path), progress=False, end_s=0.25)
    got = list(stream)
    assert [d.frame.index for d in got] == [0, 1, 2] and stream.bad_frames == []
    d = got[1]
    assert d.plate_image.shape == (H, W, 3) and d.valid_mask.shape == (H, W)
    # the plate image is the frame resampled by its registration
    inner = (slice(20, H - 20), slice(20, W - 20))
    plate = cv2.imread(str(spec_path.parent / "plate.png"))
    road = ~np.any(cv2.absdiff(d.plate_image, plate) > 60, axis=2)[inner]
    assert road.mean() > 0.9


@pytest.mark.parametrize("work_px_per_m", [8.0, 2.5])  # the frame reduced by k = 1 (decoder's colour) and k = 4 (planes)
def test_parts_of_the_work_grid_are_the_whole_warp_cropped(capture, work_px_per_m):
    from truebox.generator.extract.background import BackgroundModel
    from truebox.generator.extract.detect import MotionDetector
    from truebox.generator.extract.front import _WorkWarp

    spec_path, _, _ = capture
    spec = load_spec(spec_path)
    d = list(iter_detections(spec, progress=False, end_s=0.15))[1]
    plate = cv2.imread(str(spec_path.parent / "plate.png"))
    det = MotionDetector(BackgroundModel.from_plate(plate), spec.ground.ground_map(), spec.vehicles.classes, work_px_per_m=work_px_per_m)
    src = _WorkWarp(d.frame, d.registration, det)
    assert src.k == (1 if work_px_per_m == 8.0 else 4)
    whole, valid = src.full()
    ww, wh = det.work_size
    assert whole.shape == (wh, ww, 3) and valid.shape == (wh, ww) and 0.8 < valid.mean() < 1.0
    for box in ((0, 0, ww, wh), (5, 7, 41, 30), (ww - 13, wh - 9, ww, wh), (0, 3, 9, 4)):
        x0, y0, x1, y1 = box
        part = _WorkWarp(d.frame, d.registration, det).warp(box)
        diff = np.abs(part.astype(int) - whole[y0:y1, x0:x1])
        assert part.shape == (y1 - y0, x1 - x0, 3) and diff.max() <= 1 and (diff == 0).mean() > 0.99, box
    coarse = src.coarse()
    assert coarse.shape == ((wh + 1) // 2, (ww + 1) // 2, 3)
    halved = cv2.resize(cv2.copyMakeBorder(whole, 0, wh % 2, 0, ww % 2, cv2.BORDER_REPLICATE), coarse.shape[1::-1], interpolation=cv2.INTER_AREA)
    # on the same grid as the whole warp halved: a coarse pixel's shift would show
    err = lambda dx, dy: np.abs(coarse[3 + dy : -3 + dy, 3 + dx : -3 + dx].astype(int) - halved[3:-3, 3:-3]).mean()
    assert err(0, 0) < 0.6 * min(err(1, 0), err(0, 1), err(-1, 0), err(0, -1))


def test_tile_path_streams_the_blobs_of_the_whole_grid(capture, monkeypatch):
    from truebox.generator.extract import front

    spec = load_spec(capture[0])
    whole = list(iter_detections(spec, progress=False, detector_options={"tile_path": False}))
    calls = {"full": 0, "warp": 0}
    full, warp = front._WorkWarp.full, front._WorkWarp.warp

    def count_full(self):
        calls["full"] += 1
        return full(self)

    def count_warp(self, box):
        calls["warp"] += 1
        return warp(self, box)

    monkeypatch.setattr(front._WorkWarp, "full", count_full)
    monkeypatch.setattr(front._WorkWarp, "warp", count_warp)
    tiles = list(iter_detections(spec, progress=False))
    assert calls["warp"] > 0 and calls["full"] < N  # some frames took the tile path
    assert len(whole) == len(tiles) == N
    for a, b in zip(whole, tiles):
        assert np.array_equal(a.registration.H_plate_from_frame, b.registration.H_plate_from_frame), a.frame.index
        assert np.array_equal(a.blobs.boxes_xyxy, b.blobs.boxes_xyxy), a.frame.index
        assert all(np.array_equal(x, y) for x, y in zip(a.blobs.masks, b.blobs.masks)), a.frame.index
    assert sum(len(d.blobs) for d in tiles) == 2 * N


def test_plate_size_that_does_not_match_the_video(tmp_path):
    spec_path, _, _ = _capture(tmp_path / "small", plate_scale=0.25)
    with pytest.raises(ValueError, match=r"plate .*plate\.png is 120x72 px but video .*drone\.mp4 is 480x288"):
        iter_detections(load_spec(spec_path), progress=False)


def test_unregistrable_frames_are_named_and_nothing_is_left_behind(tmp_path):
    spec_path, _, _ = _capture(tmp_path / "other", scene_seed=5)  # the video shows another scene
    with pytest.raises(RegistrationError, match=r"frames could not be registered.*frames 0 \(0\.00 s"):
        list(iter_detections(load_spec(spec_path), progress=False))
    out = tmp_path / "out"
    with pytest.raises(RegistrationError):
        detect_to_dir(load_spec(spec_path), out, overlay=True, progress=False)
    assert list(out.iterdir()) == []


def test_missing_and_corrupt_video(capture, tmp_path):
    spec_path, _, _ = capture
    doc = json.loads(spec_path.read_text())
    doc["drone"]["background"] = str(spec_path.parent / "plate.png")
    doc["drone"]["video"] = str(tmp_path / "gone.mp4")
    spec = parse_spec(doc, tmp_path / "capture.json", check_files=False)
    with pytest.raises(FileNotFoundError, match="gone.mp4"):
        iter_detections(spec, progress=False)
    data = (spec_path.parent / "drone.mp4").read_bytes()
    cut = tmp_path / "cut.mp4"
    # moov is at the end of this file: cutting it leaves no index at all
    cut.write_bytes(data[: len(data) * 2 // 3])
    doc["drone"]["video"] = str(cut)
    spec = parse_spec(doc, tmp_path / "capture.json", check_files=False)
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="cut.mp4"):
        detect_to_dir(spec, out, progress=False)
    assert not out.exists() or list(out.iterdir()) == []


def test_truncated_stream_stops_cleanly_when_asked(capture, tmp_path):
    spec_path, _, _ = capture
    src = spec_path.parent / "drone.mp4"
    fast = tmp_path / "fast.mp4"
    with av.open(str(src)) as i, av.open(str(fast), "w", options={"movflags": "faststart"}) as o:
        st = o.add_stream_from_template(i.streams.video[0])
        for p in i.demux(i.streams.video[0]):
            if p.dts is None:
                continue
            p.stream = st
            o.mux(p)
    data = fast.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) * 2 // 3])
    doc = json.loads(spec_path.read_text())
    doc["drone"]["background"] = str(spec_path.parent / "plate.png")
    doc["drone"]["video"] = str(cut)
    spec = parse_spec(doc, tmp_path / "capture.json", check_files=False)
    with pytest.raises(CorruptVideoError, match=r"cut\.mp4.*last good frame"):
        list(iter_detections(spec, progress=False))
    summary = detect_to_dir(spec, tmp_path / "out", progress=False, on_corrupt="stop")
    reg = pq.read_table(tmp_path / "out" / REGISTRATION_FILE).to_pydict()
    assert 0 < summary["frames"] == len(reg["frame"]) < N
    assert summary["stopped_early_at_s"] == pytest.approx(reg["time_s"][-1], abs=0.15)
    meta = pq.read_metadata(tmp_path / "out" / REGISTRATION_FILE).metadata
    assert float(meta[b"truebox.stopped_early_at_s"]) == pytest.approx(summary["stopped_early_at_s"])


def test_median_background_when_no_plate_is_given(capture, tmp_path):
    spec_path, truth_H, truth_c = capture
    doc = json.loads(spec_path.read_text())
    doc["drone"]["background"] = "median"
    doc["drone"]["video"] = str(spec_path.parent / "drone.mp4")
    spec = parse_spec(doc, tmp_path / "capture.json")
    got = list(iter_detections(spec, progress=False, detector_options={"ghost_frames": 2}))
    assert len(got) == N and all(d.registration.ok for d in got)
    # the plate grid is the first frame's: registrations are relative to it
    H0 = truth_H[0]
    g = np.stack(np.meshgrid(np.linspace(60, W - 60, 6), np.linspace(40, H - 40, 4)), -1).reshape(-1, 2)
    for d in got:
        want = np.linalg.inv(H0) @ truth_H[d.frame.index]
        err = apply_homography(d.registration.H_plate_from_frame, g) - apply_homography(want, g)
        assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.3, d.frame.index
    found = [len(d.blobs) for d in got]
    assert np.mean(np.array(found) == 2) >= 0.8, found


def test_opencv_threads_apply_to_the_front_half_only(capture, monkeypatch):
    from truebox.generator.extract import front

    seen = []
    detect = front.MotionDetector.detect

    def spy(self, *a, **k):
        seen.append(cv2.getNumThreads())
        return detect(self, *a, **k)

    monkeypatch.setattr(front.MotionDetector, "detect", spy)
    spec = load_spec(capture[0])
    before = cv2.getNumThreads()
    outside = [cv2.getNumThreads() for _ in iter_detections(spec, progress=False, end_s=0.25, opencv_threads=1)]
    assert seen == [1, 1, 1] and outside == [before] * 3 and cv2.getNumThreads() == before
    seen.clear()
    list(iter_detections(spec, progress=False, end_s=0.25, opencv_threads=None))
    assert seen == [before] * 3
    with pytest.raises(ValueError, match="opencv_threads"):
        iter_detections(spec, progress=False, opencv_threads=0)


def test_stabiliser_thread_registers_with_the_mask_of_two_frames_before(capture):
    """The stream's registrations are those of a plain loop that hands frame i the mask of frame i - 2."""
    from truebox.generator.extract import front
    from truebox.generator.extract.frames import FrameSource

    spec = load_spec(capture[0])
    got = list(iter_detections(spec, progress=False))
    again = list(iter_detections(spec, progress=False))
    background = front.BackgroundModel.from_plate(front.load_plate(spec.drone.background))
    stab = front.Stabilizer(background.image, roi=spec.drone.roi)
    det = front.MotionDetector(background, spec.ground.ground_map(), spec.vehicles.classes, roi=spec.drone.roi)
    grow = int(np.ceil(front.MASK_GROW_M * front.MASK_LAG / det.plate_m_per_px))
    masks, regs = [], []
    for i, f in enumerate(FrameSource(spec.drone.video, fps=spec.fps, planes=True)):
        reg = stab.estimate(f, masks[i - front.MASK_LAG] if i >= front.MASK_LAG else None)
        blobs = det.detect(front._WorkWarp(f, reg, det), f.index, f.time_s)
        masks.append(front._moving_mask(blobs, det, grow))
        regs.append(reg.H_plate_from_frame)
    assert front.MASK_LAG == 2 and len(got) == len(again) == len(regs) == N
    assert sum(m is not None for m in masks) == N  # the masks did leave points out
    for d, e, h in zip(got, again, regs):
        assert np.array_equal(d.registration.H_plate_from_frame, h), d.frame.index
        assert np.array_equal(e.registration.H_plate_from_frame, h), d.frame.index


def test_closing_a_stream_early_stops_its_threads(capture):
    import threading

    stream = iter_detections(load_spec(capture[0]), progress=False)
    first = [next(stream) for _ in range(3)]
    assert [d.frame.index for d in first] == [0, 1, 2]
    stream.close()
    names = {"truebox-decode", "truebox-register"}
    assert not [t for t in threading.enumerate() if t.name in names and t.is_alive()]


def test_an_error_in_the_stabiliser_thread_reaches_the_reader(capture, monkeypatch):
    from truebox.generator.extract import front

    estimate = front.Stabilizer.estimate

    def failing(self, frame, *a, **k):
        if frame.index == 4:
            raise RuntimeError("stabiliser failed on frame 4")
        return estimate(self, frame, *a, **k)

    monkeypatch.setattr(front.Stabilizer, "estimate", failing)
    seen = []
    with pytest.raises(RuntimeError, match="frame 4"):
        for d in iter_detections(load_spec(capture[0]), progress=False):
            seen.append(d.frame.index)
    assert seen == [0, 1, 2, 3]


def test_prefetch_closes_the_generator_it_runs_and_hands_on_its_error():
    from truebox.generator.extract.front import prefetch

    closed = []

    def numbers():
        try:
            yield from range(100)
        finally:
            closed.append(True)

    it = prefetch(numbers(), depth=2, name="test-prefetch")
    assert [next(it), next(it)] == [0, 1]
    it.close()  # the thread stops, and the generator's finally runs before close returns
    assert closed == [True]

    def failing():
        yield 1
        raise ValueError("frame 1: broken")

    with pytest.raises(ValueError, match="frame 1: broken"):
        list(prefetch(failing(), depth=1, name="test-prefetch"))
