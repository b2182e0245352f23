import dataclasses

import av
import numpy as np
import pytest

from truebox.generator.roadside.overlay import write_overlay
from truebox.generator.spec import parse_spec

from ._camera import K, tracks_table, true_calibration
from .test_labels import CAR, _static

SMALL = (320, 180)


def _small_calibration():
    Ks = K.copy()
    Ks[:2] *= 0.25
    return dataclasses.replace(true_calibration(), K=Ks, image_size=SMALL)


def _write_video(path, n=6, fps=10):
    with av.open(str(path), "w", format="mp4") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = SMALL[0], SMALL[1], "yuv420p"
        for i in range(n):
            img = np.full((SMALL[1], SMALL[0], 3), 90, np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


@pytest.mark.parametrize("rectified", [False, True])
def test_overlay_draws_the_cuboid_on_every_frame(tmp_path, rectified):
    _write_video(tmp_path / "r.mp4")
    (tmp_path / "d.mp4").write_bytes(b"")
    raw = {
        "name": "o", "drone": {"video": "d.mp4", "background": "median"}, "ground": {"px_per_m": 20.0},
        "roadside": {"video": "r.mp4", "image_size": list(SMALL), "intrinsics": {"fx": 250.0, "fy": 250.0, "cx": 160.0, "cy": 90.0},
                     "correspondences": [[0, 0, 1, 1], [1, 0, 2, 1], [1, 1, 2, 2], [0, 1, 1, 2]]},
    }  # fmt: skip
    spec = parse_spec(raw, tmp_path / "capture.json")
    calib = _small_calibration()
    out = write_overlay(spec, calib, tracks_table(_static(1, 0.0, 8.0, 0.4, CAR, times=tuple(np.arange(0, 1.01, 0.1)))), tmp_path / "ov.mp4", rectified=rectified)
    frames = []
    with av.open(str(out)) as c:
        for f in c.decode(video=0):
            frames.append(f.to_ndarray(format="rgb24"))
    assert len(frames) == 6 and not list(tmp_path.glob(".*part*"))
    # Green cuboid edges near the car's projection, untouched grey far from it.
    img = frames[2].astype(int)
    green = (img[..., 1] > 180) & (img[..., 0] < 120)
    assert green.sum() > 30
    assert np.abs(img[5:20, 5:40] - 90).max() < 12
