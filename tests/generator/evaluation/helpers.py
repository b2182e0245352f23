"""Test data built in code: tiny dataset folders and constant ONNX graphs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from truebox.schemas.coco import coco_categories


def write_split(root: Path, boxes_per_image: list[list[tuple]], size_wh=(64, 64), split="test", quads=None, ext=None) -> Path:
    """A dataset folder: one grey JPEG per image and a COCO file.

    boxes_per_image: per image, ``(category_id, x, y, w, h)`` tuples.
    """
    import cv2

    img_dir = root / "images" / split
    img_dir.mkdir(parents=True, exist_ok=True)
    (root / "annotations").mkdir(exist_ok=True)
    images, anns = [], []
    for i, boxes in enumerate(boxes_per_image):
        name = f"{i:04d}.jpg"
        img = np.full((size_wh[1], size_wh[0], 3), 90, np.uint8)
        cv2.imwrite(str(img_dir / name), img)
        images.append({"id": 10 + i, "file_name": name, "width": size_wh[0], "height": size_wh[1]})
        for j, (c, x, y, w, h) in enumerate(boxes):
            a = {"id": len(anns) + 1, "image_id": 10 + i, "category_id": c, "bbox": [x, y, w, h], "area": w * h, "iscrowd": 0}
            tb = {"quad_px": [[x, y], [x + w, y], [x + w, y + h], [x, y + h]]} if quads is None else {"quad_px": quads[i][j]}
            if ext is not None:
                tb.update(ext[i][j])
            a["truebox"] = tb
            anns.append(a)
    coco = {"images": images, "annotations": anns, "categories": coco_categories()}
    (root / "annotations" / f"instances_{split}.json").write_text(json.dumps(coco))
    return root


def constant_model(path: Path, outputs: dict[str, np.ndarray], input_hw=(64, 64), batched=True, metadata=None) -> Path:
    """An ONNX graph whose outputs are constants, repeated over the input's batch when ``batched``.

    ``outputs`` gives each output's value for one image (without the batch axis when batched).
    """
    h, w = input_hw
    nodes, outs, inits = [], [], []
    if batched:
        inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, h, w])
        nodes.append(helper.make_node("ReduceMean", ["images"], ["mean"], axes=[1, 2, 3], keepdims=1))
        inits.append(numpy_helper.from_array(np.zeros((), np.float32), "zero"))
        nodes.append(helper.make_node("Mul", ["mean", "zero"], ["z"]))
    else:
        inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [3, h, w])
    for name, value in outputs.items():
        value = np.asarray(value)
        elem = TensorProto.INT64 if value.dtype.kind in "iu" else TensorProto.FLOAT
        value = value.astype(np.int64 if elem == TensorProto.INT64 else np.float32)
        if batched:
            inits.append(numpy_helper.from_array(value[None], f"{name}_const"))
            inits.append(numpy_helper.from_array(np.array([-1] + [1] * value.ndim, np.int64), f"{name}_shape"))
            nodes.append(helper.make_node("Reshape", ["z", f"{name}_shape"], [f"{name}_z"]))
            src = f"{name}_z"
            if elem == TensorProto.INT64:
                nodes.append(helper.make_node("Cast", [src], [f"{name}_zi"], to=TensorProto.INT64))
                src = f"{name}_zi"
            nodes.append(helper.make_node("Add", [src, f"{name}_const"], [name]))
            shape = ["batch"] + list(value.shape)
        else:
            inits.append(numpy_helper.from_array(value, f"{name}_const"))
            nodes.append(helper.make_node("Identity", [f"{name}_const"], [name]))
            shape = list(value.shape)
        outs.append(helper.make_tensor_value_info(name, elem, shape))
    graph = helper.make_graph(nodes, "const", [inp], outs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path
