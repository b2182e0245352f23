import json

import numpy as np
import pytest

from truebox.generator.cli import main
from truebox.generator.geometry import apply_homography
from truebox.generator.roadside.lens import LensModel

from .test_calibration import _correspondences
from ._camera import DIST, H_GROUND_FROM_PLATE, K, PX_PER_M, SIZE, pinhole_scene


def _write_spec(tmp_path, corr, known_k=True, px_per_m=PX_PER_M):
    (tmp_path / "d.mp4").write_bytes(b"")
    (tmp_path / "r.mp4").write_bytes(b"")  # undecodable: the figure gets a blank roadside panel
    doc = {
        "name": "cli",
        "drone": {"video": "d.mp4", "background": "median"},
        "ground": {"px_per_m": px_per_m, "origin_px": [1000.0, 1000.0]},
        "roadside": {
            "video": "r.mp4", "image_size": list(SIZE),
            "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
            "distortion": DIST.tolist(), "correspondences": corr.tolist(),
        },
    }  # fmt: skip
    if not known_k:
        del doc["roadside"]["intrinsics"], doc["roadside"]["distortion"]
    path = tmp_path / "capture.json"
    path.write_text(json.dumps(doc))
    return path


def test_calibrate_command_reports_and_writes(tmp_path, capsys):
    spec = _write_spec(tmp_path, _correspondences(np.random.default_rng(21)))
    assert main(["calibrate", str(spec), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert "inliers 12/13, outliers [5]" in text
    height = float(text.split(" m, height ")[1].split()[0])
    pitch = float(text.split("pitch ")[1].split()[0])
    assert abs(height - 8.0) < 0.2 and abs(pitch - 18.0) < 0.5
    row5 = text.split("\n")[6].split()
    assert row5[0] == "5" and float(row5[1]) > 20 and row5[-1] == "NO"
    saved = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert saved["inliers"][5] is False and abs(saved["camera"]["height_m"] - 8.0) < 0.2
    assert (tmp_path / "out" / "calibration.png").stat().st_size > 10_000


def test_calibrate_command_names_the_bad_rows(tmp_path, capsys):
    corr = _correspondences(np.random.default_rng(22), misclick=None)
    corr[9, :2] = corr[2, :2]
    spec = _write_spec(tmp_path, corr)
    assert main(["calibrate", str(spec), "--no-figure"]) == 1
    assert "repeated source points at rows 2 and 9" in capsys.readouterr().err
    assert not (tmp_path / "roadside" / "calibration.json").exists()


def test_calibrate_command_prints_the_estimated_focal_length(tmp_path, capsys):
    _, _, _, corr = pinhole_scene(np.random.default_rng(4), 1100.0, 20.0)
    spec = _write_spec(tmp_path, corr, known_k=False)
    assert main(["calibrate", str(spec), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "out" / "calibration.png").stat().st_size > 10_000
    line = next(x for x in text.splitlines() if x.startswith("estimated focal length"))
    f, sigma = float(line.split()[3]), float(line.split()[5])
    assert abs(f - 1100.0) < max(4 * sigma, 1.0) and 0 < sigma < 30
    assert "principal point at the image centre (639.5, 359.5)" in line and "focal fx" not in text
    height_sigma = float(text.split(" m, height ")[1].split()[3])
    assert 0 < height_sigma < 0.3 and "deg (down) +- " in text
    saved = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert saved["focal_estimated"] is True and saved["K"][0][0] == pytest.approx(f, abs=0.1)


def test_calibrate_command_warns_when_an_unknown_k_meets_a_distorting_lens(tmp_path, capsys):
    K_, R, t, corr = pinhole_scene(np.random.default_rng(6), 1000.0, 18.0)
    ground = np.column_stack([apply_homography(H_GROUND_FROM_PLATE, corr[:, :2]), np.zeros(len(corr))])
    corr[:, 2:] = LensModel(K_, DIST).project(ground @ R.T + t)  # points over the whole frame, barrel distortion
    spec = _write_spec(tmp_path, corr, known_k=False)
    assert main(["calibrate", str(spec), "--no-figure"]) == 0
    out = capsys.readouterr().out
    assert "estimated focal length" in out and "warning: many points disagree with a distortion-free camera" in out


def test_calibrate_command_warns_about_an_implausible_camera(tmp_path, capsys):
    # A ground map ten times too fine: the same view, a camera 0.8 m up.
    spec = _write_spec(tmp_path, _correspondences(np.random.default_rng(21)), px_per_m=10 * PX_PER_M)
    assert main(["calibrate", str(spec), "--no-figure"]) == 0
    out = capsys.readouterr().out
    assert "height 0.80 m" in out and "warning: a camera 0.80 m above the ground pitched 18.0 deg down is unusual" in out
