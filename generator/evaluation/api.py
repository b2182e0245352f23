"""``evaluate``: run a detector over a dataset split and score it against the truth.

The truth is the split's COCO file (``annotations/instances_{split}.json``, with
the ``truebox`` extension of ``schemas.coco``) and its images
(``images/{split}/``). The model is an ONNX file, an onnxruntime
``InferenceSession`` or a Python callable; an adapter (``adapters``) turns its
outputs into detections, which are mapped to the dataset's categories and
scored: COCO box AP (pycocotools' numbers), quad AP with polygon IoU when the
detector is oriented, AP by occlusion / truncation / distance / speed / yaw
rate, and nuScenes-style 3D errors when detections carry 3D boxes.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from truebox.generator.evaluation.adapters import (
    Adapter,
    CallableAdapter,
    Detections,
    OutputSpec,
    TorchvisionAdapter,
    model_class_names,
    select_adapter,
)
from truebox.generator.evaluation.breakdown import compute_breakdown, truth_attributes
from truebox.generator.evaluation.metrics import COCO_STATS, EvalParams, Evaluator, Instances, errors_3d, instances_from_coco
from truebox.generator.evaluation.report import Report
from truebox.schemas import coco as C

__all__ = ["EvalSplit", "ModelRunner", "evaluate", "load_session"]


@dataclass(frozen=True)
class EvalSplit:
    """One split of a dataset: its COCO dict and where its images are.

    Attributes:
        coco: COCO detection dict (``images``, ``annotations``, ``categories``).
        image_dir: folder the images' ``file_name`` is relative to.
        name: split name.
        source: the COCO file (for messages).
    """

    coco: dict
    image_dir: Path
    name: str = "test"
    source: str = "<dict>"

    @classmethod
    def from_dir(cls, root: str | Path, split: str = "test") -> "EvalSplit":
        """Read ``root/annotations/instances_{split}.json``; images under ``root/images/{split}``."""
        root = Path(root)
        path = root / C.annotations_path(split)
        if not path.is_file():
            have = sorted(p.name for p in (root / "annotations").glob("instances_*.json")) if (root / "annotations").is_dir() else []
            raise FileNotFoundError(f"{path}: no COCO file for split {split!r} (found: {', '.join(have) or 'none'})")
        try:
            coco = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e})") from None
        return cls.from_coco(coco, root / C.images_dir(split), split, str(path))

    @classmethod
    def from_coco(cls, coco: dict, image_dir: str | Path, name: str = "test", source: str = "<dict>") -> "EvalSplit":
        """Wrap a COCO dict; checks the keys the evaluation needs."""
        for key in ("images", "annotations", "categories"):
            if not isinstance(coco.get(key), list):
                raise ValueError(f"{source}: key {key!r} must be a list")
        for i, im in enumerate(coco["images"]):
            if "id" not in im or "file_name" not in im:
                raise ValueError(f"{source}: images[{i}] lacks 'id' or 'file_name'")
        for i, a in enumerate(coco["annotations"]):
            missing = [k for k in ("image_id", "category_id", "bbox") if k not in a]
            if missing:
                raise ValueError(f"{source}: annotations[{i}] lacks {missing}")
        return cls(coco, Path(image_dir), name, source)

    def image_path(self, image: dict) -> Path:
        p = Path(image["file_name"])
        for cand in (p if p.is_absolute() else self.image_dir / p, self.image_dir.parent.parent / p):
            if cand.is_file():
                return cand
        raise FileNotFoundError(f"{self.source}: image {image['id']} file {image['file_name']!r} not found under {self.image_dir}")

    def load_image(self, image: dict) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB."""
        import cv2  # lazily: importing the evaluation package must stay light

        path = self.image_path(image)
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"{path}: not a readable image (image id {image['id']})")
        return np.ascontiguousarray(img[..., ::-1])


