import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from truebox.loaders import FrameDataset, FrameStream, RowGroupShuffleSampler, collate_frames


def _frames(batches):
    return [int(t["frame"]) for _, targets in batches for t in targets]


def _stream_frames(ds, worker=0, num_workers=1):
    # the frame index of each row, in the order the worker reads them, without decoding
    out = []
    for g, rows in ds.plan(worker, num_workers):
        block = ds._read_block(g)
        out += [int(block.columns["frame"][r]) for r in rows]
    return out


@pytest.mark.parametrize("world, workers", [(1, 1), (2, 3), (3, 2), (4, 1), (7, 2)])
def test_stream_ranks_and_workers_cover_every_row_once(dataset_dir, world, workers):
    folder, rows = dataset_dir
    seen = []
    lengths = []
    for rank in range(world):
        ds = FrameStream(folder, "train", images=False, seed=3, rank=rank, world_size=world)
        ds.set_epoch(1)
        mine = [f for w in range(workers) for f in _stream_frames(ds, w, workers)]
        assert len(mine) == len(ds)
        lengths.append(len(mine))
        seen += mine
    assert sorted(seen) == list(range(len(rows)))
    assert max(lengths) - min(lengths) <= 1


def test_stream_drop_uneven_gives_equal_ranks(dataset_dir):
    folder, rows = dataset_dir
    counts = [len(FrameStream(folder, "train", images=False, rank=r, world_size=3, drop_uneven=True)) for r in range(3)]
    assert counts == [len(rows) // 3] * 3


def test_stream_with_dataloader_workers_yields_every_row_once(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameStream(folder, "train", seed=5, buffer_size=8, rank=1, world_size=2)
    dl = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=collate_frames)
    got = _frames(dl)
    other = FrameStream(folder, "train", images=False, seed=5, rank=0, world_size=2)
    assert sorted(got + [int(t["frame"]) for _, t in other]) == list(range(len(rows)))
    assert len(got) == len(set(got)) == len(ds)


def test_shuffle_is_deterministic_per_seed_and_epoch(dataset_dir):
    folder, rows = dataset_dir

    def order(seed, epoch, buffer_size=6):
        ds = FrameStream(folder, "train", images=False, seed=seed, buffer_size=buffer_size)
        ds.set_epoch(epoch)
        return [int(t["frame"]) for _, t in ds]

    a = order(0, 0)
    assert a == order(0, 0)
    assert sorted(a) == list(range(len(rows)))
    assert a != list(range(len(rows)))
    assert order(0, 1) != a and sorted(order(0, 1)) == sorted(a)
    assert order(1, 0) != a
    plain = FrameStream(folder, "train", images=False, shuffle=False)
    assert [int(t["frame"]) for _, t in plain] == list(range(len(rows)))


def test_set_epoch_reaches_persistent_workers(dataset_dir):
    folder, _ = dataset_dir
    ds = FrameStream(folder, "train", images=False, seed=2, buffer_size=4)
    dl = DataLoader(ds, batch_size=5, num_workers=2, collate_fn=collate_frames, persistent_workers=True)
    first = _frames(dl)
    ds.set_epoch(1)
    second = _frames(dl)
    assert sorted(first) == sorted(second) and first != second


def test_map_dataset_in_dataloader_workers(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train")
    sampler = RowGroupShuffleSampler(ds, seed=1)
    dl = DataLoader(ds, batch_size=6, sampler=sampler, num_workers=2, collate_fn=collate_frames)
    got = []
    for images, targets in dl:
        assert images.shape[1:] == (3, rows[0]["height"], rows[0]["width"]) and images.dtype == torch.uint8
        got += [int(t["frame"]) for t in targets]
    assert sorted(got) == list(range(len(rows))) and got != sorted(got)
    # one row group at a time: consecutive rows of the order share their row group
    groups = [ds.index.locate(i)[0] for i in sampler]
    assert sum(a != b for a, b in zip(groups, groups[1:])) == ds.index.num_row_groups - 1


def test_sampler_ranks_partition_the_rows(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", images=False)
    parts = [list(RowGroupShuffleSampler(ds, seed=4, rank=r, world_size=3)) for r in range(3)]
    assert sorted(i for p in parts for i in p) == list(range(len(rows)))


def test_map_dataset_random_access_and_negative_index(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", images=False, cache_row_groups=1)
    for i in np.random.default_rng(0).permutation(len(rows))[:15]:
        assert int(ds[int(i)][1]["frame"]) == rows[i]["frame"]
    assert int(ds[-1][1]["frame"]) == rows[-1]["frame"]
    with pytest.raises(IndexError, match="out of range"):
        ds[len(rows)]


def test_rank_arguments_are_checked(dataset_dir):
    folder, _ = dataset_dir
    with pytest.raises(ValueError, match="rank 2 / world_size 2"):
        len(FrameStream(folder, "train", rank=2, world_size=2))
    with pytest.raises(ValueError, match="both rank and world_size"):
        FrameStream(folder, "train", rank=0)


def test_worker_batches_arrive_in_shared_channels_last_memory_with_their_targets(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", downscale=2)
    dl = DataLoader(ds, batch_size=4, num_workers=1, collate_fn=collate_frames)
    images, targets = next(iter(dl))
    assert images.shape == (4, 3, 48, 64) and images.is_contiguous(memory_format=torch.channels_last)
    for k in range(4):
        image, target = ds[k]
        assert torch.equal(images[k], image.as_subclass(torch.Tensor))
        assert torch.equal(targets[k]["boxes"], target["boxes"]) and targets[k]["boxes"].canvas_size == (48, 64)


@pytest.mark.parametrize("workers, batch", [(2, 4), (3, 2), (4, 3)])
def test_sampler_worker_streams_keep_each_row_group_in_one_worker(dataset_dir, workers, batch):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", images=False)
    plain = list(RowGroupShuffleSampler(ds, seed=2))
    order = list(RowGroupShuffleSampler(ds, seed=2, num_workers=workers, batch_size=batch))
    assert sorted(order) == sorted(plain) == list(range(len(rows))) and order != plain
    groups_of = {w: set() for w in range(workers)}
    full = len(order) // batch
    for i in range(full):  # the DataLoader's round-robin: batch i goes to worker i % workers
        groups_of[i % workers] |= {ds.index.locate(j)[0] for j in order[i * batch : (i + 1) * batch]}
    # contiguous runs of the epoch order: a row group is shared by at most the two runs it straddles
    shared = [g for g in range(ds.index.num_row_groups) if sum(g in s for s in groups_of.values()) > 1]
    assert len(shared) <= workers - 1
    plain_groups = {w: set() for w in range(workers)}
    for i in range(full):
        plain_groups[i % workers] |= {ds.index.locate(j)[0] for j in plain[i * batch : (i + 1) * batch]}
    assert sum(map(len, groups_of.values())) < sum(map(len, plain_groups.values()))
    with pytest.raises(ValueError, match="per-worker streams need"):
        RowGroupShuffleSampler(ds, num_workers=2)
