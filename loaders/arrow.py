"""Arrow arrays -> numpy, vectorised over a whole row group.

A row group is converted once (one numpy array per field, plus list offsets)
and then sliced per row, so the per-sample cost does not grow with the number
of columns.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa


def list_offsets(arr: pa.Array) -> np.ndarray:
    """``(n + 1,)`` int64 offsets of a (possibly sliced) ``list`` array, starting at 0.

    A null list reads as an empty one.
    """
    if not (pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type)):
        raise TypeError(f"expected a list array, got {arr.type}")
    off = _primitive(arr.offsets).astype(np.int64)
    return off - off[0]


def list_values(arr: pa.Array) -> pa.Array:
    """The child values of a (possibly sliced) ``list`` array covered by its offsets."""
    off = arr.offsets
    lo, hi = off[0].as_py(), off[len(arr)].as_py()
    return arr.values.slice(lo, hi - lo)


_NUMPY_DTYPES = {
    pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
    pa.uint8(): np.uint8, pa.uint16(): np.uint16, pa.uint32(): np.uint32, pa.uint64(): np.uint64,
    pa.float16(): np.float16, pa.float32(): np.float32, pa.float64(): np.float64,
}  # fmt: skip


def _bits(buf: pa.Buffer | None, offset: int, n: int) -> np.ndarray | None:
    if buf is None:
        return None
    raw = np.frombuffer(buf, dtype=np.uint8, count=(offset + n + 7) // 8)
    return np.unpackbits(raw, bitorder="little")[offset : offset + n].astype(bool)


def valid_mask(arr: pa.Array) -> np.ndarray:
    """``(n,)`` bool: entries that are not null."""
    if arr.null_count == 0:
        return np.ones(len(arr), dtype=bool)
    return _bits(arr.buffers()[0], arr.offset, len(arr))


def _primitive(arr: pa.Array) -> np.ndarray:
    # Straight from the Arrow buffers: Array.to_numpy would import pandas (seconds, per process).
    n, off = len(arr), arr.offset
    bufs = arr.buffers()
    typ = arr.type
    if pa.types.is_boolean(typ):
        return _bits(bufs[1], off, n)
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        o = np.frombuffer(bufs[1], dtype=np.int64 if pa.types.is_large_string(typ) else np.int32, count=off + n + 1)[off:]
        data = bytes(bufs[2]) if bufs[2] is not None else b""
        return np.asarray([data[o[i] : o[i + 1]].decode() for i in range(n)], dtype=object)
    if pa.types.is_dictionary(typ):
        return _primitive(arr.dictionary)[_primitive(arr.indices).astype(np.int64)]
    try:
        dtype = _NUMPY_DTYPES[typ]
    except KeyError:
        raise TypeError(f"cannot convert Arrow type {typ} to numpy") from None
    if n == 0:
        return np.zeros(0, dtype=dtype)
    return np.frombuffer(bufs[1], dtype=dtype, count=off + n)[off:]


def to_numpy(arr: pa.Array, shape: tuple[int, ...] = ()) -> np.ndarray:
    """A primitive or nested fixed-size-list array as an ``(n, *shape)`` numpy array.

    Nulls become NaN in floating arrays (the whole entry for a null list);
    integer or boolean arrays with nulls are returned as float64 with NaN.
    Strings are returned as an object array of ``str`` (null -> None).
    The result may be a read-only view of the Arrow buffers.

    Args:
        arr: ``n`` entries; a nested fixed-size list of depth ``len(shape)``
            or a variable list whose entries all have ``prod(shape)`` values.
        shape: per-entry shape.
    """
    n = len(arr)
    null_rows = ~valid_mask(arr) if arr.null_count else None
    if not shape:
        out = _primitive(arr)
        if null_rows is None:
            return out
        if out.dtype == object:
            out = out.copy()
            out[null_rows] = None
            return out
        out = out.astype(np.float64 if out.dtype.kind != "f" else out.dtype)
        out[null_rows] = np.nan
        return out
    size = int(np.prod(shape))
    if pa.types.is_fixed_size_list(arr.type):
        k = arr.type.list_size
        child = arr.values.slice(arr.offset * k, n * k)
        inner = to_numpy(child, shape[1:]) if len(shape) > 1 else to_numpy(child)
        out = inner.reshape((n, *shape))
    elif pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type):
        counts = np.diff(list_offsets(arr))
        valid = ~null_rows if null_rows is not None else np.ones(n, dtype=bool)
        if np.any(counts[valid] != size):
            bad = int(np.flatnonzero(valid & (counts != size))[0])
            raise ValueError(f"variable list entry {bad} has {counts[bad]} values, expected {size} (shape {shape})")
        inner = to_numpy(list_values(arr))
        if null_rows is None:
            return inner.reshape((n, *shape))
        out = np.full((n, size), np.nan)
        out[valid] = inner.reshape(-1, size)
        return out.reshape((n, *shape))
    else:
        raise TypeError(f"expected a list array for shape {shape}, got {arr.type}")
    if null_rows is not None:
        out = out.astype(np.float64 if out.dtype.kind != "f" else out.dtype)
        out[null_rows] = np.nan
    return out


def ragged_to_numpy(arr: pa.Array) -> tuple[np.ndarray, np.ndarray]:
    """A variable list of numbers as ``(values (m,), offsets (n + 1,))``."""
    return to_numpy(list_values(arr)), list_offsets(arr)


def binary_buffers(arr: pa.Array) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A binary array as ``(data uint8 (total,), offsets int64 (n + 1,), valid bool (n,))``.

    ``data`` is a writable view of the Arrow buffer when Arrow allocated it (what a
    row-group read gives: no copy of the encoded images), else a writable copy, so
    tensors made from its slices raise no read-only warning. It shares the block's
    memory: hand slices to readers (the decoder), clone what leaves the block.
    """
    if pa.types.is_large_binary(arr.type):
        off_dtype = np.int64
    elif pa.types.is_binary(arr.type):
        off_dtype = np.int32
    else:
        raise TypeError(f"expected a binary array, got {arr.type}")
    n = len(arr)
    bufs = arr.buffers()
    off = np.frombuffer(bufs[1], dtype=off_dtype, count=arr.offset + n + 1)[arr.offset :].astype(np.int64)
    lo, hi = int(off[0]), int(off[-1])
    if hi <= lo:
        return np.zeros(0, np.uint8), off - lo, valid_mask(arr)
    data = np.frombuffer(bufs[2], dtype=np.uint8, count=hi)[lo:hi]
    if not data.flags.writeable:
        data = data.copy()
    return data, off - lo, valid_mask(arr)