def load_session(path: str | Path, providers: Sequence[str] | None = None):
    """An onnxruntime ``InferenceSession``; CUDA first when onnxruntime has it, else CPU."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ImportError("evaluating an ONNX model needs onnxruntime (pip install onnxruntime)") from None
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such ONNX model")
    if providers is None:
        avail = ort.get_available_providers()
        providers = [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in avail]
    try:
        return ort.InferenceSession(str(path), providers=list(providers))
    except Exception as e:  # onnxruntime raises its own exception types
        raise ValueError(f"{path}: onnxruntime could not load the model ({e})") from None


class ModelRunner:
    """Uniform ``batch -> list of output arrays`` over a session or a callable network.

    Attributes:
        input_shape: the model's input shape (None for unknown dims), or None for a callable.
        output_names: names of the outputs.
        metadata: ONNX custom metadata (``names``, ``task``...).
    """

    def __init__(self, model):
        self.metadata: dict[str, str] = {}
        if hasattr(model, "get_inputs") and hasattr(model, "run"):
            self._session = model
            inp = model.get_inputs()
            if len(inp) != 1:
                raise ValueError(f"model: expected one image input, got {[i.name for i in inp]}")
            self.input_name = inp[0].name
            self.input_shape = tuple(d if isinstance(d, int) else None for d in inp[0].shape)
            self.output_names = [o.name for o in model.get_outputs()]
            try:
                self.metadata = dict(model.get_modelmeta().custom_metadata_map)
            except Exception:  # sessions without metadata
                self.metadata = {}
            self._fn = lambda x: list(self._session.run(None, {self.input_name: x}))
        elif callable(model):
            self._session = None
            self.input_shape = None
            self.output_names = []
            self._fn = model
        else:
            raise TypeError(f"model: expected an .onnx path, an InferenceSession or a callable, got {type(model).__name__}")

    def __call__(self, batch: np.ndarray) -> list[np.ndarray]:
        out = self._fn(batch)
        if isinstance(out, np.ndarray):
            out = [out]
        elif isinstance(out, Mapping):
            self.output_names = list(out)
            out = list(out.values())
        return [np.asarray(o) for o in out]

    def probe(self) -> list[OutputSpec]:
        """Run one zero image to learn the concrete output shapes."""
        shape = self.input_shape or (1, 3, 640, 640)
        rank = len(shape)
        h = shape[-2] or 640
        w = shape[-1] or 640
        x = np.zeros((1, 3, h, w) if rank == 4 else (3, h, w), dtype=np.float32)
        outs = self(x)
        names = self.output_names or [f"output{i}" for i in range(len(outs))]
        return [OutputSpec(n, tuple(int(d) for d in o.shape)) for n, o in zip(names, outs)]


def _category_map(
    class_map: Mapping[int, int | str] | None,
    model_names: list[str] | None,
    categories: Sequence[dict],
    adapter: Adapter,
) -> dict[int, int]:
    """Model class -> dataset category id (classes not in the map are dropped)."""
    by_name = {str(c["name"]).lower(): int(c["id"]) for c in categories}
    ids = sorted(int(c["id"]) for c in categories)
    if class_map is not None:
        out = {}
        for k, v in class_map.items():
            if isinstance(v, str):
                if v.lower() not in by_name:
                    raise ValueError(f"class_map: {v!r} is not a dataset category (have: {', '.join(by_name)})")
                out[int(k)] = by_name[v.lower()]
            else:
                if int(v) not in ids:
                    raise ValueError(f"class_map: category id {v} is not in the dataset (have: {ids})")
                out[int(k)] = int(v)
        return out
    if model_names is not None:
        return {i: by_name[n.lower()] for i, n in enumerate(model_names) if n.lower() in by_name}
    if isinstance(adapter, TorchvisionAdapter):
        return {i: i for i in ids}
    return {i: cid for i, cid in enumerate(ids)}


def _input_size(runner: ModelRunner, adapter: Adapter) -> tuple[int, int] | None:
    """Network input (h, w): the model's static size, else its ``imgsz`` metadata, else the adapter's default."""
    if isinstance(adapter, TorchvisionAdapter):
        return None
    h, w = runner.input_shape[-2], runner.input_shape[-1]
    if h is not None and w is not None:
        return (h, w)
    raw = runner.metadata.get("imgsz")
    if raw:
        try:
            size = json.loads(raw)
            size = [size, size] if isinstance(size, int) else size
            return (int(size[0]), int(size[1]))
        except (json.JSONDecodeError, TypeError, ValueError, IndexError):
            raise ValueError(f"model metadata 'imgsz' must be [h, w] or an int, got {raw!r}") from None
    return adapter.preprocess.size_hw


def _batches(n: int, size: int):
    for s in range(0, n, size):
        yield range(s, min(n, s + size))


def evaluate(
    model,
    dataset,
    adapter: str | Adapter = "auto",
    *,
    split: str = "test",
    batch_size: int = 8,
    class_map: Mapping[int, int | str] | None = None,
    providers: Sequence[str] | None = None,
    progress: bool = True,
    params: EvalParams | None = None,
) -> Report:
    """Score a detector on one split of a truebox dataset.

    Args:
        model: path to an ``.onnx`` file, an onnxruntime ``InferenceSession``, or a
            Python callable. With ``adapter="auto"`` a callable is a detector
            (``CallableAdapter``: RGB images -> detections per image); with a
            named adapter it is the network (``(B, 3, h, w)`` float32 -> outputs).
        dataset: dataset folder (``annotations/instances_{split}.json``,
            ``images/{split}/``) or an ``EvalSplit``.
        adapter: ``"auto"`` (chosen from the output shapes), a name of
            ``adapters.ADAPTERS``, or an ``Adapter`` instance.
        split: split to score when ``dataset`` is a folder.
        batch_size: images per inference call (1 when the model takes one).
        class_map: model class -> dataset category id or name; default: by the
            model's class names (ONNX ``names`` metadata), else labels as
            category ids (torchvision), else class i -> the i-th category by id.
        providers: onnxruntime providers; default CUDA when available, then CPU.
        progress: show a tqdm bar.
        params: COCO settings.

    Returns:
        ``Report`` (``report.write(out_dir)`` writes JSON, Markdown, HTML, figures).
    """
    data = dataset if isinstance(dataset, EvalSplit) else EvalSplit.from_dir(dataset, split)
    model_label = str(model) if isinstance(model, (str, Path)) else type(model).__name__
    if isinstance(model, (str, Path)):
        model = load_session(model, providers)

    runner = None
    if isinstance(adapter, Adapter):
        chosen = adapter
        runner = None if isinstance(adapter, CallableAdapter) else ModelRunner(model)
    elif callable(model) and not hasattr(model, "get_inputs") and adapter in ("auto", "callable"):
        chosen = CallableAdapter(model)
    else:
        runner = ModelRunner(model)
        specs = runner.probe()
        chosen = select_adapter(specs, runner.metadata, adapter)
    if runner is not None and runner.input_shape is not None:
        chosen = chosen.with_input_size(_input_size(runner, chosen), batched=len(runner.input_shape) == 4)
        if len(runner.input_shape) == 4 and runner.input_shape[0] == 1:
            batch_size = 1  # a static batch of one
    if not isinstance(chosen, CallableAdapter) and (chosen.preprocess.size_hw is None or not chosen.preprocess.batched):
        batch_size = 1  # images of their own size cannot be stacked
    batch_size = max(int(batch_size), 1)

    names = model_class_names(runner.metadata) if runner is not None else None
    cat_of = _category_map(class_map, names, data.coco["categories"], chosen)

    images = data.coco["images"]
    per_image: list[Detections] = []
    t_infer = 0.0
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(images), desc=f"evaluate {data.name}", unit="img")
    for idx in _batches(len(images), batch_size):
        imgs = [data.load_image(images[i]) for i in idx]
        t1 = time.perf_counter()
        if isinstance(chosen, CallableAdapter):
            dets = chosen.run(imgs)
        else:
            x, infos = chosen.preprocess(imgs)
            dets = chosen.decode(runner(x), infos)
        t_infer += time.perf_counter() - t1
        per_image.extend(dets)
        if bar is not None:
            bar.update(len(idx))
    if bar is not None:
        bar.close()
    t_total = time.perf_counter() - t0

    results, det_inst, quad_inst, det3d = _to_results(images, per_image, cat_of)
    truth = instances_from_coco(data.coco)
    img_ids = [im["id"] for im in images]
    cat_ids = [c["id"] for c in data.coco["categories"]]
    params = params or EvalParams()
    t2 = time.perf_counter()
    box_eval = Evaluator(truth, det_inst, img_ids, cat_ids, params)
    box = box_eval.evaluate()
    breakdown = compute_breakdown(box_eval, truth_attributes(data.coco["annotations"]))

    quad = None
    truth_quads = _truth_quads(data.coco["annotations"])
    if quad_inst is not None and truth_quads is not None:
        qt = Instances.create(truth.image_id, truth.category_id, truth_quads, iscrowd=truth.iscrowd)
        quad = Evaluator(qt, quad_inst, img_ids, cat_ids, params).evaluate()
    e3d = _errors_3d(data.coco["annotations"], det3d) if det3d is not None else None
    t_metrics = time.perf_counter() - t2

    cat_names = {int(c["id"]): str(c["name"]) for c in data.coco["categories"]}
    return Report(
        model=model_label,
        adapter=chosen.name,
        split=data.name,
        n_images=len(images),
        n_truth=len(truth),
        n_detections=len(results),
        coco={k: box.stats[k] for k in COCO_STATS},
        per_category={cat_names[k]: v for k, v in box.per_category_ap().items() if v > -1},
        quad=None if quad is None else {k: quad.stats[k] for k in COCO_STATS},
        breakdown=breakdown,
        errors_3d=e3d,
        class_map={int(k): cat_names.get(v, str(v)) for k, v in cat_of.items()},
        timing={
            "inference_s": t_infer,
            "total_s": t_total,
            "metrics_s": t_metrics,
            "images_per_s": len(images) / t_infer if t_infer > 0 else float("nan"),
        },
        box_result=box,
        quad_result=quad,
        detections=results,
        split_data=data,
        category_names=cat_names,
    )


def _to_results(images, per_image: list[Detections], cat_of: dict[int, int]):
    """COCO results (boxes rounded to 0.01 px, scores to 1e-5) and the same detections as Instances."""
    rows_img, rows_cat, boxes, scores, quads, c3, s3, y3 = [], [], [], [], [], [], [], []
    has_quad = bool(per_image) and all(d.quad_px is not None for d in per_image)
    has_3d = bool(per_image) and all(d.center_cam_m is not None and d.size_lwh_m is not None and d.yaw_cam_rad is not None for d in per_image)
    for im, d in zip(images, per_image):
        if len(d) == 0:
            continue
        cats = np.array([cat_of.get(int(c), -1) for c in d.class_id], dtype=np.int64)
        keep = cats >= 0
        d = d[keep]
        rows_img.append(np.full(len(d), im["id"], dtype=np.int64))
        rows_cat.append(cats[keep])
        xywh = np.concatenate([d.xyxy[:, :2], d.xyxy[:, 2:] - d.xyxy[:, :2]], axis=1)
        boxes.append(np.round(xywh, 2))
        scores.append(np.round(d.score, 5))
        if has_quad:
            quads.append(np.round(d.quad_px, 2))
        if has_3d:
            c3.append(d.center_cam_m)
            s3.append(d.size_lwh_m)
            y3.append(d.yaw_cam_rad)

    def cat(parts, shape):
        return np.concatenate(parts) if parts else np.zeros((0,) + shape)

    img = cat(rows_img, ()).astype(np.int64)
    cid = cat(rows_cat, ()).astype(np.int64)
    box = cat(boxes, (4,))
    sc = cat(scores, ())
    results = []
    q = cat(quads, (4, 2)) if has_quad else None
    for i in range(img.shape[0]):
        r = {"image_id": int(img[i]), "category_id": int(cid[i]), "bbox": [float(v) for v in box[i]], "score": float(sc[i])}
        if q is not None:
            r["quad_px"] = q[i].tolist()
        results.append(r)
    det = Instances.create(img, cid, box, score=sc)
    quad_inst = Instances.create(img, cid, q, score=sc) if q is not None else None
    det3d = None
    if has_3d:
        det3d = dict(image=img, category=cid, score=sc, center=cat(c3, (3,)), size=cat(s3, (3,)), yaw=cat(y3, ()))
    return results, det, quad_inst, det3d


def _truth_quads(annotations: Sequence[dict]) -> np.ndarray | None:
    quads = []
    for a in annotations:
        q = (a.get(C.EXTENSION_KEY) or {}).get(C.EXT_QUAD_PX)
        if q is None:
            return None
        quads.append(np.asarray(q, dtype=np.float64).reshape(4, 2))
    return np.stack(quads) if quads else np.zeros((0, 4, 2))


def _errors_3d(annotations: Sequence[dict], det3d: dict) -> dict | None:
    n = len(annotations)
    tc, ts, ty = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan)
    for i, a in enumerate(annotations):
        ext = a.get(C.EXTENSION_KEY) or {}
        try:
            c, z, y = ext[C.EXT_CENTER_CAM_M], ext[C.EXT_SIZE_LWH_M], ext[C.EXT_YAW_CAM_RAD]
            tc[i], ts[i], ty[i] = np.asarray(c, float).reshape(3), np.asarray(z, float).reshape(3), float(y)
        except (KeyError, TypeError, ValueError):
            continue  # no 3D truth for this vehicle: it stays NaN and is skipped
    if not np.isfinite(ty).any():
        return None
    img = np.array([a["image_id"] for a in annotations], dtype=np.int64)
    cat = np.array([a["category_id"] for a in annotations], dtype=np.int64)
    return errors_3d(img, cat, tc, ts, ty, det3d["image"], det3d["category"], det3d["score"], det3d["center"], det3d["size"], det3d["yaw"])
