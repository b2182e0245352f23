"""Torch datasets over the frames shards (``DIR/data/{split}-*.parquet``).

:class:`FrameDataset` is map-style: random access by row through the row-group
index of the footers, with an LRU of open files per process and a small cache
of decoded row groups (reading one row reads its row group's columns, so pair
it with :class:`RowGroupShuffleSampler` or sequential access for speed).

:class:`FrameStream` is iterable: it streams whole row groups, splits the rows
of an epoch across DDP ranks and DataLoader workers without duplicates or gaps,
and shuffles with a seeded buffer; :meth:`FrameStream.set_epoch` changes the
order deterministically (it reaches persistent workers too).

Both yield ``(image, target)``: ``image`` is a ``(3, H, W)`` uint8 ``tv_tensors.Image``
(``decode=True``; ``(3, ceil(H / s), ceil(W / s))`` with ``downscale=s``), the JPEG as a
``(bytes,)`` uint8 tensor (``decode=False``) or None (``images=False``: the image column is
never read); ``target`` is described in :mod:`truebox.loaders.frames`.

Per sample, the cost is the JPEG decode and little else: a row group is read and
converted once (its target tensors built per field for all its rows at once), the
encoded bytes go to ``decode_jpeg`` straight from the Arrow buffer, ``collate_frames``
stacks the batch into shared memory with one plain copy and sends all its targets as one
array per key. Keep ``pin_memory`` off when training on the CPU.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, Sampler, get_worker_info

from truebox.loaders.frames import REQUIRED_COLUMNS, FrameBlock, ObjectFilter, check_downscale, columns_for, torchvision_mode
from truebox.loaders.shards import SHARD_NAME, ShardIndex, ShardReader, resolve_shards
from truebox.schemas import coco as C
from truebox.schemas import frames as F

Source = str | os.PathLike | Sequence[str | os.PathLike]


def _image_dir(paths: Sequence[Path]) -> Path | None:
    """``DIR/images/{split}`` for shards at ``DIR/data/{split}-...parquet``."""
    m = SHARD_NAME.match(paths[0].name)
    if m is None:
        return paths[0].parent
    return paths[0].parent.parent / C.images_dir(m["split"])


class _FrameSource:
    """What both datasets share: the index, the reader and the sample options."""

    def __init__(
        self,
        source: Source,
        split: str | None,
        *,
        transforms: Callable[[Any, dict], tuple[Any, dict]] | None,
        decode: bool,
        images: bool,
        object_filter: ObjectFilter | None,
        image_mode: str,
        max_open_files: int,
        downscale: int,
    ):
        paths = resolve_shards(source, split)
        self.index = ShardIndex.from_footers(paths, REQUIRED_COLUMNS)
        self.reader = ShardReader(self.index, max_open_files)
        self.images = images
        self.decode = decode and images
        if transforms is not None and not self.decode:
            raise ValueError("transforms need decoded images: use decode=True and images=True")
        if images and F.IMAGE not in self.index.schema.names:
            raise ValueError(f"{paths[0]}: the shard has no image column (use images=False for labels only)")
        self.downscale = check_downscale(downscale)
        if self.downscale != 1 and not self.decode:
            raise ValueError("downscale decodes at reduced resolution: use decode=True and images=True")
        torchvision_mode(image_mode)
        self.transforms = transforms
        self.object_filter = object_filter
        self.image_mode = image_mode
        self.columns = columns_for(self.index.schema.names, images)
        self.image_dir = _image_dir(paths)

    def _read_block(self, g: int) -> FrameBlock:
        table = self.reader.read(g, self.columns)
        return FrameBlock.from_table(table, self.index.describe(g), self.object_filter, self.image_dir)

    def _sample(self, block: FrameBlock, r: int) -> tuple[Any, dict]:
        target = block.target(r, self.downscale)
        if not self.images:
            return None, target
        if not self.decode:
            return block.encoded(r).clone(), target
        image = block.image(r, self.image_mode, self.downscale)
        if self.transforms is not None:
            image, target = self.transforms(image, target)
        return image, target


class FrameDataset(_FrameSource, Dataset):
    """Map-style dataset: row ``i`` of the concatenated shards.

    Args:
        source: a dataset folder (with ``split``), one shard, or a list of shards.
        split: split name when ``source`` is a folder.
        transforms: ``transforms(image, target) -> (image, target)``, e.g. a
            ``torchvision.transforms.v2.Compose``; needs decoded images.
        decode: decode the JPEG (else the encoded bytes are returned).
        images: read the image column at all (False: labels only, image is None).
        object_filter: objects to keep (all fields consistently).
        image_mode: ``'RGB'`` (3 channels), ``'GRAY'`` or ``'UNCHANGED'``.
        downscale: 1, 2, 4 or 8: decode at ``1 / downscale`` resolution with libjpeg's
            scaled IDCT (far cheaper than a full decode and a resize), labels and
            ``camera_K`` scaled to match (see :mod:`truebox.loaders.frames`).
        cache_row_groups: decoded row groups kept per process.
        max_open_files: shard files kept open per process.
    """

    def __init__(
        self,
        source: Source,
        split: str | None = None,
        *,
        transforms: Callable | None = None,
        decode: bool = True,
        images: bool = True,
        object_filter: ObjectFilter | None = None,
        image_mode: str = "RGB",
        downscale: int = 1,
        cache_row_groups: int = 2,
        max_open_files: int = 8,
    ):
        super().__init__(
            source, split, transforms=transforms, decode=decode, images=images,
            object_filter=object_filter, image_mode=image_mode, max_open_files=max_open_files,
            downscale=downscale,
        )  # fmt: skip
        if cache_row_groups < 1:
            raise ValueError(f"cache_row_groups must be >= 1, got {cache_row_groups}")
        self.cache_row_groups = cache_row_groups
        self._cache: OrderedDict[int, FrameBlock] = OrderedDict()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state

    def __len__(self) -> int:
        return self.index.num_rows

    def block(self, g: int) -> FrameBlock:
        """Decoded global row group ``g`` (cached)."""
        b = self._cache.get(g)
        if b is not None:
            self._cache.move_to_end(g)
            return b
        b = self._read_block(g)
        self._cache[g] = b
        while len(self._cache) > self.cache_row_groups:
            self._cache.popitem(last=False)
        return b

    def __getitem__(self, i: int) -> tuple[Any, dict]:
        i = int(i)
        if i < 0:
            i += len(self)
        g, r = self.index.locate(i)
        return self._sample(self.block(g), r)

    def targets(self) -> Iterator[dict]:
        """Every row's target in order, without touching the image column."""
        for g in range(self.index.num_row_groups):
            table = self.reader.read(g, columns_for(self.index.schema.names, images=False))
            b = FrameBlock.from_table(table, self.index.describe(g), self.object_filter)
            for r in range(b.num_rows):
                yield b.target(r)


