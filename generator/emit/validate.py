"""``truebox validate DIR``: check a dataset folder written by ``truebox generate``.

Checks, each problem named by file (and row / object / annotation id):

- the manifest: present, complete, every listed file present with its size and
  sha256, no unlisted shard or COCO file;
- frames shards: readable, the frames schema (with the ``datasets`` features),
  row groups of at most 100 rows, row counts, JPEG bytes whose header size is
  the row's width x height;
- labels against the camera: the cuboid re-projected from the stored ground
  pose, size and camera matches ``cuboid_px``, ``quad_px`` is its footprint,
  ``center_cam_m`` is its centre in the camera frame, ``distance_m`` its norm;
  boxes finite, ordered and inside the image; fractions in [0, 1];
- tracks shards: readable, the tracks config schema; every labelled
  (capture, track) has drone-view rows;
- COCO: ids unique, references resolved, categories the schema's, boxes
  inside images, 8 keypoints with v in {0, 1, 2} and ``num_keypoints`` their
  count, images present and byte-identical to the shards', counts equal to
  the shards';
- splits: the manifest's rule holds (a capture in one split, or frames of
  different splits at least two guard bands apart).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from truebox.generator.emit import projection as P
from truebox.generator.emit.objects import flatten_objects
from truebox.generator.emit.atomic import sha256_file
from truebox.generator.emit.manifest import MANIFEST_NAME, Manifest
from truebox.schemas import coco as C
from truebox.schemas import frames as F
from truebox.schemas import tracks as T

MAX_ROW_GROUP_ROWS = 100
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class Problem:
    """One finding: ``path`` relative to the folder, ``where`` (row, object, id) or empty."""

    path: str
    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}{' ' + self.where if self.where else ''}: {self.message}"


@dataclass
class ValidationReport:
    folder: str
    problems: list[Problem] = field(default_factory=list)
    frames: int = 0
    objects: int = 0
    annotations: int = 0
    tracks_rows: int = 0
    max_reprojection_px: float = 0.0
    truncated: bool = False  # more problems than max_problems were found

    @property
    def ok(self) -> bool:
        return not self.problems

    def text(self) -> str:
        head = (
            f"{self.folder}: {self.frames} frames, {self.objects} objects, {self.annotations} COCO annotations, "
            f"{self.tracks_rows} track rows; max cuboid re-projection error {self.max_reprojection_px:.3g} px"
        )
        if self.ok:
            return head + "\nOK"
        more = " (more not listed)" if self.truncated else ""
        return "\n".join([head, f"{len(self.problems)} problems{more}:"] + [f"  {p}" for p in self.problems])


class _Collector:
    def __init__(self, report: ValidationReport, limit: int):
        self.report = report
        self.limit = limit

    def add(self, path: str, where: str, message: str) -> None:
        if len(self.report.problems) < self.limit:
            self.report.problems.append(Problem(path, where, message))
        else:
            self.report.truncated = True


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from a JPEG's frame header, or None if ``data`` is not a JPEG."""
    if len(data) < 4 or data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker in _SOF:
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return w, h
        i += 2 + length
    return None



def _check_schema(col: _Collector, rel: str, got: pa.Schema, want: pa.Schema) -> bool:
    if got.names != want.names:
        col.add(rel, "", f"columns {got.names} differ from the schema's {want.names}")
        return False
    ok = True
    for g, w in zip(got, want):
        if not g.type.equals(w.type):
            col.add(rel, f"column {g.name}", f"type {g.type} differs from the schema's {w.type}")
            ok = False
    meta = got.metadata or {}
    if b"huggingface" not in meta:
        col.add(rel, "", "no 'huggingface' features in the schema metadata")
    elif json.loads(meta[b"huggingface"]) != json.loads(want.metadata[b"huggingface"]):
        col.add(rel, "", "the 'huggingface' features differ from the schema's")
    return ok


