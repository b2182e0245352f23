import io
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from truebox.generator.emit import shards as S
from truebox.schemas import frames as F


def _labels(rng, n, t):
    d = dict(
        time_s=t, drone_time_s=t, track_id=np.arange(n), class_name=np.array(["car"] * n, dtype=object),
        bbox_xyxy=rng.random((n, 4)), quad_px=rng.random((n, 4, 2)), cuboid_px=rng.random((n, 8, 2)),
        truncation=np.zeros(n), visible_fraction=np.ones(n), occlusion_level=np.zeros(n, np.int8),
        center_cam_m=rng.random((n, 3)), size_lwh_m=rng.random((n, 3)),
    )  # fmt: skip
    for k in F.OBJECT_COLUMNS:
        d.setdefault(k, rng.random(n))
    return SimpleNamespace(**d)


def _camera():
    return S.Camera(np.eye(3), np.zeros(5), np.eye(3), np.zeros(3), (64, 48))


def _table(n=250, seed=0):
    rng = np.random.default_rng(seed)
    labs = [_labels(rng, i % 4, i * 0.1) for i in range(n)]
    return S.frames_table(
        capture_id="c", frame=list(range(n)), time_s=[lab.time_s for lab in labs], drone_time_s=[lab.time_s for lab in labs],
        jpeg=[bytes([i % 256]) * 10 for i in range(n)], image_names=[f"{i}.jpg" for i in range(n)],
        camera=_camera(), labels=labs,
    ), labs  # fmt: skip


def test_frames_table_keeps_values_and_shapes():
    table, labs = _table(12)
    assert table.schema.equals(F.frames_schema())
    row = table.slice(7, 1).to_pylist()[0]
    obj = row[F.OBJECTS][2]
    np.testing.assert_allclose(obj[F.OBJ_CUBOID_PX], labs[7].cuboid_px[2], rtol=1e-6)
    np.testing.assert_allclose(obj[F.OBJ_QUAD_PX], labs[7].quad_px[2], rtol=1e-6)
    assert len(row[F.OBJECTS]) == 3 and obj[F.OBJ_CLASS] == "car"
    assert row[F.CAMERA][F.CAMERA_K] == np.eye(3).ravel().tolist()


def test_frames_table_names_the_bad_frame():
    rng = np.random.default_rng(0)
    labs = [_labels(rng, 2, 0.0), _labels(rng, 2, 0.5)]
    labs[1].quad_px = np.zeros((2, 4))
    with pytest.raises(ValueError, match=r"frame labels \[1\] \(time 0.5\): quad_px has shape \(2, 4\), expected \(2, 4, 2\)"):
        S.frames_table(capture_id="c", frame=[0, 1], time_s=[0, 0.5], drone_time_s=[0, 0.5], jpeg=[b"", b""],
                       image_names=["a", "b"], camera=_camera(), labels=labs)  # fmt: skip


def test_shard_writer_cuts_row_groups_and_is_deterministic(tmp_path):
    table, _ = _table(250)
    for name in ("a", "b"):
        with S.ShardWriter(tmp_path / f"{name}.parquet", F.frames_schema()) as w:
            w.write(table.slice(0, 30))
            w.write(table.slice(30, 220))
    md = pq.ParquetFile(tmp_path / "a.parquet").metadata
    assert [md.row_group(i).num_rows for i in range(md.num_row_groups)] == [100, 100, 50]
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()
    jpeg_col = [i for i in range(md.num_columns) if md.row_group(0).column(i).path_in_schema == "image.bytes"][0]
    assert md.row_group(0).column(jpeg_col).compression == "UNCOMPRESSED"
    assert pq.read_table(tmp_path / "a.parquet").equals(table)


def test_shard_writer_leaves_nothing_half_written(tmp_path):
    table, _ = _table(120)
    path = tmp_path / "s.parquet"
    path.write_bytes(b"previous version")
    with pytest.raises(RuntimeError, match="disk full"):
        with S.ShardWriter(path, F.frames_schema()) as w:
            w.write(table)
            raise RuntimeError("disk full")
    assert path.read_bytes() == b"previous version"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.parquet"]


@pytest.mark.parametrize(
    "sizes, max_rows, max_bytes, expected",
    [
        ([10] * 7, 3, 10**9, [(0, 3), (3, 6), (6, 7)]),
        ([10, 10, 10, 10], 100, 25, [(0, 2), (2, 4)]),
        ([50, 1, 1], 100, 20, [(0, 1), (1, 3)]),  # one big row still gets a shard
        ([], 10, 10, [(0, 0)]),
    ],
)
def test_plan_shards(sizes, max_rows, max_bytes, expected):
    assert S.plan_shards(np.array(sizes), max_rows, max_bytes) == expected


def test_tracks_table_fills_missing_reference_points():
    from truebox.schemas import tracks as T

    t = pa.table({T.FRAME: [1, 0], T.TIME_S: [0.1, 0.0], T.TRACK_ID: [7, 7], T.CLASS: ["car", "car"], T.X_M: [1.0, 0.0]})
    out = S.tracks_table("cap", t, ["T"])
    assert out.column(F.CAPTURE_ID).to_pylist() == ["cap", "cap"]
    assert out.column(T.FRAME).to_pylist() == [0, 1]  # sorted by frame
    assert out.column("T_x_m").null_count == 2


def test_hf_datasets_and_duckdb_read_a_generated_dataset(dataset):
    datasets = pytest.importorskip("datasets")
    duckdb = pytest.importorskip("duckdb")
    ds = datasets.load_dataset("parquet", data_dir=str(dataset / "data"))
    assert set(ds) == {"train", "test"}
    row = ds["train"][0]
    assert row["image"].size == (row["width"], row["height"])  # decoded to a PIL image
    assert len(row["objects"]) >= 1 and len(row["objects"][0]["cuboid_px"]) == 8
    cards = datasets.load_dataset(str(dataset), "tracks")  # the README's configs
    assert cards["train"].num_rows > 0 and "capture_id" in cards["train"].column_names
    con = duckdb.connect()
    q = f"select capture_id, count(*) as n, sum(len(objects)) as objs from read_parquet('{dataset}/data/*.parquet') group by 1 order by 1"
    rows = con.execute(q).fetchall()
    assert [r[0] for r in rows] == ["cap0", "cap1", "cap2"]
    total = sum(pq.ParquetFile(p).metadata.num_rows for p in (dataset / "data").glob("*.parquet"))
    assert sum(r[1] for r in rows) == total


def test_shard_row_groups_allow_random_access(dataset):
    for p in (dataset / "data").glob("*.parquet"):
        md = pq.ParquetFile(p).metadata
        assert all(md.row_group(i).num_rows <= 100 for i in range(md.num_row_groups))
        assert md.num_rows <= 20  # max_shard_rows of the fixture
        assert io.BytesIO(p.read_bytes()).read(4) == b"PAR1"
