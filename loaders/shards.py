"""Finding shards, indexing them from their footers, and reading row groups.

The index is built from the Parquet footers only (no data page is read):
``(shard, row group, row)`` for every row. File handles are opened lazily, in
the process that reads (a DataLoader worker after fork opens its own), and
kept in a small LRU.
"""

from __future__ import annotations

import os
import re
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

SHARD_NAME = re.compile(r"^(?P<split>.+)-(?P<i>\d{5})-of-(?P<n>\d{5})\.parquet$")


class ShardError(RuntimeError):
    """A shard could not be read; the message names the file and the row group or row."""


def find_shards(root: str | os.PathLike, split: str, subdir: str = "data") -> list[Path]:
    """The shards of one split: ``root/{subdir}/{split}-{i:05d}-of-{n:05d}.parquet``, in order.

    Raises:
        FileNotFoundError: no shard of that split, or some of the ``n`` shards are missing.
    """
    folder = Path(root) / subdir
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder (expected the dataset's {subdir}/ with Parquet shards)")
    found: dict[int, Path] = {}
    totals = set()
    for p in folder.iterdir():
        m = SHARD_NAME.match(p.name)
        if m and m["split"] == split:
            found[int(m["i"])] = p
            totals.add(int(m["n"]))
    if not found:
        splits = sorted({m["split"] for p in folder.iterdir() if (m := SHARD_NAME.match(p.name))})
        raise FileNotFoundError(f"{folder}: no shard of split {split!r} (splits present: {splits or 'none'})")
    if len(totals) != 1:
        raise FileNotFoundError(f"{folder}: shards of split {split!r} disagree on their count: {sorted(totals)}")
    (n,) = totals
    missing = sorted(set(range(n)) - set(found))
    if missing:
        raise FileNotFoundError(f"{folder}: split {split!r} is missing shards {missing[:10]} of {n}")
    return [found[i] for i in range(n)]


def resolve_shards(source: str | os.PathLike | Sequence[str | os.PathLike], split: str | None, subdir: str = "data") -> list[Path]:
    """Shard paths from a dataset folder and split, a single file, or a list of files."""
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if p.is_dir():
            if split is None:
                raise ValueError(f"{p}: a dataset folder needs a split (e.g. split='train')")
            return find_shards(p, split, subdir)
        paths = [p]
    else:
        paths = [Path(s) for s in source]
    if not paths:
        raise ValueError("no shard paths given")
    for p in paths:
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such shard")
    return paths


@dataclass(frozen=True)
class ShardIndex:
    """Row index of a list of shards, from their footers.

    Attributes:
        paths: the shards.
        rg_shard: ``(g,)`` int64 shard of every row group (all row groups, in file order).
        rg_index: ``(g,)`` int64 index of the row group within its shard.
        rg_rows: ``(g,)`` int64 rows in every row group.
        rg_start: ``(g + 1,)`` int64 global row of the first row of every row group; last = total.
        schema: Arrow schema of the first shard (every shard is checked for the required columns).
    """

    paths: tuple[Path, ...]
    rg_shard: np.ndarray
    rg_index: np.ndarray
    rg_rows: np.ndarray
    rg_start: np.ndarray
    schema: pa.Schema

    @classmethod
    def from_footers(cls, paths: Sequence[Path], required: Sequence[str] = ()) -> "ShardIndex":
        """Read every footer; checks that every shard has the ``required`` columns."""
        shard, index, rows = [], [], []
        schema = None
        for s, p in enumerate(paths):
            try:
                meta = pq.read_metadata(p)
                file_schema = meta.schema.to_arrow_schema()
            except (OSError, pa.ArrowException) as e:
                raise ShardError(f"{p}: cannot read the Parquet footer ({e})") from e
            missing = [c for c in required if c not in file_schema.names]
            if missing:
                raise ShardError(f"{p}: missing columns {missing} (has {file_schema.names})")
            if schema is None:
                schema = file_schema
            for g in range(meta.num_row_groups):
                shard.append(s)
                index.append(g)
                rows.append(meta.row_group(g).num_rows)
        rg_rows = np.asarray(rows, dtype=np.int64)
        return cls(
            paths=tuple(Path(p) for p in paths),
            rg_shard=np.asarray(shard, dtype=np.int64),
            rg_index=np.asarray(index, dtype=np.int64),
            rg_rows=rg_rows,
            rg_start=np.concatenate([[0], np.cumsum(rg_rows)]).astype(np.int64),
            schema=schema,
        )

    @property
    def num_rows(self) -> int:
        return int(self.rg_start[-1])

    @property
    def num_row_groups(self) -> int:
        return len(self.rg_rows)

    def locate(self, row: int) -> tuple[int, int]:
        """Global row -> ``(global row group, row within it)``."""
        if not 0 <= row < self.num_rows:
            raise IndexError(f"row {row} out of range for {self.num_rows} rows")
        g = int(np.searchsorted(self.rg_start, row, side="right") - 1)
        return g, row - int(self.rg_start[g])

    def describe(self, g: int) -> str:
        """``'path: row group k'`` of a global row group."""
        return f"{self.paths[self.rg_shard[g]]}: row group {self.rg_index[g]}"


class ShardReader:
    """Reads row groups through an LRU of open files, reopened after a fork.

    Args:
        index: the shards.
        max_open_files: files kept open per process.
    """

    def __init__(self, index: ShardIndex, max_open_files: int = 8):
        if max_open_files < 1:
            raise ValueError(f"max_open_files must be >= 1, got {max_open_files}")
        self.index = index
        self.max_open_files = max_open_files
        self._files: OrderedDict[int, pq.ParquetFile] = OrderedDict()
        self._pid = os.getpid()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_files"] = OrderedDict()
        return state

    def _file(self, shard: int) -> pq.ParquetFile:
        if self._pid != os.getpid():
            # inherited through fork: the parent's handles share file offsets, never reuse them
            self._files = OrderedDict()
            self._pid = os.getpid()
        f = self._files.get(shard)
        if f is not None:
            self._files.move_to_end(shard)
            return f
        path = self.index.paths[shard]
        try:
            f = pq.ParquetFile(path)
        except (OSError, pa.ArrowException) as e:
            raise ShardError(f"{path}: cannot open the shard ({e})") from e
        self._files[shard] = f
        while len(self._files) > self.max_open_files:
            _, old = self._files.popitem(last=False)
            old.close()
        return f

    def read(self, g: int, columns: Sequence[str] | None) -> pa.Table:
        """Global row group ``g`` with only ``columns`` (all when None)."""
        f = self._file(int(self.index.rg_shard[g]))
        try:
            table = f.read_row_group(int(self.index.rg_index[g]), columns=list(columns) if columns is not None else None, use_threads=False)
        except (OSError, pa.ArrowException) as e:
            raise ShardError(f"{self.index.describe(g)}: cannot read ({e})") from e
        if table.num_rows != self.index.rg_rows[g]:
            raise ShardError(f"{self.index.describe(g)}: read {table.num_rows} rows, the footer says {self.index.rg_rows[g]}")
        return table

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()
