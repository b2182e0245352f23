"""Drone-view datasets over the ``tracks`` config: oriented boxes in plate pixels.

The tracks table (:mod:`truebox.schemas.tracks`, ``DIR/tracks/{split}-*.parquet``
or an extraction's ``tracks.parquet``) has one row per track per drone frame with
the box corners ``corners_px`` (FL FR RR RL, plate pixels). Images come from a
callable ``image_source(capture_id, frame) -> (C, H, W) uint8`` (e.g. frames of
the stabilised drone video decoded by the caller, or :class:`PlateImages`), so
this module decodes no video itself.

:class:`DroneViewDataset` gives one sample per drone frame, for aerial
oriented-box detectors; :class:`DroneChipDataset` one sample per box: a chip cut
around the vehicle, optionally turned so the vehicle faces +u, for classifiers and
pose regressors.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import Dataset
from torchvision import tv_tensors
from torchvision.transforms.v2 import functional as TF

from truebox.loaders.arrow import to_numpy
from truebox.loaders.frames import BOXES, LABELS, QUAD_POINTS, QUADS, TRACK_IDS
from truebox.loaders.shards import ShardError, find_shards
from truebox.schemas import coco as C
from truebox.schemas import frames as F
from truebox.schemas import tracks as T

ImageSource = Callable[[str, int], torch.Tensor]


class PlateImages:
    """``image_source`` that returns each capture's background plate (the same image for every frame).

    Args:
        plates: capture id -> image file (PNG or JPEG), decoded on first use.
    """

    def __init__(self, plates: Mapping[str, str | os.PathLike]):
        self.plates = {k: Path(v) for k, v in plates.items()}
        self._cache: dict[str, torch.Tensor] = {}

    def __call__(self, capture_id: str, frame: int) -> torch.Tensor:
        img = self._cache.get(capture_id)
        if img is None:
            from torchvision.io import ImageReadMode, decode_image

            try:
                path = self.plates[capture_id]
            except KeyError:
                raise KeyError(f"no plate for capture {capture_id!r} (have {sorted(self.plates)})") from None
            img = decode_image(str(path), mode=ImageReadMode.RGB)
            self._cache[capture_id] = img
        return img


def _read_tracks(source: str | os.PathLike | Sequence[str | os.PathLike], split: str | None) -> pa.Table:
    if isinstance(source, (str, os.PathLike)) and Path(source).is_dir():
        if split is None:
            raise ValueError(f"{source}: a dataset folder needs a split (e.g. split='train')")
        paths = find_shards(source, split, subdir="tracks")
    else:
        paths = [Path(source)] if isinstance(source, (str, os.PathLike)) else [Path(p) for p in source]
    tables = []
    for p in paths:
        try:
            t = pq.ParquetFile(p).read()
        except (OSError, pa.ArrowException) as e:
            raise ShardError(f"{p}: cannot read the tracks table ({e})") from e
        missing = [c for c in (T.FRAME, T.TRACK_ID, T.CLASS, T.CORNERS_PX) if c not in t.column_names]
        if missing:
            raise ShardError(f"{p}: missing tracks columns {missing}")
        if F.CAPTURE_ID not in t.column_names:
            t = t.append_column(F.CAPTURE_ID, pa.repeat(pa.scalar("", pa.string()), t.num_rows))
        tables.append(t)
    return pa.concat_tables(tables, promote_options="default") if len(tables) > 1 else tables[0]


class _Tracks:
    """The tracks rows as numpy, with boxes known (rows without corners dropped), sorted by (capture, frame, track)."""

    def __init__(self, table: pa.Table, classes: Sequence[str] | None):
        cols = {}
        for name in table.column_names:
            arr = table.column(name).combine_chunks()
            if name == T.CORNERS_PX:
                cols[name] = to_numpy(arr, (8,)).astype(np.float32).reshape(-1, 4, 2)
            elif pa.types.is_string(arr.type) or pa.types.is_floating(arr.type) or pa.types.is_integer(arr.type) or pa.types.is_boolean(arr.type):
                cols[name] = to_numpy(arr)
        keep = np.isfinite(cols[T.CORNERS_PX]).all(axis=(1, 2))
        labels = np.array([C.category_id(str(c)) for c in cols[T.CLASS]], dtype=np.int64) if len(keep) else np.zeros(0, np.int64)
        if classes is not None:
            keep &= np.isin(labels, [C.category_id(c) for c in classes])
        order = np.lexsort((cols[T.TRACK_ID][keep], cols[T.FRAME][keep], cols[F.CAPTURE_ID][keep].astype(str)))
        self.cols = {k: v[keep][order] for k, v in cols.items()}
        self.labels = labels[keep][order]
        cap, frame = self.cols[F.CAPTURE_ID].astype(str), self.cols[T.FRAME]
        new = np.ones(len(frame), dtype=bool)
        new[1:] = (cap[1:] != cap[:-1]) | (frame[1:] != frame[:-1])
        self.starts = np.concatenate([np.flatnonzero(new), [len(frame)]]).astype(np.int64)

    def __len__(self) -> int:
        return len(self.labels)

    def fields(self, rows: slice | np.ndarray) -> dict[str, torch.Tensor]:
        """Per-box labels of ``rows``: ids, classes and every numeric tracks column under its name."""
        out = {LABELS: torch.from_numpy(self.labels[rows].copy()), TRACK_IDS: torch.from_numpy(self.cols[T.TRACK_ID][rows].astype(np.int64))}
        for name, v in self.cols.items():
            if name in (T.FRAME, T.TIME_S, T.TRACK_ID, T.CLASS, T.CORNERS_PX, F.CAPTURE_ID) or v.dtype == object:
                continue
            v = v[rows]
            out[name] = torch.from_numpy(v.astype(np.float32) if v.dtype.kind == "f" else v.copy())
        return out


def _canvas(canvas_size, capture_id: str) -> tuple[int, int]:
    if isinstance(canvas_size, Mapping):
        try:
            return tuple(int(v) for v in canvas_size[capture_id])
        except KeyError:
            raise KeyError(f"canvas_size has no entry for capture {capture_id!r}") from None
    return tuple(int(v) for v in canvas_size)


def _boxes_target(corners: np.ndarray, canvas: tuple[int, int]) -> dict:
    pts = torch.from_numpy(np.ascontiguousarray(corners, dtype=np.float32))
    hull = torch.cat([pts.min(dim=1).values, pts.max(dim=1).values], dim=1) if len(pts) else torch.zeros(0, 4)
    return {
        BOXES: tv_tensors.BoundingBoxes(hull, format="XYXY", canvas_size=canvas),
        QUADS: tv_tensors.BoundingBoxes(pts.reshape(-1, 8), format="XYXYXYXY", canvas_size=canvas, clamping_mode=None),
        QUAD_POINTS: tv_tensors.KeyPoints(pts.clone(), canvas_size=canvas),
    }


class DroneViewDataset(Dataset):
    """One sample per drone frame: oriented boxes in plate pixels.

    ``target``: ``quads`` (``BoundingBoxes`` XYXYXYXY ``(n, 8)``, FL FR RR RL from
    ``corners_px``), ``quad_points`` (``KeyPoints (n, 4, 2)``), ``boxes`` (their
    axis-aligned hull, XYXY), ``labels``, ``track_ids``, every numeric tracks column
    (``length_m``, ``x_m``, ``yaw_rad``, ``speed_mps``, ``visible`` ...) as ``(n,)``
    tensors, and ``frame``, ``time_s``, ``capture_id``. Rows without corners are left out.

    Args:
        source: a dataset folder (reads ``tracks/{split}-*.parquet``), a tracks file or files.
        split: split name when ``source`` is a folder.
        image_source: ``(capture_id, frame) -> (C, H, W) uint8``; None: labels only.
        canvas_size: ``(H, W)`` of the plate, or capture id -> ``(H, W)``; needed
            without ``image_source``.
        classes: keep only these classes.
        transforms: ``transforms(image, target)``, with an image source.
    """

    def __init__(
        self,
        source: str | os.PathLike | Sequence[str | os.PathLike],
        split: str | None = None,
        *,
        image_source: ImageSource | None = None,
        canvas_size: tuple[int, int] | Mapping[str, tuple[int, int]] | None = None,
        classes: Sequence[str] | None = None,
        transforms: Callable | None = None,
    ):
        if image_source is None and canvas_size is None:
            raise ValueError("give image_source or canvas_size (the plate's (H, W)) so boxes know their canvas")
        if transforms is not None and image_source is None:
            raise ValueError("transforms need images: give image_source")
        self.tracks = _Tracks(_read_tracks(source, split), classes)
        self.image_source = image_source
        self.canvas_size = canvas_size
        self.transforms = transforms

    def __len__(self) -> int:
        return len(self.tracks.starts) - 1

    def __getitem__(self, i: int) -> tuple[Any, dict]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} drone frames")
        i %= len(self)
        tr = self.tracks
        rows = slice(int(tr.starts[i]), int(tr.starts[i + 1]))
        cap, frame = str(tr.cols[F.CAPTURE_ID][rows.start]), int(tr.cols[T.FRAME][rows.start])
        image = None
        if self.image_source is not None:
            image = tv_tensors.Image(self.image_source(cap, frame))
            canvas = tuple(image.shape[-2:])
        else:
            canvas = _canvas(self.canvas_size, cap)
        target = _boxes_target(tr.cols[T.CORNERS_PX][rows], canvas)
        target.update(tr.fields(rows))
        target[T.FRAME] = torch.tensor(frame)
        if T.TIME_S in tr.cols:
            target[T.TIME_S] = torch.tensor(float(tr.cols[T.TIME_S][rows.start]))
        target[F.CAPTURE_ID] = cap
        if self.transforms is not None:
            image, target = self.transforms(image, target)
        return image, target


class DroneChipDataset(Dataset):
    """One sample per box: a square chip of the drone image around the vehicle.

    The chip covers ``context`` times the vehicle's larger side (so every chip has
    the vehicle at the same scale) and is resized to ``chip_px``. With ``align``
    it is turned so the vehicle's front points to +u (right); the corners move with
    it. ``target``: ``quad_points (1, 4, 2)`` / ``quads`` / ``boxes`` in chip pixels,
    ``labels``, ``track_ids`` and the numeric tracks columns as ``(1,)`` tensors,
    ``frame``, ``capture_id``, and ``angle_deg``, the turn applied.

    Args:
        source, split, classes: as :class:`DroneViewDataset`.
        image_source: ``(capture_id, frame) -> (C, H, W) uint8``.
        chip_px: output side, pixels.
        context: chip side / vehicle's larger side.
        align: turn the chip to the vehicle's heading.
    """

    def __init__(
        self,
        source: str | os.PathLike | Sequence[str | os.PathLike],
        split: str | None = None,
        *,
        image_source: ImageSource,
        chip_px: int = 96,
        context: float = 1.5,
        align: bool = True,
        classes: Sequence[str] | None = None,
    ):
        if chip_px < 8 or context < 1.0:
            raise ValueError(f"chip_px must be >= 8 and context >= 1, got {chip_px}, {context}")
        self.tracks = _Tracks(_read_tracks(source, split), classes)
        self.image_source = image_source
        self.chip_px = int(chip_px)
        self.context = float(context)
        self.align = align

    def __len__(self) -> int:
        return len(self.tracks)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"box {i} out of range for {len(self)} boxes")
        i %= len(self)
        tr = self.tracks
        cap, frame = str(tr.cols[F.CAPTURE_ID][i]), int(tr.cols[T.FRAME][i])
        corners = tr.cols[T.CORNERS_PX][i].astype(np.float64)  # (4, 2) FL FR RR RL
        center = corners.mean(axis=0)
        side = self.context * max(np.linalg.norm(corners[0] - corners[3]), np.linalg.norm(corners[0] - corners[1]), 1.0)
        front, rear = (corners[0] + corners[1]) / 2, (corners[2] + corners[3]) / 2
        angle = float(np.degrees(np.arctan2(*(front - rear)[::-1]))) if self.align else 0.0
        # a window large enough to stay filled after turning, centred on the box
        win = int(np.ceil(side * np.sqrt(2))) + 2
        top, left = int(round(center[1] - win / 2)), int(round(center[0] - win / 2))
        image = tv_tensors.Image(self.image_source(cap, frame))
        pts = tv_tensors.KeyPoints(torch.from_numpy(corners[None].astype(np.float32)), canvas_size=tuple(image.shape[-2:]))
        image, pts = TF.crop(image, top, left, win, win), TF.crop(pts, top, left, win, win)
        if angle:
            # v2 turns counter-clockwise on screen by +angle: the front, at screen angle `angle`, goes to +u
            image, pts = TF.rotate(image, angle, interpolation=TF.InterpolationMode.BILINEAR), TF.rotate(pts, angle)
        crop = int(round(side))
        image, pts = TF.center_crop(image, [crop, crop]), TF.center_crop(pts, [crop, crop])
        image, pts = TF.resize(image, [self.chip_px, self.chip_px], antialias=True), TF.resize(pts, [self.chip_px, self.chip_px])
        target = _boxes_target(pts.as_subclass(torch.Tensor).numpy(), (self.chip_px, self.chip_px))
        target.update(tr.fields(slice(i, i + 1)))
        target[T.FRAME] = torch.tensor(frame)
        target[F.CAPTURE_ID] = cap
        target["angle_deg"] = torch.tensor(angle)
        return image, target
