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
