import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from shardgen import build_array

from truebox.loaders.drone import DroneChipDataset, DroneViewDataset
from truebox.schemas import coco as C
from truebox.schemas import frames as F
from truebox.schemas import tracks as T

PLATE_H, PLATE_W = 160, 240
FRONT, REAR = (220, 40, 40), (40, 40, 220)


def _corners(cu, cv, length, width, yaw_img):
    """FL FR RR RL in plate pixels (v down); yaw_img is the screen angle of the front, radians."""
    f = np.array([np.cos(yaw_img), np.sin(yaw_img)])
    left = np.array([f[1], -f[0]])  # left of the heading on screen, with v down
    c = np.array([cu, cv])
    return np.array([c + f * length / 2 + left * width / 2, c + f * length / 2 - left * width / 2,
                     c - f * length / 2 - left * width / 2, c - f * length / 2 + left * width / 2])  # fmt: skip


def _draw(rows):
    """Plate with every box filled: front half red, rear half blue."""
    img = np.full((3, PLATE_H, PLATE_W), 90, dtype=np.uint8)
    vv, uu = np.mgrid[0:PLATE_H, 0:PLATE_W] + 0.5
    for r in rows:
        q = np.asarray(r[T.CORNERS_PX]).reshape(4, 2)
        c = q.mean(axis=0)
        f = (q[0] + q[1]) / 2 - c
        half_l = np.linalg.norm(f)
        f = f / half_l
        s = np.array([-f[1], f[0]])
        half_w = np.linalg.norm(q[0] - q[1]) / 2
        a = (uu - c[0]) * f[0] + (vv - c[1]) * f[1]
        b = (uu - c[0]) * s[0] + (vv - c[1]) * s[1]
        inside = (np.abs(a) <= half_l) & (np.abs(b) <= half_w)
        for ch in range(3):
            img[ch][inside & (a >= 0)] = FRONT[ch]
            img[ch][inside & (a < 0)] = REAR[ch]
    return torch.from_numpy(img)


@pytest.fixture(scope="module")
def tracks_dir(tmp_path_factory):
    rng = np.random.default_rng(3)
    schema = F.tracks_shard_schema()
    rows = []
    for frame in range(4):
        for k, tid in enumerate((5, 9)):
            yaw = rng.uniform(-np.pi, np.pi)
            q = _corners(60 + 110 * k + rng.uniform(-5, 5), 80 + rng.uniform(-10, 10), 44, 20, yaw)
            row = {name: float(rng.normal()) for name in schema.names}
            row.update({
                F.CAPTURE_ID: "cap", T.FRAME: frame, T.TIME_S: frame / 25, T.TRACK_ID: tid,
                T.CLASS: "car" if k == 0 else "truck", T.CORNERS_PX: q.ravel().tolist(),
                T.VISIBLE: True, T.TRUNCATED: False, T.OCCLUDED: bool(k),
            })  # fmt: skip
            rows.append(row)
    folder = tmp_path_factory.mktemp("drone")
    (folder / "tracks").mkdir()
    table = __import__("pyarrow").Table.from_arrays([build_array([r[f.name] for r in rows], f.type) for f in schema], schema=schema)
    pq.write_table(table, folder / "tracks" / "train-00000-of-00001.parquet")
    images = {f: _draw([r for r in rows if r[T.FRAME] == f]) for f in range(4)}
    return folder, rows, (lambda cap, frame: images[frame])


def test_drone_view_frames_hold_the_oriented_boxes(tracks_dir):
    folder, rows, source = tracks_dir
    ds = DroneViewDataset(folder, "train", canvas_size=(PLATE_H, PLATE_W))
    assert len(ds) == 4
    image, t = ds[2]
    assert image is None
    want = [r for r in rows if r[T.FRAME] == 2]
    np.testing.assert_allclose(t["quads"].numpy(), [r[T.CORNERS_PX] for r in want], rtol=1e-6)
    assert t["quads"].format.name == "XYXYXYXY" and t["quads"].canvas_size == (PLATE_H, PLATE_W)
    assert t["labels"].tolist() == [C.category_id("car"), C.category_id("truck")]
    assert t["track_ids"].tolist() == [5, 9] and t[T.OCCLUDED].tolist() == [False, True]
    np.testing.assert_allclose(t[T.SPEED_MPS].numpy(), [r[T.SPEED_MPS] for r in want], rtol=1e-6)
    q = t["quad_points"]
    assert torch.allclose(t["boxes"][:, :2], q.min(dim=1).values) and torch.allclose(t["boxes"][:, 2:], q.max(dim=1).values)
    only_trucks = DroneViewDataset(folder, "train", canvas_size=(PLATE_H, PLATE_W), classes=["truck"])
    assert only_trucks[0][1]["track_ids"].tolist() == [9]
    with pytest.raises(ValueError, match="canvas_size"):
        DroneViewDataset(folder, "train")


def test_drone_view_images_match_boxes(tracks_dir):
    folder, _, source = tracks_dir
    image, t = DroneViewDataset(folder, "train", image_source=source)[1]
    assert t["quads"].canvas_size == tuple(image.shape[-2:])
    for q in t["quad_points"]:
        u, v = q.mean(dim=0).long().tolist()
        assert image[:, v, u].tolist() in (list(FRONT), list(REAR))


def test_chips_are_turned_to_face_right(tracks_dir):
    folder, rows, source = tracks_dir
    ds = DroneChipDataset(folder, "train", image_source=source, chip_px=64, context=1.5)
    assert len(ds) == len(rows)
    for i in range(len(ds)):
        chip, t = ds[i]
        assert chip.shape == (3, 64, 64)
        q = t["quad_points"][0]
        front, rear = (q[0] + q[1]) / 2, (q[2] + q[3]) / 2
        # the front points to +u and the box sits in the middle of the chip at a fixed scale
        assert front[0] - rear[0] > 25 and abs(front[1] - rear[1]) < 1.0
        assert torch.allclose(q.mean(dim=0), torch.tensor([32.0, 32.0]), atol=1.5)
        # pixels: red ahead of the centre, blue behind it
        assert chip[0, 32, 40] > 150 and chip[2, 32, 40] < 100
        assert chip[2, 32, 24] > 150 and chip[0, 32, 24] < 100
        assert int(t["track_ids"][0]) in (5, 9)
