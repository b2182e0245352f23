"""FrameSource: PTS timing with gaps, stride and time range, grey frames, bad files."""

from __future__ import annotations

from fractions import Fraction

import av
import cv2
import numpy as np
import pytest

from truebox.generator.extract.frames import CorruptVideoError, FrameSource, PlanarFrame, VideoError, area_reduce

FPS = 10
N = 30
DROPPED = (7, 8)


def _write_video(path, n=N, dropped=DROPPED, size=(160, 96), faststart=True):
    """Frames whose mean grey level encodes their index; frames in ``dropped`` are never written."""
    opts = {"movflags": "faststart"} if faststart else {}
    with av.open(str(path), "w", options=opts) as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height = size
        s.pix_fmt = "yuv420p"
        s.options = {"preset": "ultrafast", "crf": "10", "bf": "0"}
        s.codec_context.time_base = Fraction(1, FPS)
        rng = np.random.default_rng(0)
        for i in range(n):
            if i in dropped:
                continue
            img = np.clip(rng.normal(0, 30, (size[1], size[0], 3)) + 5 * i + 20, 0, 255).astype(np.uint8)
            f = av.VideoFrame.from_ndarray(img, format="bgr24")
            f.pts = i
            f.time_base = Fraction(1, FPS)
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return _write_video(tmp_path_factory.mktemp("frames") / "drone.mp4")


def test_timestamps_keep_gaps_of_dropped_frames(video):
    src = FrameSource(video)
    frames = list(src)
    idx = [f.index for f in frames]
    assert idx == [i for i in range(N) if i not in DROPPED]
    for f in frames:
        assert f.time_s == pytest.approx(f.index / FPS, abs=1e-6)
        assert f.image.shape == (96, 160, 3) and f.image.dtype == np.uint8
    assert src.fps == pytest.approx(FPS, rel=0.2)
    assert src.size == (160, 96)
    assert src.stopped_early_at_s is None


def test_stride_range_and_gray(video):
    frames = list(FrameSource(video, stride=3, start_s=1.0, end_s=2.5, gray=True))
    assert [f.index for f in frames] == [12, 15, 18, 21, 24]
    assert frames[0].image.shape == (96, 160)
    # grey is the luma of the BGR frame
    bgr = next(f for f in FrameSource(video, start_s=1.2, end_s=1.3))
    luma = bgr.image @ np.array([0.114, 0.587, 0.299])
    assert abs(float(luma.mean()) - float(frames[0].image.mean())) < 3.0


def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.mp4"):
        FrameSource(tmp_path / "nope.mp4")


def test_not_a_video_names_it(tmp_path):
    p = tmp_path / "text.mp4"
    p.write_text("this is not a video")
    with pytest.raises(VideoError, match="text.mp4"):
        FrameSource(p)


def test_truncated_file_raises_with_last_good_time_or_stops(video, tmp_path):
    data = video.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptVideoError, match=r"cut\.mp4.*last good frame at \d+\.\d+ s") as ei:
        list(FrameSource(cut))
    assert ei.value.last_good_s is not None and 0 < ei.value.last_good_s < 2.5
    src = FrameSource(cut, on_corrupt="stop")
    frames = list(src)
    assert 0 < len(frames) < N - len(DROPPED)
    assert src.stopped_early_at_s == pytest.approx(frames[-1].time_s, abs=0.15)


def test_bad_arguments(video):
    with pytest.raises(ValueError, match="stride"):
        FrameSource(video, stride=0)
    with pytest.raises(ValueError, match="on_corrupt"):
        FrameSource(video, on_corrupt="ignore")
    with pytest.raises(ValueError, match="end_s"):
        FrameSource(video, start_s=2.0, end_s=1.0)


def _write_smooth_video(path, n=4, size=(160, 96)):
    """Frames of smooth colour (what footage of a scene looks like to 4:2:0 chroma)."""
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height = size
        s.pix_fmt = "yuv420p"
        s.options = {"preset": "ultrafast", "crf": "8"}
        rng = np.random.default_rng(1)
        for i in range(n):
            base = rng.uniform(30, 220, (size[1] // 16, size[0] // 16, 3)).astype(np.float32)
            img = cv2.resize(base, size, interpolation=cv2.INTER_CUBIC)
            img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def test_planar_frames_convert_like_the_decoder(tmp_path):
    video = _write_smooth_video(tmp_path / "smooth.mp4")
    planar = list(FrameSource(video, planes=True))
    bgr = list(FrameSource(video))
    assert [f.index for f in planar] == [f.index for f in bgr]
    p, b = planar[1], bgr[1].image
    assert isinstance(p, PlanarFrame) and p.image.shape == (96, 160) and p.chroma[0].shape == (48, 80)
    assert np.array_equal(p.to_bgr(), b)  # the decoder's own conversion while the frame is held
    own = PlanarFrame(p.index, p.time_s, p.image, p.chroma, p.full_range)  # planes only: BT.601 by OpenCV
    assert np.abs(own.to_bgr().astype(int) - b).mean() < 3.0  # chroma upsampled by OpenCV, not swscale
    for k in (2, 4):
        small = p.reduced_bgr(k)
        assert small.shape == (96 // k, 160 // k, 3)
        assert np.abs(small.astype(int) - area_reduce(b, k)).mean() < 2.0
    assert np.abs(p.gray().astype(int) - cv2.cvtColor(b, cv2.COLOR_BGR2GRAY)).mean() < 2.0
    with pytest.raises(ValueError, match="even k"):
        p.reduced_bgr(3)


def test_a_region_of_the_reduced_frame_is_that_crop_of_the_whole(tmp_path):
    video = _write_smooth_video(tmp_path / "smooth.mp4", size=(162, 98))  # odd chroma planes: 81 x 49
    p = list(FrameSource(video, planes=True))[1]
    own = PlanarFrame(p.index, p.time_s, p.image, p.chroma, p.full_range)
    for frame, k in ((own, 2), (own, 4), (p, 1)):
        whole = frame.reduced_bgr(k)
        h, w = whole.shape[:2]
        for x0, y0, x1, y1 in ((0, 0, w, h), (3, 5, 17, 11), (w - 7, h - 4, w, h), (0, h - 1, 1, h)):
            part = frame.reduced_bgr(k, (x0, y0, x1, y1))
            assert np.array_equal(part, whole[y0:y1, x0:x1]), (k, x0, y0, x1, y1)
    with pytest.raises(ValueError, match="region"):
        own.reduced_bgr(2, (0, 0, 200, 10))


def test_area_reduce_is_the_block_mean():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (37, 50, 3)).astype(np.float32)
    for k in (2, 3, 4, 6):
        want = img[: 37 // k * k, : 50 // k * k].reshape(37 // k, k, 50 // k, k, 3).mean(axis=(1, 3))
        assert np.allclose(area_reduce(img, k), want, atol=1e-3), k
    with pytest.raises(ValueError, match="factor"):
        area_reduce(img, 0)
