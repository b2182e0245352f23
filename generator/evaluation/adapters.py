"""Adapters between detector outputs and truebox detections.

An adapter knows one output convention, never a model library: it reads the
names and shapes of the outputs (and the ONNX metadata when there is some),
preprocesses images the way that convention expects, and turns the raw outputs
into ``Detections`` in the pixels of the original image.

Known conventions (``ADAPTERS``):

``yolov8``      one output ``(B, 4 + C, N)``: ``cx, cy, w, h`` in input pixels, then C
                class scores; class-wise NMS here.
``yolov8-obb``  one output ``(B, 4 + C + 1, N)``: ``cx, cy, w, h``, C scores, angle
                (radians); rotated NMS here, detections carry quads.
``end2end``     NMS-free: one ``(B, N, 6)`` output ``x0, y0, x1, y1, score, class``, or
                separate ``boxes (B, N, 4)``, ``scores (B, N)``, ``labels|classes (B, N)``
                (plus an optional ``num_dets (B, 1)``), boxes in input pixels.
``torchvision`` torchvision detection exports: ``boxes (N, 4)``, ``labels (N,)``,
                ``scores (N,)`` for one image, in that image's pixels; labels are
                category ids.
``callable``    a Python function ``images -> detections`` (see ``CallableAdapter``).

``select_adapter`` picks one from the outputs; a model that fits none is an error
that names the outputs it saw.
"""

from __future__ import annotations

import ast
import copy
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from truebox.generator.evaluation.polygons import polygon_iou_matrix

__all__ = [
    "Detections",
    "Preprocess",
    "Letterbox",
    "OutputSpec",
    "Adapter",
    "YoloDetectAdapter",
    "YoloObbAdapter",
    "EndToEndAdapter",
    "TorchvisionAdapter",
    "CallableAdapter",
    "ADAPTERS",
    "select_adapter",
    "nms",
    "rotated_nms",
    "obb_to_quads",
    "letterbox",
    "model_class_names",
]


@dataclass(frozen=True)
class Detections:
    """Detections of one image, in the pixels of the original image.

    Attributes:
        xyxy: ``(n, 4)`` float64 ``[x0, y0, x1, y1]``.
        score: ``(n,)`` float64 confidence.
        class_id: ``(n,)`` int64 model class (before mapping to categories).
        quad_px: ``(n, 4, 2)`` float64 quadrilaterals (oriented detectors), or None.
        center_cam_m: ``(n, 3)`` box centres in the camera frame, metres (3D detectors), or None.
        size_lwh_m: ``(n, 3)`` length, width, height, metres, or None.
        yaw_cam_rad: ``(n,)`` yaw about the camera's y axis, radians, or None.
    """

    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray
    quad_px: np.ndarray | None = None
    center_cam_m: np.ndarray | None = None
    size_lwh_m: np.ndarray | None = None
    yaw_cam_rad: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.xyxy.shape[0])

    def __getitem__(self, index) -> "Detections":
        def take(a):
            return None if a is None else a[index]

        return Detections(
            self.xyxy[index], self.score[index], self.class_id[index], take(self.quad_px),
            take(self.center_cam_m), take(self.size_lwh_m), take(self.yaw_cam_rad),
        )  # fmt: skip

    @classmethod
    def create(cls, xyxy, score, class_id, quad_px=None, center_cam_m=None, size_lwh_m=None, yaw_cam_rad=None):
        """Detections from array-likes, with shapes checked (see the class docstring)."""
        xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
        n = xyxy.shape[0]

        def arr(a, shape, name):
            if a is None:
                return None
            a = np.asarray(a, dtype=np.float64)
            try:
                return a.reshape((n,) + shape)
            except ValueError:
                raise ValueError(f"detections: {name} expected shape {(n,) + shape}, got {a.shape}") from None

        score = arr(score, (), "score")
        class_id = np.asarray(class_id).reshape(-1).astype(np.int64)
        if class_id.shape[0] != n:
            raise ValueError(f"detections: class_id expected {n} values, got {class_id.shape[0]}")
        return cls(
            xyxy, score, class_id, arr(quad_px, (4, 2), "quad_px"), arr(center_cam_m, (3,), "center_cam_m"),
            arr(size_lwh_m, (3,), "size_lwh_m"), arr(yaw_cam_rad, (), "yaw_cam_rad"),
        )  # fmt: skip

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))


