import torch

from truebox.loaders import FrameDataset, collate_frames, concat_objects


def test_collate_stacks_same_size_images_and_keeps_targets(dataset_dir):
    ds = FrameDataset(dataset_dir[0], "train")
    batch = [ds[i] for i in range(6)]
    images, targets = collate_frames(batch)
    assert images.shape == (6, 3, 96, 128) and type(images) is torch.Tensor
    assert [len(t["boxes"]) for t in targets] == [len(b[1]["boxes"]) for b in batch]
    small = [(b[0][:, :50], b[1]) for b in batch[:2]]
    images, _ = collate_frames(small + batch[2:4])
    assert isinstance(images, list) and images[0].shape == (3, 50, 128)


def test_collate_labels_only_and_encoded(dataset_dir):
    images, targets = collate_frames([FrameDataset(dataset_dir[0], "train", images=False)[i] for i in range(3)])
    assert images is None and len(targets) == 3
    images, _ = collate_frames([FrameDataset(dataset_dir[0], "train", decode=False)[i] for i in range(3)])
    assert isinstance(images, list) and all(im.dim() == 1 for im in images)


def test_concat_objects_indexes_the_batch(dataset_dir):
    ds = FrameDataset(dataset_dir[0], "train", images=False)
    targets = [ds[i][1] for i in range(8)]
    out = concat_objects(targets)
    counts = [len(t["labels"]) for t in targets]
    assert out["boxes"].shape == (sum(counts), 4) and out["cuboids"].shape == (sum(counts), 8, 2)
    assert out["batch_index"].tolist() == [i for i, c in enumerate(counts) for _ in range(c)]
    assert torch.equal(out["speed_mps"], torch.cat([t["speed_mps"] for t in targets]))


def test_targets_cross_processes_as_the_same_tv_tensors(dataset_dir):
    import io
    import pickle
    from multiprocessing.reduction import ForkingPickler

    from torchvision import tv_tensors

    _, targets = collate_frames([FrameDataset(dataset_dir[0], "train")[i] for i in range(4)])
    buf = io.BytesIO()
    ForkingPickler(buf).dump(targets)
    back = pickle.loads(buf.getvalue())
    assert len(back) == len(targets)
    for a, b in zip(targets, back):
        assert a.keys() == b.keys()
        for k in a:
            assert type(a[k]) is type(b[k]), k
            if isinstance(a[k], torch.Tensor):
                assert torch.equal(a[k].as_subclass(torch.Tensor), b[k].as_subclass(torch.Tensor)), k
            else:
                assert a[k] == b[k]
        assert b["quads"].format == tv_tensors.BoundingBoxFormat.XYXYXYXY and b["boxes"].canvas_size == a["boxes"].canvas_size
        assert b["quads"].clamping_mode is None and b["cuboids"].canvas_size == a["cuboids"].canvas_size


def test_decoded_batches_keep_the_decoders_channels_last_memory(dataset_dir):
    ds = FrameDataset(dataset_dir[0], "train")
    batch = [ds[i] for i in range(4)]
    images, _ = collate_frames(batch)
    assert images.shape == (4, 3, 96, 128)
    assert images.is_contiguous(memory_format=torch.channels_last) and not images.is_contiguous()
    assert torch.equal(images, torch.stack([b[0].as_subclass(torch.Tensor).contiguous() for b in batch]))
    # images of (C, H, W) memory (after most transforms) stack as (C, H, W) memory
    images, _ = collate_frames([(b[0].contiguous(), b[1]) for b in batch])
    assert images.is_contiguous() and torch.equal(images, torch.stack([b[0].contiguous() for b in batch]))


def _round_trip(targets):
    import io
    import pickle
    from multiprocessing.reduction import ForkingPickler

    buf = io.BytesIO()
    ForkingPickler(buf).dump(targets)
    return pickle.loads(buf.getvalue())


def _assert_same_targets(a_list, b_list):
    assert len(a_list) == len(b_list)
    for a, b in zip(a_list, b_list):
        assert list(a) == list(b)
        for k in a:
            assert type(a[k]) is type(b[k]), k
            if isinstance(a[k], torch.Tensor):
                assert a[k].shape == b[k].shape and a[k].dtype == b[k].dtype, k
                assert torch.equal(a[k].as_subclass(torch.Tensor), b[k].as_subclass(torch.Tensor)), k
                assert getattr(a[k], "canvas_size", None) == getattr(b[k], "canvas_size", None), k
            else:
                assert a[k] == b[k], k


def test_batch_targets_are_packed_per_key_and_rebuilt_exactly(dataset_dir):
    from truebox.loaders.collate import TargetList, _pack_columns

    ds = FrameDataset(dataset_dir[0], "train", images=False)
    targets = TargetList(ds[i][1] for i in range(12))
    assert any(len(t["boxes"]) == 0 for t in targets) and any(len(t["boxes"]) > 2 for t in targets)
    n, keys, columns = _pack_columns(targets)
    assert n == 12 and keys == tuple(targets[0]) and len(columns) == len(keys)  # one array per key for the batch
    _assert_same_targets(targets, _round_trip(targets))
    assert _round_trip(TargetList([{}, {}, {}])) == [{}, {}, {}]
    # entries of one key that cannot be joined (different trailing shapes) travel as a list
    odd = TargetList(dict(t, extra=torch.zeros(2, i + 1)) for i, t in enumerate(targets[:3]))
    assert _pack_columns(odd)[2][-1][2] == "list"
    _assert_same_targets(odd, _round_trip(odd))
    # targets with different keys go one by one
    mixed = TargetList([dict(targets[0], note="x"), targets[1]])
    assert _pack_columns(mixed) is None
    _assert_same_targets(mixed, _round_trip(mixed))
