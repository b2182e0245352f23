"""Rows of the frames table as ``(image, target)`` samples.

A row group is converted once into a :class:`FrameBlock` (numpy arrays for
every column, object fields flattened over all the frames of the group), then
each sample is a few slices of it. Targets use torchvision ``tv_tensors`` so
``torchvision.transforms.v2`` moves them with the image:

``boxes``
    ``BoundingBoxes`` XYXY ``(n, 4)`` float32, the visible part of each vehicle.
``quads``
    ``BoundingBoxes`` XYXYXYXY ``(n, 8)`` float32, the ground footprint FL FR RR RL
    (not clamped: corners may lie outside the image). ``v2`` treats this format as
    a rotated *rectangle*: its crops, pads, resizes and affine maps square a projected
    footprint off (only its flip keeps the shape), so end a pipeline with
    :class:`~truebox.loaders.transforms.QuadsFromPoints`, which restores it from
``quad_points``
    ``KeyPoints`` ``(n, 4, 2)`` float32, the same footprint corners, moved exactly by
    every transform.
``cuboids``
    ``KeyPoints`` ``(n, 8, 2)`` float32, bottom FL FR RR RL then top.
``labels`` / ``track_ids``
    int64 ``(n,)``: category ids of :mod:`truebox.schemas.coco`, drone track ids.
per-object columns
    every other numeric field of ``objects`` under its schema name
    (``truncation``, ``visible_fraction``, ``occlusion_level`` (int64),
    ``center_cam_m (n, 3)``, ``size_lwh_m (n, 3)``, ``yaw_cam_rad``, ``distance_m``
    and the kinematic labels ``x_m ... a_lat_mps2``), float32 unless integer.
per-frame
    ``frame``, ``time_s`` (and ``drone_time_s``) as 0-d tensors, ``capture_id`` (str),
    ``camera_K (3, 3)``, ``camera_R (3, 3)``, ``camera_t (3,)``, ``camera_distortion (k,)``
    (float64) and ``camera_fisheye`` (bool) when the shard has a camera. The camera is
    not changed by image transforms.

Reduced-resolution decode (``downscale`` s in 1, 2, 4, 8) decodes the JPEG with
libjpeg's scaled IDCT (each 8 x 8 block straight to 8/s x 8/s pixels, through
Pillow's ``draft``) into a ``ceil(H / s) x ceil(W / s)`` image whose pixel ``j``
covers the stored pixels ``[s j, s j + s)``. Every pixel label is divided by s
exactly (boxes, quads, quad points, cuboids: what ``v2.Resize`` does to the same
output size when s divides the frame size), the canvases are the decoded size, and
``camera_K`` is rescaled to the decoded pixels (``diag(1/s, 1/s, 1) @ K``), so the
labels are still the projections through the target's camera. Object filters
(``min_box_px``) are applied in the stored pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch
from torchvision import tv_tensors
from torchvision.io import decode_jpeg

from truebox.loaders.arrow import binary_buffers, list_offsets, list_values, ragged_to_numpy, to_numpy
from truebox.schemas import coco as C
from truebox.schemas import frames as F

# object fields that become tv_tensors or ids rather than plain per-object tensors
_SPECIAL = (F.OBJ_CLASS, F.OBJ_TRACK_ID, F.OBJ_BBOX_XYXY, F.OBJ_QUAD_PX, F.OBJ_CUBOID_PX)

BOXES = "boxes"
QUADS = "quads"
QUAD_POINTS = "quad_points"
CUBOIDS = "cuboids"
LABELS = "labels"
TRACK_IDS = "track_ids"

DOWNSCALES = (1, 2, 4, 8)  # the scales of libjpeg's scaled IDCT


@dataclass(frozen=True)
class ObjectFilter:
    """Which objects a sample keeps; applied to every per-object field at once.

    Attributes:
        classes: class names to keep (None: all).
        min_visible_fraction: keep objects with ``visible_fraction >=`` this (NaN fails).
        max_occlusion_level: keep objects with ``occlusion_level <=`` this; level 3 is
            "unknown", so 2 drops unknowns.
        min_box_px: keep objects whose ``bbox_xyxy`` is at least this wide and high, pixels.
        max_truncation: keep objects with ``truncation <=`` this (NaN fails).
    """

    classes: tuple[str, ...] | None = None
    min_visible_fraction: float | None = None
    max_occlusion_level: int | None = None
    min_box_px: float | None = None
    max_truncation: float | None = None

    def __post_init__(self) -> None:
        if self.classes is not None:
            classes = (self.classes,) if isinstance(self.classes, str) else tuple(self.classes)
            for c in classes:
                C.category_id(c)
            object.__setattr__(self, "classes", classes)

    @property
    def is_identity(self) -> bool:
        return all(
            v is None
            for v in (self.classes, self.min_visible_fraction, self.max_occlusion_level, self.min_box_px, self.max_truncation)
        )

    def mask(self, objects: dict[str, np.ndarray], labels: np.ndarray) -> np.ndarray:
        """``(m,)`` bool: objects to keep, from the flattened object arrays of a block."""
        keep = np.ones(len(labels), dtype=bool)
        if self.classes is not None:
            keep &= np.isin(labels, [C.CATEGORY_IDS[c] for c in self.classes])
        if self.min_visible_fraction is not None:
            keep &= _column(objects, F.OBJ_VISIBLE_FRACTION) >= self.min_visible_fraction
        if self.max_occlusion_level is not None:
            keep &= _column(objects, F.OBJ_OCCLUSION_LEVEL) <= self.max_occlusion_level
        if self.max_truncation is not None:
            keep &= _column(objects, F.OBJ_TRUNCATION) <= self.max_truncation
        if self.min_box_px is not None:
            b = _column(objects, F.OBJ_BBOX_XYXY)
            keep &= np.minimum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) >= self.min_box_px
        return keep


def _column(objects: dict[str, np.ndarray], name: str) -> np.ndarray:
    try:
        return objects[name]
    except KeyError:
        raise KeyError(f"object filter needs the objects field {name!r}, which these shards lack") from None


def _object_struct_fields(arr: pa.Array) -> list[tuple[str, pa.Array]]:
    typ = arr.type
    return [(typ.field(i).name, child) for i, child in enumerate(arr.flatten())]


@dataclass(frozen=True)
class FrameBlock:
    """One row group of the frames table, decoded to numpy.

    Attributes:
        source: ``'path: row group k'`` for messages.
        num_rows: rows in the block.
        columns: per-frame arrays by column name (``frame``, ``time_s``, ``width``...),
            ``(num_rows, ...)``.
        camera: camera arrays ``K (num_rows, 3, 3)``, ``R``, ``t (num_rows, 3)``,
            ``distortion`` values with ``distortion_offsets``, ``fisheye``; empty when absent.
        obj_offsets: ``(num_rows + 1,)`` objects of row ``r`` are ``[off[r], off[r + 1])``.
        objects: per-object arrays by field name, ``(m, *shape)``, filter applied.
        labels: ``(m,)`` int64 category ids.
        jpeg: ``(data uint8, offsets (num_rows + 1,), valid (num_rows,))`` or None.
        image_paths: ``(num_rows,)`` file names or None.
        image_dir: folder where ``image_paths`` are looked up when bytes are null.
    """

    source: str
    num_rows: int
    columns: dict[str, np.ndarray]
    camera: dict[str, np.ndarray]
    obj_offsets: np.ndarray
    objects: dict[str, np.ndarray]
    labels: np.ndarray
    jpeg: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    image_paths: np.ndarray | None = None
    image_dir: Path | None = None
    frame_columns: dict[str, np.ndarray] | None = None
    # per downscale: every row's target tensors (views of block-wide copies) and which rows were handed out
    _row_tensors: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_table(
        cls,
        table: pa.Table,
        source: str,
        object_filter: ObjectFilter | None = None,
        image_dir: Path | None = None,
    ) -> "FrameBlock":
        """Decode a row group read with any projection of the frames columns."""
        try:
            return cls._from_table(table, source, object_filter, image_dir)
        except (ValueError, TypeError, KeyError, pa.ArrowException) as e:
            raise ValueError(f"{source}: {e}") from e

    @classmethod
    def _from_table(cls, table, source, object_filter, image_dir) -> "FrameBlock":
        n = table.num_rows
        names = table.column_names
        columns: dict[str, np.ndarray] = {}
        for name in (F.FRAME, F.TIME_S, F.DRONE_TIME_S, F.CAPTURE_ID, F.WIDTH, F.HEIGHT):
            if name in names:
                columns[name] = to_numpy(table.column(name).combine_chunks())
        for name in (F.WIDTH, F.HEIGHT):
            if name in columns and (np.isnan(columns[name].astype(np.float64)).any() or (columns[name] <= 0).any()):
                raise ValueError(f"column {name!r}: expected positive image sizes")

        camera: dict[str, np.ndarray] = {}
        if F.CAMERA in names:
            cam = table.column(F.CAMERA).combine_chunks()
            parts = dict(_object_struct_fields(cam))
            camera["K"] = to_numpy(parts[F.CAMERA_K], (9,)).reshape(n, 3, 3)
            camera["R"] = to_numpy(parts[F.CAMERA_R], (9,)).reshape(n, 3, 3)
            camera["t"] = to_numpy(parts[F.CAMERA_T], (3,))
            camera["distortion"], camera["distortion_offsets"] = ragged_to_numpy(parts[F.CAMERA_DISTORTION])
            if F.CAMERA_FISHEYE in parts:
                camera["fisheye"] = to_numpy(parts[F.CAMERA_FISHEYE])

        objs = table.column(F.OBJECTS).combine_chunks()
        offsets = list_offsets(objs)
        values = list_values(objs)
        objects: dict[str, np.ndarray] = {}
        labels = np.zeros(len(values), dtype=np.int64)
        for name, child in _object_struct_fields(values):
            shape = F.OBJECT_COLUMNS[name][0] if name in F.OBJECT_COLUMNS else ()
            if name == F.OBJ_CLASS:
                classes = to_numpy(child)
                uniq, inverse = np.unique(classes.astype(str), return_inverse=True)
                try:
                    ids = np.array([C.category_id(c) for c in uniq], dtype=np.int64)
                except ValueError as e:
                    raise ValueError(f"objects.{name}: {e}") from None
                labels = ids[inverse].reshape(-1) if len(uniq) else labels
                continue
            if pa.types.is_string(child.type):
                continue
            arr = to_numpy(child, shape)
            if name == F.OBJ_TRACK_ID or pa.types.is_integer(child.type):
                if arr.dtype.kind == "f":
                    if np.isnan(arr).any() and name == F.OBJ_TRACK_ID:
                        raise ValueError(f"objects.{name}: null track ids")
                    arr = np.where(np.isnan(arr), -1, arr)
                arr = arr.astype(np.int64)
            elif arr.dtype.kind == "f":
                arr = arr.astype(np.float32, copy=False)
            elif arr.dtype.kind == "b":
                arr = arr.astype(bool)
            objects[name] = arr
        for name in (F.OBJ_TRACK_ID, F.OBJ_BBOX_XYXY):
            if name not in objects:
                raise ValueError(f"objects: missing field {name!r}")

        if object_filter is not None and not object_filter.is_identity:
            keep = object_filter.mask(objects, labels)
            if not keep.all():
                kept_before = np.concatenate([[0], np.cumsum(keep, dtype=np.int64)])
                offsets = kept_before[offsets]
                objects = {k: v[keep] for k, v in objects.items()}
                labels = labels[keep]

        jpeg = image_paths = None
        if F.IMAGE in names:
            img = dict(_object_struct_fields(table.column(F.IMAGE).combine_chunks()))
            if F.IMAGE_BYTES in img:
                jpeg = binary_buffers(img[F.IMAGE_BYTES])
            if F.IMAGE_PATH in img:
                image_paths = to_numpy(img[F.IMAGE_PATH])
        return cls(
            source=source, num_rows=n, columns=columns, camera=camera, obj_offsets=offsets,
            objects=objects, labels=labels, jpeg=jpeg, image_paths=image_paths, image_dir=image_dir,
            frame_columns=_frame_columns(columns, camera),
        )  # fmt: skip

    # -- per row ------------------------------------------------------------------

    def canvas_size(self, r: int, downscale: int = 1) -> tuple[int, int]:
        """``(height, width)`` of row ``r``'s frame, decoded at ``1 / downscale`` (sizes rounded up)."""
        try:
            h, w = int(self.columns[F.HEIGHT][r]), int(self.columns[F.WIDTH][r])
        except KeyError:
            raise ValueError(f"{self.source}: the shard has no {F.WIDTH}/{F.HEIGHT} columns") from None
        return -(-h // downscale), -(-w // downscale)

    def encoded(self, r: int) -> torch.Tensor:
        """JPEG of row ``r`` as a ``(bytes,)`` uint8 tensor (from the file named by ``image.path`` if bytes are null).

        Embedded bytes are a view of the block's memory: clone them to keep or change them.
        """
        if self.jpeg is not None:
            data, off, valid = self.jpeg
            if valid[r] and off[r + 1] > off[r]:
                return torch.from_numpy(data[off[r] : off[r + 1]])
        name = self.image_paths[r] if self.image_paths is not None else None
        if not name:
            raise ValueError(f"{self.source}, row {r}: the frame has neither image bytes nor an image path")
        path = Path(name)
        if not path.is_absolute() and self.image_dir is not None:
            path = self.image_dir / path
        try:
            return torch.from_numpy(np.fromfile(path, dtype=np.uint8))
        except OSError as e:
            raise ValueError(f"{self.source}, row {r}: cannot read image file {path} ({e})") from e

    def image(self, r: int, mode: str = "RGB", downscale: int = 1) -> tv_tensors.Image:
        """Row ``r``'s frame as a ``(3, H, W)`` uint8 image (``(3, ceil(H / s), ceil(W / s))`` with ``downscale`` s).

        Full resolution is decoded by ``torchvision.io.decode_jpeg`` (libjpeg-turbo),
        a reduced one by libjpeg's scaled IDCT (:func:`decode_jpeg_scaled`).
        """
        data = self.encoded(r)
        try:
            if downscale == 1:
                img = decode_jpeg(data, mode=torchvision_mode(mode))
            else:
                img = decode_jpeg_scaled(data, downscale, mode)
        except (RuntimeError, ValueError, OSError) as e:
            raise ValueError(f"{self.source}, row {r} (frame {self.frame_id(r)}): cannot decode the JPEG ({e})") from e
        if F.WIDTH in self.columns and img.shape[-2:] != self.canvas_size(r, downscale):
            raise ValueError(
                f"{self.source}, row {r} (frame {self.frame_id(r)}): the JPEG decodes to {tuple(img.shape[-2:])} (H, W)"
                f"{f' at 1/{downscale}' if downscale != 1 else ''}, the row says {self.canvas_size(r, downscale)}"
            )
        return tv_tensors.Image(img)

    def frame_id(self, r: int) -> int | str:
        f = self.columns.get(F.FRAME)
        return int(f[r]) if f is not None else "?"

    def target(self, r: int, downscale: int = 1) -> dict:
        """Row ``r``'s labels (see the module docstring for keys, shapes and dtypes).

        ``downscale`` s: pixel labels, canvases and ``camera_K`` for the frame decoded at 1/s.
        The first time a row is asked for, its tensors are views of block-wide copies made
        once for all rows (one copy per field per row group, not per sample; rows do not
        overlap); a row asked for again is built anew, so no two targets hold the same elements.
        """
        built = self._row_tensors.get(downscale)
        if built is None:
            built = self._row_tensors[downscale] = (self._tensors(downscale, 0, self.num_rows), np.zeros(self.num_rows, bool))
        tensors, served = built
        k = r
        if served[r]:
            # the first copy went out (and may have been edited): build this one from the block's arrays
            tensors, k = self._tensors(downscale, r, r + 1), 0
        served[r] = True
        canvas = self.canvas_size(r, downscale)
        out: dict = {}
        for key, kind, rows in tensors:
            v = rows[k]
            if kind == "xyxy":
                out[key] = tv_tensors.BoundingBoxes(v, format="XYXY", canvas_size=canvas)
            elif kind == "quads":
                out[key] = tv_tensors.BoundingBoxes(v, format="XYXYXYXY", canvas_size=canvas, clamping_mode=None)
            elif kind == "points":
                out[key] = tv_tensors.KeyPoints(v, canvas_size=canvas)
            else:
                out[key] = v
        return out

    def _tensors(self, downscale: int, a: int, b: int) -> list[tuple[str, str, Sequence]]:
        """``[(key, kind, per-row values)]`` of rows ``[a, b)`` in target key order: views of one new copy per field."""
        lo, hi = int(self.obj_offsets[a]), int(self.obj_offsets[b])
        objects = {k: v[lo:hi] for k, v in self.objects.items()}
        sizes = np.diff(self.obj_offsets[a : b + 1]).tolist()

        def per_object(arr: np.ndarray, shape: tuple[int, ...] | None = None) -> tuple[torch.Tensor, ...]:
            t = torch.from_numpy(np.array(arr))  # a copy: the block's arrays stay as read
            return (t.reshape(-1, *shape) if shape else t).split_with_sizes(sizes)

        def pixels(name: str) -> np.ndarray:
            # /2, /4, /8 are exact in float32
            return objects[name] * np.float32(1.0 / downscale) if downscale != 1 else objects[name]

        def per_frame(arr: np.ndarray) -> tuple[torch.Tensor, ...]:
            return torch.from_numpy(np.array(arr[a:b])).unbind(0)

        tensors = [(BOXES, "xyxy", per_object(pixels(F.OBJ_BBOX_XYXY)))]
        if F.OBJ_QUAD_PX in objects:
            tensors.append((QUADS, "quads", per_object(pixels(F.OBJ_QUAD_PX), (8,))))
            tensors.append((QUAD_POINTS, "points", per_object(pixels(F.OBJ_QUAD_PX))))
        if F.OBJ_CUBOID_PX in objects:
            tensors.append((CUBOIDS, "points", per_object(pixels(F.OBJ_CUBOID_PX))))
        tensors.append((LABELS, "tensor", per_object(self.labels[lo:hi])))
        tensors.append((TRACK_IDS, "tensor", per_object(objects[F.OBJ_TRACK_ID])))
        for name, arr in objects.items():
            if name not in _SPECIAL:
                tensors.append((name, "tensor", per_object(arr)))
        for name, col in self.frame_columns.items():
            tensors.append((name, "tensor", per_frame(col)))
        if F.CAPTURE_ID in self.columns:
            tensors.append((F.CAPTURE_ID, "value", self.columns[F.CAPTURE_ID][a:b]))
        if self.camera:
            cam = self.camera
            K = np.array(cam["K"][a:b])
            if downscale != 1:
                K[:, :2] /= downscale
            tensors.append(("camera_K", "tensor", torch.from_numpy(K).unbind(0)))
            tensors.append(("camera_R", "tensor", per_frame(cam["R"])))
            tensors.append(("camera_t", "tensor", per_frame(cam["t"])))
            d_off = cam["distortion_offsets"][a : b + 1]
            d = torch.from_numpy(np.array(cam["distortion"][d_off[0] : d_off[-1]]))
            tensors.append(("camera_distortion", "tensor", d.split_with_sizes(np.diff(d_off).tolist())))
        return tensors

    def num_objects(self, r: int) -> int:
        return int(self.obj_offsets[r + 1] - self.obj_offsets[r])


FRAME_KEYS = (F.FRAME, F.TIME_S, F.DRONE_TIME_S, F.CAPTURE_ID)


def _frame_columns(columns: dict[str, np.ndarray], camera: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-frame numeric columns a target carries as 0-d tensors, by target key."""
    out = {name: columns[name] for name in (F.FRAME, F.TIME_S, F.DRONE_TIME_S) if name in columns and columns[name].dtype != object}
    if "fisheye" in camera:
        out["camera_fisheye"] = np.asarray(camera["fisheye"], dtype=bool)
    return out


CAMERA_PREFIX = "camera_"


def object_keys(target: dict) -> list[str]:
    """Keys of a target that hold one entry per object (everything but the frame and camera keys)."""
    return [k for k in target if k not in FRAME_KEYS and not k.startswith(CAMERA_PREFIX)]


def check_downscale(downscale: int) -> int:
    if downscale not in DOWNSCALES:
        raise ValueError(f"downscale {downscale!r}: expected one of {DOWNSCALES} (libjpeg's scaled IDCT)")
    return int(downscale)


def decode_jpeg_scaled(data: torch.Tensor, downscale: int, mode: str = "RGB") -> torch.Tensor:
    """A JPEG decoded at ``1 / downscale`` by libjpeg's scaled IDCT (no full-size image is made).

    Args:
        data: ``(bytes,)`` uint8, the encoded JPEG.
        downscale: 1, 2, 4 or 8.
        mode: ``'RGB'``, ``'GRAY'`` (luma only, the chroma is never decoded) or ``'UNCHANGED'``
            (a gray JPEG stays 1 channel, any other becomes RGB).

    Returns:
        ``(C, ceil(H / s), ceil(W / s))`` uint8, a view of ``(H', W', C)`` memory
        like ``decode_jpeg``'s output. Output pixel ``j`` covers stored pixels ``[s j, s j + s)``.

    Raises:
        ValueError: not a baseline/progressive JPEG Pillow can draft, or too small for the scale.
    """
    import io

    try:
        from PIL import Image
    except ImportError:
        raise ImportError("reduced-resolution decoding needs Pillow (installed with torchvision: pip install pillow)") from None

    check_downscale(downscale)
    pil_mode = {"RGB": "RGB", "GRAY": "L", "UNCHANGED": None}.get(mode.upper(), False)
    if pil_mode is False:
        raise ValueError(f"image mode {mode!r}: expected 'RGB', 'GRAY' or 'UNCHANGED'")
    im = Image.open(io.BytesIO(memoryview(data.numpy())))
    if im.format != "JPEG":
        raise ValueError(f"expected a JPEG, got {im.format}")
    w, h = im.size
    want = (-(-w // downscale), -(-h // downscale))
    # Pillow picks the largest scale whose image is at least the size asked for
    im.draft(pil_mode or im.mode, (max(w // downscale, 1), max(h // downscale, 1)))
    if im.size != want:
        raise ValueError(f"a {w} x {h} JPEG cannot be decoded at 1/{downscale} (got {im.size[0]} x {im.size[1]})")
    if pil_mode is not None and im.mode != pil_mode:
        im = im.convert(pil_mode)
    elif pil_mode is None and im.mode not in ("L", "RGB"):
        im = im.convert("RGB")
    channels = 1 if im.mode == "L" else 3
    flat = torch.frombuffer(bytearray(im.tobytes()), dtype=torch.uint8)
    return flat.view(want[1], want[0], channels).permute(2, 0, 1)


def torchvision_mode(mode: str):
    from torchvision.io import ImageReadMode

    try:
        return {"RGB": ImageReadMode.RGB, "GRAY": ImageReadMode.GRAY, "UNCHANGED": ImageReadMode.UNCHANGED}[mode.upper()]
    except KeyError:
        raise ValueError(f"image mode {mode!r}: expected 'RGB', 'GRAY' or 'UNCHANGED'") from None


def columns_for(schema_names: Sequence[str], images: bool) -> list[str]:
    """The frames columns a reader needs: all but ``image`` when ``images`` is False."""
    wanted = [F.FRAME, F.TIME_S, F.DRONE_TIME_S, F.CAPTURE_ID, F.WIDTH, F.HEIGHT, F.CAMERA, F.OBJECTS]
    if images:
        wanted.append(F.IMAGE)
    return [c for c in wanted if c in schema_names]


REQUIRED_COLUMNS = (F.FRAME, F.WIDTH, F.HEIGHT, F.OBJECTS)