@dataclass(frozen=True)
class Letterbox:
    """How one image was mapped into the network input: ``x_in = x * scale + pad_x``."""

    scale: float
    pad_x: float
    pad_y: float
    width: int
    height: int

    def to_image(self, xy: np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` input-pixel points back to original image pixels (not clipped)."""
        xy = np.asarray(xy, dtype=np.float64)
        return (xy - np.array([self.pad_x, self.pad_y])) / self.scale


@dataclass(frozen=True)
class Preprocess:
    """Image -> network input.

    Attributes:
        size_hw: network input ``(height, width)``; None keeps each image's size
            (then the batch is one image).
        pad_value: letterbox border value (0..255).
        scale: multiplies the 0..255 pixel values.
        mean, std: per channel, applied after ``scale``.
        rgb: channel order RGB (else BGR).
        batched: the input has a leading batch axis.
    """

    size_hw: tuple[int, int] | None = (640, 640)
    pad_value: float = 114.0
    scale: float = 1.0 / 255.0
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rgb: bool = True
    batched: bool = True

    def __call__(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, list[Letterbox]]:
        """Preprocess RGB uint8 images ``(H, W, 3)`` into one float32 ``(B, 3, h, w)`` batch (or ``(3, H, W)``)."""
        if self.size_hw is None and len(images) != 1:
            raise ValueError("preprocess: a model without a fixed input size takes one image per batch")
        outs, infos = [], []
        for img in images:
            if self.size_hw is None:
                canvas, info = img, Letterbox(1.0, 0.0, 0.0, img.shape[1], img.shape[0])
            else:
                canvas, info = letterbox(img, self.size_hw, self.pad_value)
            x = canvas.astype(np.float32)
            if not self.rgb:
                x = x[..., ::-1]
            x = (x * np.float32(self.scale) - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
            outs.append(np.ascontiguousarray(x.transpose(2, 0, 1)))
            infos.append(info)
        batch = np.stack(outs)
        return (batch if self.batched else batch[0]), infos


def letterbox(image: np.ndarray, size_hw: tuple[int, int], pad_value: float = 114.0) -> tuple[np.ndarray, Letterbox]:
    """Resize keeping the aspect ratio and pad to ``size_hw`` (centred, as YOLO exports expect).

    Args:
        image: ``(H, W, 3)`` uint8.
        size_hw: output ``(height, width)``.

    Returns:
        ``(height, width, 3)`` uint8 and the ``Letterbox`` to map boxes back.
    """
    import cv2  # lazily: importing the evaluation package must stay light

    h, w = image.shape[:2]
    th, tw = size_hw
    r = min(th / h, tw / w)
    nw, nh = int(round(w * r)), int(round(h * r))
    dx, dy = (tw - nw) / 2, (th - nh) / 2
    left, top = int(round(dx - 0.1)), int(round(dy - 0.1))
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nw, nh) != (w, h) else image
    out = np.full((th, tw, 3), pad_value, dtype=np.uint8)
    out[top : top + nh, left : left + nw] = resized
    return out, Letterbox(r, float(left), float(top), w, h)


@dataclass(frozen=True)
class OutputSpec:
    """Name and shape of one model output (dims may be None when not known)."""

    name: str
    shape: tuple[int | None, ...]


def _describe(specs: Sequence[OutputSpec]) -> str:
    return ", ".join(f"{s.name}{list(s.shape)}" for s in specs) or "no outputs"


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, classes: np.ndarray | None = None) -> np.ndarray:
    """Greedy non-maximum suppression of axis-aligned boxes.

    Args:
        boxes: ``(n, 4)`` ``[x0, y0, x1, y1]``.
        scores: ``(n,)``.
        iou_threshold: a box is dropped when its IoU with a kept, higher-scoring
            box of the same class is above this.
        classes: optional ``(n,)`` int; boxes of different classes never suppress each other.

    Returns:
        ``(k,)`` int64 indices of the kept boxes, by decreasing score.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if boxes.shape[0] == 0:
        return np.zeros(0, np.int64)
    if classes is not None:
        # Shift each class to its own region so one pass handles all classes.
        span = float(np.abs(boxes).max()) * 2 + 1
        boxes = boxes + (np.asarray(classes, np.float64) * span)[:, None]
    order = np.argsort(-np.asarray(scores), kind="stable")
    x0, y0, x1, y1 = boxes.T
    area = np.maximum(x1 - x0, 0) * np.maximum(y1 - y0, 0)
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = np.clip(np.minimum(x1[i], x1[rest]) - np.maximum(x0[i], x0[rest]), 0, None)
        h = np.clip(np.minimum(y1[i], y1[rest]) - np.maximum(y0[i], y0[rest]), 0, None)
        inter = w * h
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def obb_to_quads(xywhr: np.ndarray) -> np.ndarray:
    """Corners of rotated boxes.

    Args:
        xywhr: ``(n, 5)`` centre x, y, width, height (pixels), rotation (radians,
            clockwise on screen since y is down: the width axis is ``(cos r, sin r)``).

    Returns:
        ``(n, 4, 2)`` corners: ``+w/2 -h/2``, ``+w/2 +h/2``, ``-w/2 +h/2``, ``-w/2 -h/2``
        along the (width, height) axes.
    """
    b = np.asarray(xywhr, dtype=np.float64).reshape(-1, 5)
    c, s = np.cos(b[:, 4]), np.sin(b[:, 4])
    ax = np.stack([c, s], -1) * (b[:, 2:3] / 2)
    ay = np.stack([-s, c], -1) * (b[:, 3:4] / 2)
    ctr = b[:, None, :2]
    return ctr + np.stack([ax - ay, ax + ay, -ax + ay, -ax - ay], axis=1)


def rotated_nms(quads: np.ndarray, scores: np.ndarray, iou_threshold: float, classes: np.ndarray | None = None) -> np.ndarray:
    """Greedy NMS of convex quads with polygon IoU; same contract as ``nms``."""
    quads = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2)
    n = quads.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    order = np.argsort(-np.asarray(scores), kind="stable")
    iou = polygon_iou_matrix(quads[order], quads[order])
    if classes is not None:
        cls = np.asarray(classes)[order]
        iou = np.where(cls[:, None] == cls[None, :], iou, 0.0)
    suppressed = np.zeros(n, bool)
    keep = []
    for i in range(n):
        if suppressed[i]:
            continue
        keep.append(order[i])
        suppressed |= iou[i] > iou_threshold
    return np.asarray(keep, dtype=np.int64)


def model_class_names(metadata: dict[str, str]) -> list[str] | None:
    """Class names from ONNX metadata (``names``: a dict ``{0: 'car', ...}`` or a list, as JSON or Python literal)."""
    raw = metadata.get("names")
    if raw is None:
        return None
    try:
        val = json.loads(raw)
    except (json.JSONDecodeError, TypeError):
        try:
            val = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            return None
    if isinstance(val, dict):
        return [str(val[k]) for k in sorted(val, key=lambda k: int(k))]
    if isinstance(val, (list, tuple)):
        return [str(v) for v in val]
    return None


class Adapter:
    """Base: a named output convention with its preprocessing.

    ``decode(outputs, infos)`` takes the list of raw output arrays of one batch
    and the ``Letterbox`` of each image and returns one ``Detections`` per image.
    """

    name = ""
    preprocess: Preprocess = Preprocess()
    output_specs: tuple[OutputSpec, ...] = ()  # set by select_adapter

    def with_input_size(self, size_hw: tuple[int, int] | None, batched: bool = True) -> "Adapter":
        """A copy of this adapter for a network input of ``size_hw`` (None: each image's own size)."""
        new = copy.copy(self)
        new.preprocess = replace(self.preprocess, size_hw=size_hw, batched=batched)
        return new

    @classmethod
    def matches(cls, specs: Sequence[OutputSpec], metadata: dict[str, str]) -> bool:
        return False

    def decode(self, outputs: Sequence[np.ndarray], infos: Sequence[Letterbox]) -> list[Detections]:
        raise TypeError(f"{type(self).__name__} does not decode raw outputs")

    @staticmethod
    def _check_batch(arr: np.ndarray, n: int, what: str) -> None:
        if arr.shape[0] != n:
            raise ValueError(f"{what}: output has batch size {arr.shape[0]} for {n} images")


def _to_image_boxes(xyxy: np.ndarray, info: Letterbox) -> np.ndarray:
    pts = info.to_image(xyxy.reshape(-1, 2, 2)).reshape(-1, 4)
    pts[:, [0, 2]] = np.clip(pts[:, [0, 2]], 0, info.width)
    pts[:, [1, 3]] = np.clip(pts[:, [1, 3]], 0, info.height)
    return pts


class YoloDetectAdapter(Adapter):
    """YOLOv8-style raw head: ``(B, 4 + C, N)`` with ``cx, cy, w, h`` and C class scores.

    Args:
        conf: drop candidates below this score before NMS (0.001 as for COCO evaluation).
        iou: NMS IoU threshold.
        max_det: detections kept per image.
        max_candidates: candidates kept (by score) before NMS.
        input_size: ``(h, w)`` when the model's input size is dynamic.
    """

    name = "yolov8"

    def __init__(self, conf: float = 0.001, iou: float = 0.7, max_det: int = 300, max_candidates: int = 30000,
                 input_size: tuple[int, int] = (640, 640)):  # fmt: skip
        self.conf, self.iou, self.max_det, self.max_candidates = conf, iou, max_det, max_candidates
        self.preprocess = Preprocess(size_hw=input_size)

    n_extra = 0

    @classmethod
    def matches(cls, specs, metadata):
        if len(specs) != 1 or len(specs[0].shape) != 3:
            return False
        _, a, n = specs[0].shape
        if a is None or (n is not None and a >= n):
            return False
        names = model_class_names(metadata)
        task = metadata.get("task", "")
        if cls is YoloObbAdapter:
            return a >= 6 and (task == "obb" or (names is not None and a == 4 + len(names) + 1))
        return a >= 5 and task != "obb" and (names is None or a == 4 + len(names))

    def _candidates(self, out: np.ndarray, n_cls: int):
        pred = out.T  # (N, A)
        scores = pred[:, 4 : 4 + n_cls]
        cls = scores.argmax(1)
        conf = scores[np.arange(pred.shape[0]), cls]
        keep = np.nonzero(conf > self.conf)[0]
        if keep.shape[0] > self.max_candidates:
            keep = keep[np.argsort(-conf[keep], kind="stable")[: self.max_candidates]]
        return pred[keep], conf[keep], cls[keep]

    def decode(self, outputs, infos):
        out = np.asarray(outputs[0], dtype=np.float64)
        if out.ndim != 3:
            raise ValueError(f"{self.name}: expected one (B, 4+C, N) output, got shape {out.shape}")
        self._check_batch(out, len(infos), self.name)
        n_cls = out.shape[1] - 4 - self.n_extra
        if n_cls < 1:
            raise ValueError(f"{self.name}: output {out.shape} has no class scores")
        result = []
        for b, info in enumerate(infos):
            pred, conf, cls = self._candidates(out[b], n_cls)
            result.append(self._finish(pred, conf, cls, info))
        return result

    def _finish(self, pred, conf, cls, info):
        cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
        xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)
        keep = nms(xyxy, conf, self.iou, cls)[: self.max_det]
        return Detections(_to_image_boxes(xyxy[keep], info), conf[keep], cls[keep].astype(np.int64))


class YoloObbAdapter(YoloDetectAdapter):
    """YOLOv8-OBB raw head: ``(B, 4 + C + 1, N)``: ``cx, cy, w, h``, C scores, angle (radians).

    Detections carry ``quad_px`` (the rotated box in image pixels) and their
    axis-aligned hull as ``xyxy``. Same arguments as ``YoloDetectAdapter``.
    """

    name = "yolov8-obb"
    n_extra = 1

    def _finish(self, pred, conf, cls, info):
        quads_in = obb_to_quads(np.concatenate([pred[:, :4], pred[:, -1:]], axis=1))
        keep = rotated_nms(quads_in, conf, self.iou, cls)[: self.max_det]
        quads = info.to_image(quads_in[keep])
        xyxy = np.concatenate([quads.min(1), quads.max(1)], axis=1) if len(keep) else np.zeros((0, 4))
        xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, info.width)
        xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, info.height)
        return Detections(xyxy, conf[keep], cls[keep].astype(np.int64), quad_px=quads)


def _find(specs, *words):
    for i, s in enumerate(specs):
        low = s.name.lower()
        if any(low == w or low.endswith("_" + w) or low.startswith(w) for w in words):
            return i
    return None


class EndToEndAdapter(Adapter):
    """NMS-free outputs, boxes ``x0, y0, x1, y1`` in input pixels.

    Either one ``(B, N, 6)`` output (``x0, y0, x1, y1, score, class``) or separate
    ``boxes (B, N, 4)``, ``scores (B, N)``, ``labels``/``classes (B, N)`` and an
    optional ``num_dets (B, 1)`` (found by name).

    Args:
        conf: detections below this score are dropped.
        input_size: ``(h, w)`` when the model's input size is dynamic.
    """

    name = "end2end"

    def __init__(self, conf: float = 0.001, input_size: tuple[int, int] = (640, 640)):
        self.conf = conf
        self.preprocess = Preprocess(size_hw=input_size)

    @classmethod
    def matches(cls, specs, metadata):
        if len(specs) == 1:
            s = specs[0].shape
            return len(s) == 3 and s[2] == 6 and (s[1] is None or s[1] > 6 or metadata.get("end2end") == "True")
        ib, isc, il = _find(specs, "boxes", "det_boxes"), _find(specs, "scores", "det_scores"), _find(
            specs, "labels", "classes", "det_classes"
        )
        if None in (ib, isc, il):
            return False
        return len(specs[ib].shape) == 3 and specs[ib].shape[2] == 4 and len(specs[isc].shape) == 2

    def decode(self, outputs, infos):
        if len(outputs) == 1:
            out = np.asarray(outputs[0], dtype=np.float64)
            if out.ndim != 3 or out.shape[2] != 6:
                raise ValueError(f"{self.name}: expected (B, N, 6), got shape {out.shape}")
            boxes, scores, labels, counts = out[..., :4], out[..., 4], out[..., 5], None
        else:
            specs = self.output_specs
            ib, isc, il, inum = (_find(specs, "boxes", "det_boxes"), _find(specs, "scores", "det_scores"),
                                 _find(specs, "labels", "classes", "det_classes"), _find(specs, "num_dets", "num"))  # fmt: skip
            boxes = np.asarray(outputs[ib], np.float64)
            scores = np.asarray(outputs[isc], np.float64)
            labels = np.asarray(outputs[il])
            counts = None if inum is None else np.asarray(outputs[inum]).reshape(-1).astype(np.int64)
        self._check_batch(boxes, len(infos), self.name)
        result = []
        for b, info in enumerate(infos):
            n = boxes.shape[1] if counts is None else int(counts[b])
            bx, sc, lb = boxes[b, :n], scores[b, :n], labels[b, :n]
            keep = sc > self.conf
            result.append(Detections(_to_image_boxes(bx[keep], info), sc[keep], lb[keep].astype(np.int64)))
        return result


class TorchvisionAdapter(Adapter):
    """torchvision detection exports: ``boxes (N, 4)``, ``labels (N,)``, ``scores (N,)`` for one image.

    The model resizes internally, so images go in at their own size, scaled to
    [0, 1], RGB; labels are taken as category ids.
    """

    name = "torchvision"
    labels_are_category_ids = True

    def __init__(self, conf: float = 0.001):
        self.conf = conf
        self.preprocess = Preprocess(size_hw=None, batched=False)

    @classmethod
    def matches(cls, specs, metadata):
        ib, il, isc = _find(specs, "boxes"), _find(specs, "labels"), _find(specs, "scores")
        if None in (ib, il, isc):
            return False
        return len(specs[ib].shape) == 2 and len(specs[il].shape) == 1 and len(specs[isc].shape) == 1

    def decode(self, outputs, infos):
        if len(infos) != 1:
            raise ValueError(f"{self.name}: one image per batch, got {len(infos)}")
        specs = self.output_specs
        ib, il, isc = _find(specs, "boxes"), _find(specs, "labels"), _find(specs, "scores")
        boxes = np.asarray(outputs[ib], np.float64).reshape(-1, 4)
        scores = np.asarray(outputs[isc], np.float64).reshape(-1)
        labels = np.asarray(outputs[il]).reshape(-1).astype(np.int64)
        keep = scores > self.conf
        return [Detections(_to_image_boxes(boxes[keep], infos[0]), scores[keep], labels[keep])]


class CallableAdapter(Adapter):
    """A Python function ``images -> detections``.

    The function gets a list of RGB uint8 images ``(H, W, 3)`` and returns one
    entry per image: a ``Detections``, or a dict with ``boxes`` (``(n, 4)``
    ``x0, y0, x1, y1`` image pixels), ``scores``, ``labels`` (model classes) and
    optionally ``quads`` ``(n, 4, 2)``, ``center_cam_m``, ``size_lwh_m``, ``yaw_cam_rad``.
    """

    name = "callable"

    def __init__(self, fn: Callable):
        self.fn = fn
        self.preprocess = Preprocess(size_hw=None)

    def run(self, images: Sequence[np.ndarray]) -> list[Detections]:
        out = self.fn(list(images))
        if len(out) != len(images):
            raise ValueError(f"callable model returned {len(out)} results for {len(images)} images")
        result = []
        for i, d in enumerate(out):
            if isinstance(d, Detections):
                result.append(d)
                continue
            if not isinstance(d, dict) or not {"boxes", "scores", "labels"} <= set(d):
                raise ValueError(
                    f"callable model, image {i}: expected Detections or a dict with boxes, scores, labels; got {type(d).__name__}"
                    + (f" with keys {sorted(d)}" if isinstance(d, dict) else "")
                )
            result.append(
                Detections.create(d["boxes"], d["scores"], d["labels"], d.get("quads"), d.get("center_cam_m"),
                                  d.get("size_lwh_m"), d.get("yaw_cam_rad"))  # fmt: skip
            )
        return result


ADAPTERS: dict[str, type[Adapter]] = {
    "yolov8-obb": YoloObbAdapter,
    "yolov8": YoloDetectAdapter,
    "end2end": EndToEndAdapter,
    "torchvision": TorchvisionAdapter,
}


def select_adapter(specs: Sequence[OutputSpec], metadata: dict[str, str] | None = None, name: str = "auto") -> Adapter:
    """The adapter for a model's outputs.

    Args:
        specs: the model's outputs, with concrete shapes where known.
        metadata: ONNX metadata (``names``, ``task`` as in YOLO exports) used to
            tell YOLO detect from OBB heads, whose shapes alone can be alike.
        name: ``"auto"`` or one of ``ADAPTERS``.

    Raises:
        ValueError: the outputs match no adapter (the message lists them), or
            an unknown adapter name.
    """
    metadata = metadata or {}
    if name != "auto":
        if name not in ADAPTERS:
            raise ValueError(f"unknown adapter {name!r} (expected auto or one of: {', '.join(ADAPTERS)})")
        chosen = ADAPTERS[name]()
    else:
        found = [cls for cls in ADAPTERS.values() if cls.matches(specs, metadata)]
        if not found:
            raise ValueError(
                f"the model's outputs match no adapter: saw {_describe(specs)}; expected one of "
                "(B, 4+C, N) yolov8, (B, 4+C+1, N) yolov8-obb with task=obb metadata, (B, N, 6) or "
                "boxes/scores/labels (B, N, ...) end2end, boxes (N, 4) labels (N,) scores (N,) torchvision"
            )
        chosen = found[0]()
    chosen.output_specs = tuple(specs)
    return chosen
