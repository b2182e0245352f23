"""Train the tiny roadside vehicle detector and export it to ONNX.

The detector is a small CenterNet-style network written here: a strided conv
backbone with one top-down merge to stride 8, a class heatmap (focal loss on
Gaussian targets) and a box head regressing the distances from each cell to the
box sides (GIoU loss). The exported graph decodes its own output into the
YOLOv8 layout ``(B, 4 + C, N)`` (``cx, cy, w, h`` in input pixels, then class
scores), so the evaluation hook reads it with its ``yolov8`` adapter (NMS there).

Training data: one or more truebox dataset folders (``--dataset DIR``, repeatable:
``annotations/instances_{split}.json`` and ``images/{split}``, e.g. written by
``truebox generate --source truth`` from ``truebox synth`` captures), optionally
mixed with ``--rendered N`` frames of the small cuboid renderer kept here
(``render_frame``: a pinhole camera over two crossing roads, vehicles as shaded
cuboids, exact labels; the evaluation tests draw their frames from it). Batches
are augmented (zoom-in crops, flips, colour gain). After training, every
``--eval-dataset`` folder is scored with ``truebox.generator.evaluation``.

    .venv/bin/python scripts/train_tiny_detector.py --dataset DS1 --dataset DS2 --rendered 300 \\
        --eval-dataset HELD_OUT --out generator/evaluation/assets/tiny_detector.onnx
    .venv/bin/python scripts/train_tiny_detector.py --write-dataset /tmp/tiny_ds   # rendered dataset only

The exact command and data of the committed model are in
``generator/evaluation/assets/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from truebox.generator.geometry import box_corners
from truebox.schemas import coco as C

CLASSES = ("car", "truck", "bus", "van")  # the renderer below draws the first three
# class -> (length, width, height) mean and spread, metres
SIZES = {"car": ((4.5, 1.8, 1.5), (0.4, 0.1, 0.1)), "truck": ((7.5, 2.4, 3.2), (1.5, 0.15, 0.3)), "bus": ((11.5, 2.55, 3.1), (1.0, 0.05, 0.1))}
INPUT_HW = (192, 320)
STRIDE = 8


# -- rendering ----------------------------------------------------------------


def _camera(rng: np.random.Generator, size_wh: tuple[int, int]):
    """Pinhole camera on a pole: K (3, 3), R ground->camera (3, 3), centre (3,)."""
    w, h = size_wh
    hfov = np.deg2rad(rng.uniform(55, 80))
    f = w / (2 * np.tan(hfov / 2))
    K = np.array([[f, 0, w / 2 + rng.normal(0, 3)], [0, f, h / 2 + rng.normal(0, 3)], [0, 0, 1]])
    pitch = np.deg2rad(rng.uniform(8, 22))
    yaw = np.deg2rad(rng.uniform(-25, 25))
    fwd = np.array([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.array([np.cos(yaw), -np.sin(yaw), 0.0])
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    centre = np.array([rng.uniform(-9, 9), 0.0, rng.uniform(5, 10)])
    return K, R, centre


def _project(K, R, centre, X):
    cam = (np.asarray(X) - centre) @ R.T
    uv = cam @ K.T
    return uv[..., :2] / uv[..., 2:3], cam


def _ground_image(rng, K, R, centre, size_wh, cross_y):
    w, h = size_wh
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T @ R  # ground-frame directions
    down = rays[..., 2] < -1e-6
    t = np.where(down, -centre[2] / np.where(down, rays[..., 2], -1), 0)
    X = centre[0] + t * rays[..., 0]
    Y = centre[1] + t * rays[..., 1]
    road = (np.abs(X) < 7) | (np.abs(Y - cross_y) < 7)
    base_road = rng.uniform(70, 120)
    grass = np.array([rng.uniform(60, 110), rng.uniform(100, 150), rng.uniform(50, 90)])
    img = np.where(road[..., None], base_road, grass[None, None, :]).astype(np.float64)
    marking = ((np.abs(X) < 0.12) & ((Y % 6) < 3) & (np.abs(Y - cross_y) > 7)) | ((np.abs(np.abs(X) - 6.8) < 0.1) & (np.abs(Y - cross_y) > 7))
    img[marking] = 220
    img += rng.normal(0, 6, img.shape)
    sky = np.array([rng.uniform(150, 200), rng.uniform(170, 210), rng.uniform(200, 240)])
    img[~down] = sky
    return img


def render_frame(rng: np.random.Generator, size_wh: tuple[int, int] = (320, 192), max_vehicles: int = 8):
    """One roadside frame with exact labels.

    Returns:
        ``(H, W, 3)`` uint8 RGB image and a list of objects (dicts with ``class``,
        ``bbox_xyxy``, ``quad_px`` (4, 2), ``cuboid_px`` (8, 2), ``truncation``,
        ``visible_fraction``, ``occlusion_level``, ``distance_m``, ``center_cam_m``,
        ``size_lwh_m``, ``yaw_cam_rad``, ``speed_mps``, ``yaw_rate_radps``).
    """
    import cv2

    w, h = size_wh
    K, R, centre = _camera(rng, size_wh)
    cross_y = rng.uniform(15, 45)
    img = _ground_image(rng, K, R, centre, size_wh, cross_y)
    vehicles = []
    for _ in range(int(rng.integers(1, max_vehicles + 1))):
        cls = CLASSES[int(rng.choice(3, p=[0.7, 0.18, 0.12]))]
        mean, spread = SIZES[cls]
        lwh = np.maximum(np.asarray(mean) + rng.normal(0, spread), 0.5)
        if rng.random() < 0.6:  # along the main road
            x = rng.choice([-4.8, -1.6, 1.6, 4.8]) + rng.normal(0, 0.3)
            y = rng.uniform(5, 75)
            yaw = (np.pi / 2 if x > 0 else -np.pi / 2) + rng.normal(0, 0.05)
        else:
            x = rng.uniform(-40, 40)
            y = cross_y + rng.choice([-4.8, -1.6, 1.6, 4.8]) + rng.normal(0, 0.3)
            yaw = (0.0 if y < cross_y else np.pi) + rng.normal(0, 0.05)
        if rng.random() < 0.15:
            yaw = rng.uniform(-np.pi, np.pi)  # turning
        vehicles.append((cls, np.array([x, y]), yaw, lwh))
    # Reject overlapping footprints.
    kept = []
    for v in vehicles:
        if all(np.linalg.norm(v[1] - k[1]) > (v[3][0] + k[3][0]) / 2 + 0.5 for k in kept):
            kept.append(v)
    objs = []
    for cls, xy, yaw, lwh in kept:
        foot = box_corners(xy[None], np.array([yaw]), lwh[0], lwh[1])[0]
        corners = np.concatenate([np.c_[foot, np.zeros(4)], np.c_[foot, np.full(4, lwh[2])]])
        uv, cam = _project(K, R, centre, corners)
        if (cam[:, 2] < 1.0).any():
            continue
        ctr_ground = np.array([xy[0], xy[1], lwh[2] / 2])
        ctr_cam = (ctr_ground - centre) @ R.T
        objs.append(dict(cls=cls, uv=uv, cam=cam, depth=float(np.linalg.norm(ctr_cam)), ctr_cam=ctr_cam, lwh=lwh, yaw=yaw))
    objs.sort(key=lambda o: -o["depth"])
    faces = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    ids = np.zeros((h, w), np.int32)
    canvas = np.clip(img, 0, 255).astype(np.uint8)
    full_px = []
    for k, o in enumerate(objs):
        colour = rng.uniform(30, 230, 3)
        order = sorted(range(6), key=lambda f: -o["cam"][list(faces[f]), 2].mean())
        for f in order:
            shade = [0.55, 1.0, 0.8, 0.7, 0.65, 0.75][f] * rng.uniform(0.9, 1.1)
            pts = np.round(o["uv"][list(faces[f])] * 16).astype(np.int32)
            cv2.fillPoly(canvas, [pts], tuple(float(c) for c in np.clip(colour * shade, 0, 255)), lineType=cv2.LINE_AA, shift=4)
        hull = cv2.convexHull(np.round(o["uv"] * 16).astype(np.int32))
        own = np.zeros((h, w), np.uint8)
        cv2.fillPoly(own, [hull], 1, shift=4)
        full_px.append(int(own.sum()))
        ids[own > 0] = k + 1
    labels = []
    for k, o in enumerate(objs):
        uv = o["uv"]
        x0, y0 = uv.min(0)
        x1, y1 = uv.max(0)
        cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if cx1 - cx0 < 2 or cy1 - cy0 < 2:
            continue
        trunc = 1 - (cx1 - cx0) * (cy1 - cy0) / max((x1 - x0) * (y1 - y0), 1e-9)
        vis = float((ids == k + 1).sum()) / max(full_px[k], 1)
        if vis < 0.05:
            continue
        occ = 0 if vis >= 0.9 else (1 if vis >= 0.5 else 2)
        fwd_cam = R @ np.array([np.cos(o["yaw"]), np.sin(o["yaw"]), 0])
        labels.append({
            "class": o["cls"], "bbox_xyxy": [float(cx0), float(cy0), float(cx1), float(cy1)],
            "quad_px": uv[:4].tolist(), "cuboid_px": uv.tolist(), "truncation": float(trunc), "visible_fraction": vis,
            "occlusion_level": occ, "distance_m": o["depth"], "center_cam_m": o["ctr_cam"].tolist(),
            "size_lwh_m": o["lwh"].tolist(), "yaw_cam_rad": float(-np.arctan2(fwd_cam[2], fwd_cam[0])),
            "speed_mps": float(rng.uniform(0, 15)), "yaw_rate_radps": float(rng.normal(0, 0.1)),
        })  # fmt: skip
    noise = rng.normal(0, 3, canvas.shape)
    return np.clip(canvas + noise, 0, 255).astype(np.uint8), labels


def render_coco(rng: np.random.Generator, n: int, image_dir: Path, size_wh=(320, 192)) -> dict:
    """Render ``n`` frames into ``image_dir`` (JPEG) and return their COCO dict (truebox extension included)."""
    import cv2

    image_dir.mkdir(parents=True, exist_ok=True)
    images, anns = [], []
    for i in range(n):
        img, labels = render_frame(rng, size_wh)
        name = f"{i:06d}.jpg"
        cv2.imwrite(str(image_dir / name), img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
        images.append({"id": i + 1, "file_name": name, "width": size_wh[0], "height": size_wh[1]})
        for lab in labels:
            x0, y0, x1, y1 = lab["bbox_xyxy"]
            ext = {k: lab[k] for k in ("quad_px", "cuboid_px", "truncation", "visible_fraction", "occlusion_level",
                                       "distance_m", "center_cam_m", "size_lwh_m", "yaw_cam_rad")}  # fmt: skip
            ext[C.EXT_KINEMATICS] = {"speed_mps": lab["speed_mps"], "yaw_rate_radps": lab["yaw_rate_radps"]}
            anns.append({
                "id": len(anns) + 1, "image_id": i + 1, "category_id": C.category_id(lab["class"]),
                "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0, C.EXTENSION_KEY: ext,
            })  # fmt: skip
    return {"images": images, "annotations": anns, "categories": C.coco_categories()}


def write_dataset(root: Path, splits: dict[str, int], seed: int) -> None:
    """A dataset folder in the truebox layout (COCO files and JPEGs) of rendered frames."""
    rng = np.random.default_rng(seed)
    for split, n in splits.items():
        coco = render_coco(rng, n, root / C.images_dir(split))
        path = root / C.annotations_path(split)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(coco))
        os.replace(tmp, path)


# -- model --------------------------------------------------------------------


def build_model(n_classes: int = len(CLASSES)):
    import torch
    from torch import nn
    from torch.nn import functional as F

    def conv(cin, cout, s=1):
        return nn.Sequential(nn.Conv2d(cin, cout, 3, s, 1, bias=False), nn.BatchNorm2d(cout), nn.SiLU())

    class TinyCenterNet(nn.Module):
        """Stride-8 heatmap + side-distance detector; ``forward`` returns ``(B, 4 + C, N)`` YOLOv8 layout."""

        def __init__(self):
            super().__init__()
            self.s8 = nn.Sequential(conv(3, 12, 2), conv(12, 24, 2), conv(24, 32, 2), conv(32, 48))
            self.s16 = nn.Sequential(conv(48, 64, 2), conv(64, 64))
            self.lateral = nn.Conv2d(64, 48, 1)
            self.merge = conv(48, 48)
            self.cls = nn.Conv2d(48, n_classes, 1)
            self.box = nn.Conv2d(48, 4, 1)
            nn.init.constant_(self.cls.bias, -4.0)

        def raw(self, x):
            f8 = self.s8(x)
            f16 = self.lateral(self.s16(f8))
            f = self.merge(f8 + F.interpolate(f16, size=f8.shape[-2:], mode="nearest"))
            return self.cls(f), F.softplus(self.box(f)) * STRIDE  # logits, ltrb pixels

        def forward(self, x):
            logits, ltrb = self.raw(x)
            b, _, gh, gw = logits.shape
            gy, gx = torch.meshgrid(torch.arange(gh, dtype=x.dtype), torch.arange(gw, dtype=x.dtype), indexing="ij")
            cx = (gx + 0.5) * STRIDE
            cy = (gy + 0.5) * STRIDE
            x0 = cx - ltrb[:, 0]
            y0 = cy - ltrb[:, 1]
            x1 = cx + ltrb[:, 2]
            y1 = cy + ltrb[:, 3]
            boxes = torch.stack([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0], 1)
            return torch.cat([boxes, torch.sigmoid(logits)], 1).flatten(2)

    return TinyCenterNet()


def make_targets(boxes: np.ndarray, classes: np.ndarray, grid_hw: tuple[int, int], n_classes: int):
    """Gaussian heatmap ``(C, gh, gw)``, box targets ``(4, gh, gw)`` xyxy and weights ``(gh, gw)``."""
    gh, gw = grid_hw
    heat = np.zeros((n_classes, gh, gw), np.float32)
    box_t = np.zeros((4, gh, gw), np.float32)
    weight = np.zeros((gh, gw), np.float32)
    if len(boxes) == 0:
        return heat, box_t, weight
    gy, gx = np.mgrid[0:gh, 0:gw]
    cx = (boxes[:, 0] + boxes[:, 2]) / 2 / STRIDE - 0.5
    cy = (boxes[:, 1] + boxes[:, 3]) / 2 / STRIDE - 0.5
    sx = np.maximum((boxes[:, 2] - boxes[:, 0]) / STRIDE / 6, 0.5)
    sy = np.maximum((boxes[:, 3] - boxes[:, 1]) / STRIDE / 6, 0.5)
    g = np.exp(-((gx[None] - cx[:, None, None]) ** 2 / (2 * sx[:, None, None] ** 2) + (gy[None] - cy[:, None, None]) ** 2 / (2 * sy[:, None, None] ** 2)))
    ci, cj = np.clip(np.round(cy).astype(int), 0, gh - 1), np.clip(np.round(cx).astype(int), 0, gw - 1)
    g[np.arange(len(boxes)), ci, cj] = 1.0  # the centre cell is the peak
    for k in range(n_classes):
        sel = classes == k
        if sel.any():
            heat[k] = g[sel].max(0)
    owner = g.argmax(0)
    best = g.max(0)
    box_t[:] = boxes[owner].transpose(2, 0, 1)
    weight[:] = np.where(best > 0.3, best, 0.0)
    return heat, box_t, weight


def _annotated_frames(root: str, split: str, n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Up to ``n`` frames of a truebox dataset split, evenly spaced over its images (all when ``n`` is 0).

    Returns:
        ``(image (H, W, 3) uint8 RGB, boxes (K, 4) xyxy pixels, classes (K,) indices into CLASSES)`` per
        frame; annotations of categories the model has no class for are dropped.
    """
    from truebox.generator.evaluation.api import EvalSplit

    split_data = EvalSplit.from_dir(root, split)
    names = {c["id"]: c["name"] for c in split_data.coco["categories"]}
    anns_of: dict[int, list] = {}
    for a in split_data.coco["annotations"]:
        anns_of.setdefault(a["image_id"], []).append(a)
    images = split_data.coco["images"]
    if not images:
        raise ValueError(f"{root}: split {split!r} has no images")
    if n and n < len(images):
        images = [images[int(i)] for i in np.linspace(0, len(images) - 1, n).round()]
    frames = []
    for im in images:
        keep = [a for a in anns_of.get(im["id"], []) if names[a["category_id"]] in CLASSES]
        b = np.array([[a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]] for a in keep], np.float64)
        c = np.array([CLASSES.index(names[a["category_id"]]) for a in keep], np.int64)
        frames.append((split_data.load_image(im), b.reshape(-1, 4), c))
    return frames


