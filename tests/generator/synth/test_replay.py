import csv

import pytest

from truebox.generator.geometry import wrap_angle
from truebox.generator.spec import load_spec
from truebox.generator.synth import load_truth, render_capture
from truebox.generator.synth.replay import CLIP_FPS
from truebox.schemas import tracks as T


def test_replay_follows_the_real_tracks(tmp_path, realdata_path):
    root = realdata_path
    path = render_capture("replay:intersection_04", tmp_path, seed=1, seconds=1.0, size=(420, 336), roadside=False, gps=True, preset="ultrafast", threads=1)
    spec = load_spec(path)
    ratio = float((root / "ratios" / "intersection_04_ratio_pixel2meter.txt").read_text().split()[0])
    assert spec.ground.px_per_m == pytest.approx(ratio * 420 / 838)
    assert spec.fps == pytest.approx(CLIP_FPS)
    tb = load_truth(path).to_pandas()
    assert len(tb) > 0
    with open(root / "trajectories_filtered" / "intersection_04_traj_veh_filtered.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f)]
    # at the clip's own rate every capture frame is a real sample: the truth equals it (X = x, Y = -y, yaw = -psi)
    moving = tb[tb[T.SPEED_MPS] > 0.5]
    assert len(moving) > 0
    r0 = moving.iloc[0]
    cands = [r for r in rows if abs(float(r["x_est"]) - r0[T.X_M]) < 1e-9 and abs(-float(r["y_est"]) - r0[T.Y_M]) < 1e-9]
    assert len(cands) == 1
    assert wrap_angle(-float(cands[0]["psi_est"]) - r0[T.YAW_RAD]) == pytest.approx(0.0, abs=1e-9)
    assert set(tb[T.CLASS]) <= {"car", "van", "bus"}


def test_replay_names_a_missing_clip(tmp_path, realdata_path):
    with pytest.raises(FileNotFoundError, match="clips available"):
        render_capture("replay:nowhere_99", tmp_path, seconds=0.5, roadside=False, gps=False)
