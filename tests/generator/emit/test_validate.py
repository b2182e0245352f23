import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from truebox.generator.cli import main
from truebox.generator.emit import shards as S
from truebox.generator.emit.atomic import sha256_file
from truebox.generator.emit.manifest import Manifest
from truebox.generator.emit.validate import jpeg_size, validate_dataset
from truebox.schemas import frames as F


def _rewrite_manifest_hash(out, rel):
    m = Manifest.load(out / "manifest.json")
    files = tuple(
        type(f)(f.path, f.kind, f.split, f.rows, (out / rel).stat().st_size, sha256_file(out / rel)) if f.path == rel else f
        for f in m.files
    )
    type(m)(**{**m.__dict__, "files": files}).write(out / "manifest.json")


def _shard(out, split, k=0):
    return f"data/{sorted(p.name for p in (out / 'data').glob(f'{split}-*.parquet'))[k]}"


def test_a_generated_dataset_passes(dataset, capsys):
    report = validate_dataset(dataset)
    assert report.ok, report.text()
    assert report.frames > 0 and report.objects == report.annotations
    assert report.max_reprojection_px < 0.01
    assert main(["validate", str(dataset)]) == 0
    assert "OK" in capsys.readouterr().out


def test_a_corrupt_shard_is_named(dataset_copy, capsys):
    rel = _shard(dataset_copy, "train", 1)
    raw = bytearray((dataset_copy / rel).read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 64] = b"\x00" * 64
    (dataset_copy / rel).write_bytes(bytes(raw))
    report = validate_dataset(dataset_copy)
    assert any(p.path == rel and "sha256 differs" in p.message for p in report.problems)
    assert main(["validate", str(dataset_copy)]) == 1
    assert rel in capsys.readouterr().out


def test_labels_inconsistent_with_the_camera_are_found_by_row(dataset_copy):
    rel = _shard(dataset_copy, "test")
    rows = pq.read_table(dataset_copy / rel).to_pylist()
    target = next(i for i, r in enumerate(rows) if r[F.OBJECTS])
    obj = rows[target][F.OBJECTS][0]
    obj[F.OBJ_CUBOID_PX] = [[x + 3.0, y] for x, y in obj[F.OBJ_CUBOID_PX]]  # 3 px off, quad left alone
    with S.ShardWriter(dataset_copy / rel, F.frames_schema()) as w:
        w.write(pa.Table.from_pylist(rows, schema=F.frames_schema()))
    _rewrite_manifest_hash(dataset_copy, rel)
    msgs = [str(p) for p in validate_dataset(dataset_copy).problems]
    assert any(m.startswith(f"{rel} row {target} object 0: cuboid_px differs") and "by 3 px" in m for m in msgs), msgs
    assert any(m.startswith(f"{rel} row {target} object 0: quad_px is not the bottom face") for m in msgs), msgs


def test_coco_problems_are_named_by_annotation(dataset_copy):
    rel = "annotations/instances_train.json"
    coco = json.loads((dataset_copy / rel).read_text())
    coco["annotations"][1]["bbox"][2] = 10_000.0
    coco["annotations"][2]["keypoints"] = coco["annotations"][2]["keypoints"][:-3]
    coco["annotations"][3]["id"] = coco["annotations"][4]["id"]
    (dataset_copy / rel).write_text(json.dumps(coco))
    _rewrite_manifest_hash(dataset_copy, rel)
    msgs = [str(p) for p in validate_dataset(dataset_copy).problems]
    assert any(m.startswith(f"{rel} annotation id 2: bbox") and "not inside" in m for m in msgs), msgs
    assert any("annotation id 3: expected 24 keypoint values" in m for m in msgs), msgs
    assert any("duplicate annotation id" in m for m in msgs), msgs


def test_missing_image_and_unlisted_shard(dataset_copy):
    img = sorted((dataset_copy / "images" / "train").glob("*.jpg"))[0]
    img.unlink()
    (dataset_copy / "data" / "train-09999-of-09999.parquet").write_bytes(b"PAR1")
    msgs = [str(p) for p in validate_dataset(dataset_copy).problems]
    assert any(f"image file images/train/{img.name} is missing" in m for m in msgs), msgs
    assert any(m.startswith("data/train-09999-of-09999.parquet: not listed in the manifest") for m in msgs), msgs


def test_split_leakage_is_found(dataset_copy):
    m = Manifest.load(dataset_copy / "manifest.json")
    rule = {**m.split_rule, "kind": "capture"}  # claim whole captures: the block split then leaks
    type(m)(**{**m.__dict__, "split_rule": rule}).write(dataset_copy / "manifest.json")
    msgs = [str(p) for p in validate_dataset(dataset_copy).problems]
    assert any("capture cap0: frames in several splits ['test', 'train']" in s for s in msgs), msgs


def test_not_a_dataset(tmp_path):
    report = validate_dataset(tmp_path)
    assert not report.ok and report.problems[0].path == "manifest.json"


def test_jpeg_size_reads_the_frame_header():
    cv2 = pytest.importorskip("cv2")
    ok, buf = cv2.imencode(".jpg", np.zeros((31, 47, 3), np.uint8))
    assert jpeg_size(buf.tobytes()) == (47, 31)
    assert jpeg_size(b"not a jpeg") is None