def _rendered_frames(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n`` frames of ``render_frame`` in the layout of ``_annotated_frames``."""
    out = []
    for _ in range(n):
        img, labs = render_frame(rng)
        b = np.array([lab["bbox_xyxy"] for lab in labs], np.float64).reshape(-1, 4)
        c = np.array([CLASSES.index(lab["class"]) for lab in labs], np.int64)
        out.append((img, b, c))
    return out


class TrainingSet:
    """Frames letterboxed once to ``ZOOM_MAX`` times the input size; ``sample`` draws augmented batches.

    Augmentation: a random crop of the letterboxed frame (zoom in by up to ``ZOOM_MAX``,
    with probability ``p_zoom``), horizontal flip, per-channel gain. Boxes whose crop
    keeps less than 40 % of their area are dropped.
    """

    ZOOM_MAX = 2

    def __init__(self, frames, p_zoom: float = 0.5):
        from truebox.generator.evaluation.adapters import letterbox

        big = (INPUT_HW[0] * self.ZOOM_MAX, INPUT_HW[1] * self.ZOOM_MAX)
        self.images, self.boxes, self.classes = [], [], []
        for img, b, c in frames:
            canvas, lb = letterbox(img, big)
            bb = b * lb.scale
            bb[:, [0, 2]] += lb.pad_x
            bb[:, [1, 3]] += lb.pad_y
            self.images.append(canvas)
            self.boxes.append(bb)
            self.classes.append(c)
        self.p_zoom = p_zoom

    def __len__(self) -> int:
        return len(self.images)

    def sample(self, rng: np.random.Generator, batch: int):
        """``(B, 3, h, w)`` uint8 images, heatmaps ``(B, C, gh, gw)``, box targets ``(B, 4, gh, gw)``, weights ``(B, gh, gw)``."""
        import cv2

        h, w = INPUT_HW
        grid = (h // STRIDE, w // STRIDE)
        xs, heats, boxes, weights = [], [], [], []
        for k in rng.integers(0, len(self.images), batch):
            img, b, c = self.images[k], self.boxes[k], self.classes[k]
            zoom = rng.uniform(1.0, self.ZOOM_MAX) if rng.random() < self.p_zoom else 1.0
            ch, cw = int(round(img.shape[0] / zoom)), int(round(img.shape[1] / zoom))
            y0 = int(rng.integers(0, img.shape[0] - ch + 1))
            x0 = int(rng.integers(0, img.shape[1] - cw + 1))
            crop = cv2.resize(img[y0 : y0 + ch, x0 : x0 + cw], (w, h), interpolation=cv2.INTER_AREA)
            s = w / cw
            bb = (b - [x0, y0, x0, y0]) * s
            clipped = np.clip(bb, 0, [w, h, w, h])
            area = np.prod(np.maximum(bb[:, 2:] - bb[:, :2], 1e-9), axis=1)
            kept = np.prod(np.maximum(clipped[:, 2:] - clipped[:, :2], 0), axis=1) / area
            sel = (kept >= 0.4) & (clipped[:, 2] - clipped[:, 0] >= 1) & (clipped[:, 3] - clipped[:, 1] >= 1)
            bb, cc = clipped[sel], c[sel]
            if rng.random() < 0.5:
                crop = crop[:, ::-1]
                bb = np.stack([w - bb[:, 2], bb[:, 1], w - bb[:, 0], bb[:, 3]], 1)
            gain = rng.uniform(0.75, 1.25) * rng.uniform(0.9, 1.1, 3)
            crop = np.clip(crop * gain, 0, 255).astype(np.uint8)
            ht, bt, wt = make_targets(bb, cc, grid, len(CLASSES))
            xs.append(np.ascontiguousarray(crop.transpose(2, 0, 1)))
            heats.append(ht)
            boxes.append(bt)
            weights.append(wt)
        return np.stack(xs), np.stack(heats), np.stack(boxes), np.stack(weights)


def _load_training_set(args, rng) -> TrainingSet:
    frames = []
    for root in args.dataset or []:
        frames += _annotated_frames(root, args.train_split, args.images)
    frames += _rendered_frames(rng, args.rendered if args.dataset else (args.rendered or args.images))
    return TrainingSet(frames)


def train(args) -> None:
    import torch

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    data = _load_training_set(args, rng)
    n_boxes = sum(len(b) for b in data.boxes)
    print(f"training set: {len(data)} frames, {n_boxes} boxes, built in {time.perf_counter() - t0:.1f} s")
    model = build_model()
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    steps = args.steps
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps, pct_start=0.15)
    gh, gw = INPUT_HW[0] // STRIDE, INPUT_HW[1] // STRIDE
    gy, gx = torch.meshgrid(torch.arange(gh, dtype=torch.float32), torch.arange(gw, dtype=torch.float32), indexing="ij")
    cx, cy = (gx + 0.5) * STRIDE, (gy + 0.5) * STRIDE
    model.train()
    t0 = time.perf_counter()
    for step in range(steps):
        xb, heat, tgt, w = (torch.from_numpy(a) for a in data.sample(rng, args.batch))
        x = xb.float() / 255.0
        logits, ltrb = model.raw(x)
        p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
        pos = heat.eq(1.0).float()
        neg_w = (1 - heat) ** 4
        focal = -(pos * (1 - p) ** 2 * torch.log(p) + (1 - pos) * neg_w * p**2 * torch.log(1 - p)).sum()
        n_pos = pos.sum().clamp(min=1.0)
        pred = torch.stack([cx - ltrb[:, 0], cy - ltrb[:, 1], cx + ltrb[:, 2], cy + ltrb[:, 3]], 1)
        giou = _giou(pred, tgt)
        box_loss = ((1 - giou) * w).sum() / w.sum().clamp(min=1.0)
        loss = focal / n_pos + 2.0 * box_loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if args.export_every and step and step % args.export_every == 0:
            model.eval()
            export(model, Path(args.out))
            model.train()
        if step % 50 == 0 or step == steps - 1:
            print(f"step {step:5d}  loss {loss.item():.3f}  focal {focal.item() / n_pos.item():.3f}  giou {box_loss.item():.3f}  {time.perf_counter() - t0:.0f} s", flush=True)
    model.eval()
    export(model, Path(args.out))


def _giou(a, b):
    import torch

    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    iw = (torch.minimum(a[:, 2], b[:, 2]) - torch.maximum(a[:, 0], b[:, 0])).clamp(min=0)
    ih = (torch.minimum(a[:, 3], b[:, 3]) - torch.maximum(a[:, 1], b[:, 1])).clamp(min=0)
    inter = iw * ih
    union = area_a + area_b - inter + 1e-6
    cw = torch.maximum(a[:, 2], b[:, 2]) - torch.minimum(a[:, 0], b[:, 0])
    ch = torch.maximum(a[:, 3], b[:, 3]) - torch.minimum(a[:, 1], b[:, 1])
    hull = cw * ch + 1e-6
    return inter / union - (hull - union) / hull


def export(model, path: Path) -> None:
    import onnx
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    x = torch.zeros(1, 3, *INPUT_HW)
    import warnings

    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
    torch.onnx.export(
        model, (x,), str(tmp), input_names=["images"], output_names=["output0"], opset_version=17,
        dynamic_axes={"images": {0: "batch"}, "output0": {0: "batch"}}, dynamo=False,
    )  # fmt: skip
    m = onnx.load(str(tmp))
    meta = {"names": json.dumps({i: n for i, n in enumerate(CLASSES)}), "task": "detect", "stride": str(STRIDE),
            "imgsz": json.dumps(list(INPUT_HW)), "description": "truebox tiny roadside vehicle detector (CenterNet-style, YOLOv8 output layout)"}  # fmt: skip
    for k, v in meta.items():
        entry = m.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(tmp))
    os.replace(tmp, path)
    print(f"exported {path} ({path.stat().st_size / 1e3:.0f} kB)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="generator/evaluation/assets/tiny_detector.onnx")
    ap.add_argument("--dataset", action="append", default=None, help="train on this truebox dataset folder (repeatable)")
    ap.add_argument("--train-split", default="train")
    ap.add_argument("--images", type=int, default=0, help="frames per --dataset, evenly spaced (0: all); rendered frames without --dataset (default 1000)")
    ap.add_argument("--rendered", type=int, default=0, help="rendered frames added to the --dataset frames")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=4e-3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--export-every", type=int, default=0, help="also export every this many steps (0: only at the end)")
    ap.add_argument("--eval-dataset", action="append", default=[], help="truebox dataset folder scored after training (repeatable)")
    ap.add_argument("--eval-split", default="test")
    ap.add_argument("--eval-images", type=int, default=0, help="rendered held-out frames scored after training (0: none)")
    ap.add_argument("--write-dataset", default=None, help="only write a rendered dataset folder (train/test splits) here")
    args = ap.parse_args(argv)
    if args.write_dataset:
        write_dataset(Path(args.write_dataset), {"train": args.images or 1000, "test": args.eval_images or 200}, args.seed)
        print(f"wrote {args.write_dataset}")
        return 0
    if not args.dataset and not args.images:
        args.images = 1000
    train(args)
    from truebox.generator.evaluation import evaluate

    for root in args.eval_dataset:
        rep = evaluate(args.out, root, split=args.eval_split, progress=False)
        print(f"{root} ({args.eval_split}):", {k: round(v, 4) for k, v in rep.coco.items()})
    if args.eval_images:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            write_dataset(Path(d), {"test": args.eval_images}, args.seed + 1000)
            rep = evaluate(args.out, d, split="test", progress=False)
            print("held-out rendered frames:", {k: round(v, 4) for k, v in rep.coco.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