class RowGroupShuffleSampler(Sampler[int]):
    """Random order that visits one row group at a time (shuffled groups, shuffled rows within).

    With :class:`FrameDataset` this reads every row group once per epoch, so a
    shuffled epoch costs what a sequential one does. Pass ``rank``/``world_size``
    for DDP: rank r takes a contiguous share of the epoch's order (sizes differ by
    at most one row).

    DataLoader hands batch ``i`` to worker ``i % num_workers``, so with plain orders
    every worker reads (and converts) every row group. Given the loader's
    ``num_workers`` and ``batch_size``, the order is cut into one contiguous stream of
    whole batches per worker and the streams are interleaved batch by batch: each
    worker then reads only its own row groups (the same rows, a different order).

    Args:
        dataset: a :class:`FrameDataset`.
        seed: base seed; the order is a function of ``(seed, epoch)``.
        num_workers, batch_size: the DataLoader's, for the per-worker streams (0 or 1 worker: one stream).
    """

    def __init__(
        self,
        dataset: FrameDataset,
        seed: int = 0,
        rank: int | None = None,
        world_size: int | None = None,
        num_workers: int = 0,
        batch_size: int | None = None,
    ):
        self.index = dataset.index
        self.seed = int(seed)
        self.epoch = 0
        self.rank, self.world_size = _rank_world(rank, world_size)
        if num_workers < 0 or (num_workers > 1 and (batch_size is None or batch_size < 1)):
            raise ValueError(
                f"num_workers {num_workers}, batch_size {batch_size}: per-worker streams need num_workers >= 0 and batch_size >= 1"
            )
        self.num_workers = int(num_workers)
        self.batch_size = batch_size

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[int]:
        n = self.index.num_rows
        lo, hi = _share(n, self.rank, self.world_size)
        parts = [int(self.index.rg_start[g]) + rows for g, rows in _rows_in_range(self.index, self.seed, self.epoch, True, lo, hi)]
        order = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        if self.num_workers > 1:
            order = _worker_streams(order, self.num_workers, int(self.batch_size))
        return iter(order.tolist())

    def __len__(self) -> int:
        lo, hi = _share(self.index.num_rows, self.rank, self.world_size)
        return hi - lo


