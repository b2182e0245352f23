import pyarrow.parquet as pq
import pytest

from shardgen import build_array

from truebox.loaders import FrameDataset, FrameStream, ShardError, find_shards
from truebox.schemas import frames as F


def _column_chunk_start(path, row_group, column_path):
    rg = pq.read_metadata(path).row_group(row_group)
    for j in range(rg.num_columns):
        c = rg.column(j)
        if c.path_in_schema == column_path:
            starts = [c.data_page_offset] + ([c.dictionary_page_offset] if c.has_dictionary_page else [])
            return min(starts)
    raise KeyError(column_path)


def _smash(path, offset, n=32):
    data = bytearray(path.read_bytes())
    data[offset : offset + n] = b"\xff" * n
    path.write_bytes(bytes(data))


def test_index_comes_from_footers(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train")
    assert ds.index.num_rows == len(rows)
    assert ds.index.rg_rows.tolist() == [5, 5, 5, 5, 3, 5, 5, 5, 2]
    assert ds.index.locate(23) == (5, 0)


def test_corrupt_row_group_names_file_and_row_group_and_labels_only_never_reads_images(dataset_copy):
    folder, rows = dataset_copy
    shard = folder / "data" / "train-00001-of-00002.parquet"
    _smash(shard, _column_chunk_start(shard, 2, f"{F.IMAGE}.{F.IMAGE_BYTES}"))
    # labels only: the damaged image column is not read at all
    labels = FrameDataset(folder, "train", images=False)
    assert [int(labels[i][1]["frame"]) for i in range(len(rows))] == list(range(len(rows)))
    assert sorted(int(t["frame"]) for _, t in FrameStream(folder, "train", images=False)) == list(range(len(rows)))
    ds = FrameDataset(folder, "train")
    ds[23 + 9]  # row group 1 of that shard is intact
    with pytest.raises(ShardError, match=r"train-00001-of-00002\.parquet: row group 2: cannot read"):
        ds[23 + 10]
    with pytest.raises(ShardError, match=r"train-00001-of-00002\.parquet: row group 2"):
        list(FrameStream(folder, "train", shuffle=False))


def test_corrupt_jpeg_names_file_row_group_and_frame(dataset_copy):
    folder, rows = dataset_copy
    shard = folder / "data" / "train-00000-of-00002.parquet"
    table = pq.ParquetFile(shard).read()
    img = table.column(F.IMAGE).to_pylist()
    img[7] = {F.IMAGE_BYTES: b"\xff\xd8 not a jpeg", F.IMAGE_PATH: img[7][F.IMAGE_PATH]}
    table = table.set_column(table.schema.get_field_index(F.IMAGE), F.IMAGE, build_array(img, F.image_type()))
    pq.write_table(table, shard, row_group_size=5)
    with pytest.raises(ValueError, match=r"train-00000-of-00002\.parquet: row group 1, row 2 \(frame 7\): cannot decode"):
        FrameDataset(folder, "train")[7]


def test_truncated_footer_names_the_file(dataset_copy):
    folder, _ = dataset_copy
    shard = folder / "data" / "train-00000-of-00002.parquet"
    shard.write_bytes(shard.read_bytes()[:-100])
    with pytest.raises(ShardError, match=r"train-00000-of-00002\.parquet: cannot read the Parquet footer"):
        FrameDataset(folder, "train")


def test_find_shards_reports_missing_shards_and_splits(dataset_copy):
    folder, _ = dataset_copy
    with pytest.raises(FileNotFoundError, match=r"no shard of split 'val' \(splits present: \['train'\]\)"):
        find_shards(folder, "val")
    (folder / "data" / "train-00001-of-00002.parquet").unlink()
    with pytest.raises(FileNotFoundError, match=r"missing shards \[1\] of 2"):
        find_shards(folder, "train")
    with pytest.raises(ValueError, match="needs a split"):
        FrameDataset(folder)


def test_missing_columns_are_named(dataset_copy):
    folder, _ = dataset_copy
    shard = folder / "data" / "train-00000-of-00002.parquet"
    pq.write_table(pq.ParquetFile(shard).read().drop_columns([F.OBJECTS]), shard)
    with pytest.raises(ShardError, match=r"train-00000-of-00002\.parquet: missing columns \['objects'\]"):
        FrameDataset(folder, "train")