class _FramesChecker:
    """Checks frames shards row group by row group; remembers what COCO and splits need."""

    def __init__(self, col: _Collector, report: ValidationReport, tol_px: float):
        self.col = col
        self.report = report
        self.tol_px = tol_px
        self.lenses: dict[bytes, object] = {}
        self.image_sha: dict[tuple[str, str], tuple[str, int, int]] = {}  # (split, name) -> sha256, w, h
        self.frame_index: dict[str, list[tuple[str, float, str]]] = {}  # capture -> (split, drone_time, where)
        self.tracks_needed: dict[tuple[str, int], tuple[str, str]] = {}
        self.counts: dict[str, tuple[int, int]] = {}  # split -> frames, objects

    def check_shard(self, out: Path, rel: str, split: str, rows_expected: int | None) -> None:
        col = self.col
        try:
            pf = pq.ParquetFile(out / rel)
        except Exception as exc:
            col.add(rel, "", f"not a readable Parquet file ({type(exc).__name__}: {exc})")
            return
        if not _check_schema(col, rel, pf.schema_arrow, F.frames_schema()):
            return
        md = pf.metadata
        if rows_expected is not None and md.num_rows != rows_expected:
            col.add(rel, "", f"{md.num_rows} rows, the manifest says {rows_expected}")
        row0 = 0
        for g in range(md.num_row_groups):
            n = md.row_group(g).num_rows
            if n > MAX_ROW_GROUP_ROWS:
                col.add(rel, f"row group {g}", f"{n} rows, more than {MAX_ROW_GROUP_ROWS}")
            try:
                table = pf.read_row_group(g)
            except Exception as exc:
                col.add(rel, f"row group {g}", f"cannot be read ({type(exc).__name__}: {exc})")
                row0 += n
                continue
            self._check_rows(rel, split, table, row0)
            row0 += n

    def _check_rows(self, rel: str, split: str, table: pa.Table, row0: int) -> None:
        col, rep = self.col, self.report
        n = table.num_rows
        frames, objs = self.counts.get(split, (0, 0))
        img = table.column(F.IMAGE).combine_chunks()
        data = img.field(F.IMAGE_BYTES).to_pylist()
        names = img.field(F.IMAGE_PATH).to_pylist()
        widths = table.column(F.WIDTH).to_pylist()
        heights = table.column(F.HEIGHT).to_pylist()
        caps = table.column(F.CAPTURE_ID).to_pylist()
        fidx = table.column(F.FRAME).to_pylist()
        dtimes = table.column(F.DRONE_TIME_S).to_pylist()
        cams = table.column(F.CAMERA).to_pylist()
        for r in range(n):
            where = f"row {row0 + r}"
            for name, v in ((F.FRAME, fidx[r]), (F.CAPTURE_ID, caps[r]), (F.WIDTH, widths[r]), (F.HEIGHT, heights[r]), (F.CAMERA, cams[r])):
                if v is None:
                    col.add(rel, where, f"{name} is null")
            if None in (widths[r], heights[r], caps[r], cams[r], fidx[r]):
                continue
            size = jpeg_size(data[r] or b"")
            if size is None:
                col.add(rel, where, "image.bytes is not a JPEG")
            elif size != (widths[r], heights[r]):
                col.add(rel, where, f"JPEG is {size[0]}x{size[1]}, the row says {widths[r]}x{heights[r]}")
            if names[r]:
                self.image_sha[(split, names[r])] = (hashlib.sha256(data[r] or b"").hexdigest(), widths[r], heights[r])
            self.frame_index.setdefault(caps[r], []).append((split, dtimes[r] if dtimes[r] is not None else float("nan"), f"{rel} {where}"))
        frames += n
        # -- objects, vectorised ---------------------------------------------------------
        flat = flatten_objects(table)
        parent = flat.parent
        m = len(flat)
        rep.objects += m
        self.counts[split] = (frames, objs + m)
        rep.frames += n
        if m == 0:
            return
        get = flat.fields
        bbox, quad, cub, size, ccam = flat.bbox, flat.quad, flat.cuboid, flat.size, flat.center_cam
        scal = flat.scalars((F.OBJ_X_M, F.OBJ_Y_M, F.OBJ_YAW_RAD, F.OBJ_TRUNCATION, F.OBJ_VISIBLE_FRACTION, F.OBJ_DISTANCE_M))
        occ = get[F.OBJ_OCCLUSION_LEVEL].to_numpy(zero_copy_only=False)
        classes = get[F.OBJ_CLASS].to_pylist()
        tids = get[F.OBJ_TRACK_ID].to_pylist()
        W = np.array([widths[p] or 0 for p in parent], dtype=np.float64)
        H = np.array([heights[p] or 0 for p in parent], dtype=np.float64)

        def bad(mask: np.ndarray, msg) -> None:
            for i in np.flatnonzero(mask).tolist():
                col.add(rel, f"row {row0 + parent[i]} object {i - int(np.searchsorted(parent, parent[i]))}", msg(i) if callable(msg) else msg)

        tol = 0.5
        bad(~np.isfinite(bbox).all(axis=1), "bbox_xyxy is not finite")
        bad((bbox[:, 2] < bbox[:, 0]) | (bbox[:, 3] < bbox[:, 1]), lambda i: f"bbox_xyxy {bbox[i].round(2).tolist()} has x1 < x0 or y1 < y0")
        outside = (bbox[:, 0] < -tol) | (bbox[:, 1] < -tol) | (bbox[:, 2] > W + tol) | (bbox[:, 3] > H + tol)
        bad(outside, lambda i: f"bbox_xyxy {bbox[i].round(2).tolist()} is outside the {int(W[i])}x{int(H[i])} image")
        bad(~np.isfinite(cub).all(axis=(1, 2)), "cuboid_px is not finite")
        bad(~np.isclose(quad, cub[:, :4], atol=1e-3).all(axis=(1, 2)), "quad_px is not the bottom face of cuboid_px")
        for k in (F.OBJ_TRUNCATION, F.OBJ_VISIBLE_FRACTION):
            v = scal[k]
            bad(~((v >= 0) & (v <= 1)), lambda i, k=k: f"{k} = {scal[k][i]} is outside [0, 1]")
        bad(~np.isin(occ, [0, 1, 2, 3]), lambda i: f"occlusion_level = {occ[i]} is not 0..3")
        for i, c in enumerate(classes):
            if c not in C.CATEGORY_IDS:
                col.add(rel, f"row {row0 + parent[i]}", f"class {c!r} is not a category of schemas.coco")
        for i, (p, t) in enumerate(zip(parent.tolist(), tids)):
            if caps[p] is not None and t is not None:
                self.tracks_needed.setdefault((caps[p], int(t)), (rel, f"row {row0 + p}"))
        # -- re-projection through the stored camera ----------------------------------------
        ground = P.cuboid_corners_ground(scal[F.OBJ_X_M], scal[F.OBJ_Y_M], scal[F.OBJ_YAW_RAD], size)
        err = np.full(m, np.nan)
        centre_err = np.full(m, np.nan)
        for p in np.unique(parent).tolist():
            idx = np.flatnonzero(parent == p)
            cam = cams[p]
            if cam is None:
                continue
            R = np.asarray(cam[F.CAMERA_R]).reshape(3, 3)
            t = np.asarray(cam[F.CAMERA_T])
            pts_cam = P.to_camera(ground[idx], R, t)
            proj = self._project(cam, pts_cam)
            err[idx] = np.linalg.norm(proj - cub[idx], axis=-1).max(axis=1)
            centre_err[idx] = np.linalg.norm(pts_cam.mean(axis=1) - ccam[idx], axis=1)
        finite = np.isfinite(err)
        if finite.any():
            rep.max_reprojection_px = max(rep.max_reprojection_px, float(err[finite].max()))
        bad(~finite | (err > self.tol_px), lambda i: f"cuboid_px differs from the cuboid re-projected from x_m, y_m, yaw_rad, size_lwh_m and the camera by {err[i]:.3g} px (tolerance {self.tol_px} px)")
        bad(~(centre_err <= 0.02), lambda i: f"center_cam_m is {centre_err[i]:.3g} m from the re-projected cuboid's centre")
        dist = np.linalg.norm(ccam, axis=1)
        bad(~np.isclose(dist, scal[F.OBJ_DISTANCE_M], rtol=1e-4, atol=1e-3), lambda i: f"distance_m = {scal[F.OBJ_DISTANCE_M][i]:.4g} but |center_cam_m| = {dist[i]:.4g}")

    def _project(self, cam: dict, pts_cam: np.ndarray) -> np.ndarray:
        from truebox.generator.roadside.lens import LensModel

        key = json.dumps([cam[F.CAMERA_K], cam[F.CAMERA_DISTORTION], cam[F.CAMERA_FISHEYE]]).encode()
        lens = self.lenses.get(key)
        if lens is None:
            lens = LensModel(np.asarray(cam[F.CAMERA_K]).reshape(3, 3), np.asarray(cam[F.CAMERA_DISTORTION]), bool(cam[F.CAMERA_FISHEYE]))
            self.lenses[key] = lens
        return lens.project(pts_cam)