def _worker_streams(order: np.ndarray, workers: int, batch: int) -> np.ndarray:
    """``order`` re-arranged so that round-robin batch ``i`` (worker ``i % workers``) comes from worker's contiguous stream.

    The full batches are split into ``workers`` contiguous runs (the first runs one batch
    longer when they do not divide evenly, so the last round still starts at worker 0) and
    emitted one batch from each run in turn; a final partial batch stays last.
    """
    full = len(order) // batch
    batches = order[: full * batch].reshape(full, batch)
    starts = [-(-full * w // workers) for w in range(workers + 1)]
    runs = [batches[starts[w] : starts[w + 1]] for w in range(workers)]
    out = [runs[w][j] for j in range(len(runs[0])) for w in range(workers) if j < len(runs[w])]
    return np.concatenate(out + [order[full * batch :]]) if out else order

class FrameStream(_FrameSource, IterableDataset):
    """Iterable dataset: streams row groups, sharded over ranks and workers.

    The rows of an epoch are put in one global order (row groups shuffled, rows
    within each shuffled, both seeded by ``(seed, epoch)``; file order when
    ``shuffle`` is False); rank r takes the r-th contiguous share of that order
    and each DataLoader worker a contiguous share of its rank's, so every row is
    read exactly once per epoch over all ranks and workers. A shuffle buffer of
    ``buffer_size`` rows (seeded by seed, epoch, rank and worker) mixes
    neighbouring row groups; it holds row references, decoding happens on the way out.

    Args:
        source, split, transforms, decode, images, object_filter, image_mode,
        downscale, max_open_files: as :class:`FrameDataset`.
        shuffle: shuffle at all.
        seed: base seed.
        buffer_size: shuffle buffer (0 or 1: no buffer).
        rank, world_size: DDP position; default: ``torch.distributed`` when
            initialised, else (0, 1).
        drop_uneven: drop the last ``num_rows % world_size`` rows of each epoch's
            order so every rank yields the same count (what DDP needs to not hang).
    """

    def __init__(
        self,
        source: Source,
        split: str | None = None,
        *,
        transforms: Callable | None = None,
        decode: bool = True,
        images: bool = True,
        object_filter: ObjectFilter | None = None,
        image_mode: str = "RGB",
        downscale: int = 1,
        shuffle: bool = True,
        seed: int = 0,
        buffer_size: int = 256,
        rank: int | None = None,
        world_size: int | None = None,
        drop_uneven: bool = False,
        max_open_files: int = 8,
    ):
        super().__init__(
            source, split, transforms=transforms, decode=decode, images=images,
            object_filter=object_filter, image_mode=image_mode, max_open_files=max_open_files,
            downscale=downscale,
        )  # fmt: skip
        if buffer_size < 0:
            raise ValueError(f"buffer_size must be >= 0, got {buffer_size}")
        if (rank is None) != (world_size is None):
            raise ValueError("give both rank and world_size, or neither")
        self.shuffle = shuffle
        self.seed = int(seed)
        self.buffer_size = int(buffer_size)
        self._rank, self._world_size = rank, world_size
        self.drop_uneven = drop_uneven
        # shared memory, so set_epoch in the main process reaches persistent workers
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()

    def set_epoch(self, epoch: int) -> None:
        self._epoch.fill_(int(epoch))

    @property
    def epoch(self) -> int:
        return int(self._epoch.item())

    def _rank_range(self) -> tuple[int, int]:
        rank, world = _rank_world(self._rank, self._world_size)
        n = self.index.num_rows
        if self.drop_uneven:
            n -= n % world
        return _share(n, rank, world)

    def __len__(self) -> int:
        lo, hi = self._rank_range()
        return hi - lo

    def plan(self, worker: int = 0, num_workers: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """``(global row group, rows in it)`` this rank's ``worker`` reads this epoch, in order."""
        lo, hi = self._rank_range()
        a, b = _share(hi - lo, worker, num_workers)
        return _rows_in_range(self.index, self.seed, self.epoch, self.shuffle, lo + a, lo + b)

    def __iter__(self) -> Iterator[tuple[Any, dict]]:
        info = get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        rank, _ = _rank_world(self._rank, self._world_size)
        refs = self._refs(self.plan(worker, num_workers))
        if self.shuffle and self.buffer_size > 1:
            rng = np.random.default_rng([self.seed, self.epoch, rank, worker, 0x5EED])
            refs = _buffer_shuffle(refs, self.buffer_size, rng)
        for block, r in refs:
            yield self._sample(block, r)

    def _refs(self, plan: Iterator[tuple[int, np.ndarray]]) -> Iterator[tuple[FrameBlock, int]]:
        for g, rows in plan:
            block = self._read_block(g)
            for r in rows.tolist():
                yield block, r


def _buffer_shuffle(items: Iterator, size: int, rng: np.random.Generator) -> Iterator:
    buf: list = []
    for item in items:
        if len(buf) < size:
            buf.append(item)
            continue
        j = int(rng.integers(size))
        yield buf[j]
        buf[j] = item
    rng.shuffle(buf)
    yield from buf


def _rank_world(rank: int | None, world_size: int | None) -> tuple[int, int]:
    if rank is None:
        dist = torch.distributed
        if dist.is_available() and dist.is_initialized():
            rank, world_size = dist.get_rank(), dist.get_world_size()
        else:
            rank, world_size = 0, 1
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"rank {rank} / world_size {world_size}: expected 0 <= rank < world_size")
    return int(rank), int(world_size)


def _share(n: int, part: int, parts: int) -> tuple[int, int]:
    """Contiguous share ``part`` of ``range(n)`` cut in ``parts`` (sizes differ by at most one)."""
    return n * part // parts, n * (part + 1) // parts


def _rows_in_range(
    index: ShardIndex, seed: int, epoch: int, shuffle: bool, lo: int, hi: int
) -> Iterator[tuple[int, np.ndarray]]:
    """Positions ``[lo, hi)`` of an epoch's global row order, grouped by row group.

    The order is the row groups (shuffled by ``(seed, epoch)``), each contributing
    its rows (shuffled by ``(seed, epoch, group)``). Every caller computes the same
    order, so disjoint position ranges read disjoint rows.
    """
    g_count = index.num_row_groups
    order = np.random.default_rng([seed, epoch]).permutation(g_count) if shuffle else np.arange(g_count)
    ends = np.cumsum(index.rg_rows[order])
    starts = ends - index.rg_rows[order]
    first = int(np.searchsorted(ends, lo, side="right"))
    for k in range(first, g_count):
        s = int(starts[k])
        if s >= hi:
            break
        g = int(order[k])
        n = int(index.rg_rows[g])
        rows = np.random.default_rng([seed, epoch, g]).permutation(n) if shuffle else np.arange(n)
        rows = rows[max(lo - s, 0) : min(hi - s, n)]
        if len(rows):
            yield g, rows