def _check_tracks(col: _Collector, report: ValidationReport, out: Path, rel: str, rows_expected: int | None, seen: set) -> None:
    try:
        pf = pq.ParquetFile(out / rel)
    except Exception as exc:
        col.add(rel, "", f"not a readable Parquet file ({type(exc).__name__}: {exc})")
        return
    schema = pf.schema_arrow
    want = F.tracks_shard_schema(T.reference_points_of(schema))
    if not _check_schema(col, rel, schema, want):
        return
    if rows_expected is not None and pf.metadata.num_rows != rows_expected:
        col.add(rel, "", f"{pf.metadata.num_rows} rows, the manifest says {rows_expected}")
    try:
        t = pf.read(columns=[F.CAPTURE_ID, T.TRACK_ID])
    except Exception as exc:
        col.add(rel, "", f"cannot be read ({type(exc).__name__}: {exc})")
        return
    report.tracks_rows += t.num_rows
    seen.update(zip(t.column(F.CAPTURE_ID).to_pylist(), t.column(T.TRACK_ID).to_pylist()))


def _check_coco(col: _Collector, report: ValidationReport, out: Path, rel: str, split: str, fc: _FramesChecker) -> None:
    try:
        d = json.loads((out / rel).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        col.add(rel, "", f"not readable JSON ({exc})")
        return
    for key in ("images", "annotations", "categories"):
        if not isinstance(d.get(key), list):
            col.add(rel, "", f"'{key}' is missing or not a list")
            return
    if d["categories"] != C.coco_categories():
        col.add(rel, "categories", "differ from schemas.coco.coco_categories()")
    cat_ids = {c["id"] for c in C.CATEGORIES}
    images = {}
    for img in d["images"]:
        iid = img.get("id")
        if iid in images:
            col.add(rel, f"image id {iid}", "duplicate image id")
        images[iid] = img
        name = img.get("file_name", "")
        path = out / C.images_dir(split) / name
        want = fc.image_sha.get((split, name))
        if not path.is_file():
            col.add(rel, f"image id {iid}", f"image file {C.images_dir(split)}/{name} is missing")
        elif want is None:
            col.add(rel, f"image id {iid}", f"{name} is not an image of the {split} shards")
        else:
            if sha256_file(path) != want[0]:
                col.add(rel, f"image id {iid}", f"{C.images_dir(split)}/{name} differs from the shard's JPEG bytes")
            if (img.get("width"), img.get("height")) != (want[1], want[2]):
                col.add(rel, f"image id {iid}", f"size {img.get('width')}x{img.get('height')} differs from the shard's {want[1]}x{want[2]}")
    ann_ids = set()
    for ann in d["annotations"]:
        aid = ann.get("id")
        where = f"annotation id {aid}"
        if aid in ann_ids:
            col.add(rel, where, "duplicate annotation id")
        ann_ids.add(aid)
        img = images.get(ann.get("image_id"))
        if img is None:
            col.add(rel, where, f"image_id {ann.get('image_id')} is not an image of this file")
            continue
        if ann.get("category_id") not in cat_ids:
            col.add(rel, where, f"category_id {ann.get('category_id')} is not a category")
        if ann.get("iscrowd") != 0:
            col.add(rel, where, f"iscrowd is {ann.get('iscrowd')!r}, expected 0")
        bb = ann.get("bbox")
        if not (isinstance(bb, list) and len(bb) == 4 and all(isinstance(v, (int, float)) for v in bb)):
            col.add(rel, where, f"bbox {bb!r} is not [x, y, w, h]")
        else:
            x, y, w, h = bb
            if w < 0 or h < 0 or x < -0.5 or y < -0.5 or x + w > img["width"] + 0.5 or y + h > img["height"] + 0.5:
                col.add(rel, where, f"bbox {bb} is not inside the {img['width']}x{img['height']} image")
        kp = ann.get("keypoints")
        if not (isinstance(kp, list) and len(kp) == 3 * C.NUM_KEYPOINTS):
            col.add(rel, where, f"expected {3 * C.NUM_KEYPOINTS} keypoint values ({C.NUM_KEYPOINTS} corners), got {len(kp) if isinstance(kp, list) else kp!r}")
        else:
            vis = kp[2::3]
            if any(v not in (0, 1, 2) for v in vis):
                col.add(rel, where, f"keypoint visibilities {vis} are not all in 0, 1, 2")
            if ann.get("num_keypoints") != sum(1 for v in vis if v > 0):
                col.add(rel, where, f"num_keypoints {ann.get('num_keypoints')} differs from the {sum(1 for v in vis if v > 0)} labelled corners")
    report.annotations += len(d["annotations"])
    frames, objects = fc.counts.get(split, (0, 0))
    if len(d["images"]) != frames:
        col.add(rel, "", f"{len(d['images'])} images, the {split} shards hold {frames} frames")
    if len(d["annotations"]) != objects:
        col.add(rel, "", f"{len(d['annotations'])} annotations, the {split} shards hold {objects} objects")


def _check_splits(col: _Collector, rule: dict, fc: _FramesChecker) -> None:
    kind = rule.get("kind")
    for cap, entries in fc.frame_index.items():
        splits = {s for s, _, _ in entries}
        if kind == "capture" and len(splits) > 1:
            col.add(MANIFEST_NAME, f"capture {cap}", f"frames in several splits {sorted(splits)} under the capture rule")
        if kind == "block" and len(splits) > 1:
            gap = float(rule.get("gap_s", 0.0))
            ordered = sorted(entries, key=lambda e: e[1])
            for a, b in zip(ordered, ordered[1:]):
                if a[0] != b[0] and b[1] - a[1] < 2 * gap - 1e-6:
                    col.add(b[2], f"capture {cap}", f"{a[0]} and {b[0]} frames only {b[1] - a[1]:.3g} s apart (guard band {gap} s)")


def validate_dataset(folder: Path | str, *, reprojection_tol_px: float = 0.5, max_problems: int = 200) -> ValidationReport:
    """Check a dataset folder; returns a report (``report.ok``, ``report.problems``)."""
    out = Path(folder)
    report = ValidationReport(str(out))
    col = _Collector(report, max_problems)
    if not out.is_dir():
        col.add(str(out), "", "is not a folder")
        return report
    try:
        manifest = Manifest.load(out / MANIFEST_NAME)
    except ValueError as exc:
        col.add(MANIFEST_NAME, "", str(exc))
        return report
    if not manifest.complete:
        col.add(MANIFEST_NAME, "", f"status is {manifest.status!r}: the job did not finish (rerun it with the same arguments)")
    listed = {f.path for f in manifest.files}
    for rec in manifest.files:
        p = out / rec.path
        if not p.is_file():
            col.add(rec.path, "", "listed in the manifest but missing")
        elif p.stat().st_size != rec.bytes:
            col.add(rec.path, "", f"{p.stat().st_size} bytes, the manifest says {rec.bytes}")
        elif sha256_file(p) != rec.sha256:
            col.add(rec.path, "", "sha256 differs from the manifest's (file changed or corrupt)")
    for folder_, pattern in (("data", "*.parquet"), ("tracks", "*.parquet"), ("annotations", "*.json")):
        for p in sorted((out / folder_).glob(pattern)):
            if f"{folder_}/{p.name}" not in listed:
                col.add(f"{folder_}/{p.name}", "", "not listed in the manifest")
    fc = _FramesChecker(col, report, reprojection_tol_px)
    seen_tracks: set = set()
    for rec in manifest.files:
        if rec.kind == "frames" and (out / rec.path).is_file():
            fc.check_shard(out, rec.path, rec.split, rec.rows)
        elif rec.kind == "tracks" and (out / rec.path).is_file():
            _check_tracks(col, report, out, rec.path, rec.rows, seen_tracks)
    if any(r.kind == "tracks" for r in manifest.files):
        for (cap, tid), (rel, where) in sorted(fc.tracks_needed.items()):
            if (cap, tid) not in seen_tracks:
                col.add(rel, where, f"track {tid} of capture {cap!r} has no rows in the tracks config")
    for rec in manifest.files:
        if rec.kind == "coco" and (out / rec.path).is_file():
            _check_coco(col, report, out, rec.path, rec.split, fc)
    _check_splits(col, manifest.split_rule, fc)
    for split, counts in manifest.splits.items():
        frames, objects = fc.counts.get(split, (0, 0))
        if (counts.get("frames"), counts.get("objects")) != (frames, objects):
            col.add(MANIFEST_NAME, f"split {split}", f"says {counts.get('frames')} frames / {counts.get('objects')} objects, the shards hold {frames} / {objects}")
    return report
