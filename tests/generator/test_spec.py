"""Capture spec v1: parsing, every error case with its message, and agreement with the JSON Schema."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from truebox.generator.spec import SpecError, load_spec, parse_spec, spec_hash

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "schemas" / "capture_spec.schema.json"


def _doc() -> dict:
    return {
        "name": "unit",
        "fps": 60,
        "drone": {"video": "drone.mp4", "background": "background.png", "roi": [0, 0, 640, 360]},
        "ground": {"control_points": [[0, 0, 0, 0], [640, 0, 20, 0], [640, 360, 20, -11], [0, 360, 0, -11]]},
        "vehicles": {"reference_points": {"T": 3.49, "R": -2.21}, "classes": {"truck": {"height_m": 3.5}}},
        "roadside": {
            "video": "roadside.mp4",
            "image_size": [1280, 720],
            "intrinsics": {"fx": 998.4, "fy": 998.4, "cx": 647.0, "cy": 355.0},
            "distortion": [-0.1, 0.01, 0.0, 0.0, 0.0],
            "correspondences": [[10, 10, 100, 500], [600, 10, 1100, 500], [600, 350, 900, 300], [10, 350, 300, 300]],
            "time_offset_s": 0.25,
        },
        "gps": {"file": "gps.csv", "point": "T", "origin": {"lat": 42.2995, "lon": -83.6985}},
        "kinematics": {"smoother": "moving_average", "window": 21, "causal": False},
    }


@pytest.fixture()
def capture_dir(tmp_path: Path) -> Path:
    for name in ("drone.mp4", "background.png", "roadside.mp4", "gps.csv"):
        (tmp_path / name).write_bytes(b"x")
    return tmp_path


def _write(dir_: Path, doc: dict, name: str = "capture.json") -> Path:
    path = dir_ / name
    path.write_text(json.dumps(doc) if name.endswith(".json") else yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("name", ["capture.json", "capture.yaml"])
def test_parses_json_and_yaml_into_typed_frozen_objects(capture_dir: Path, name: str) -> None:
    spec = load_spec(_write(capture_dir, _doc(), name))
    assert spec.name == "unit" and spec.fps == 60.0
    assert spec.drone.video == capture_dir / "drone.mp4"  # resolved relative to the spec file
    assert spec.drone.roi == (0, 0, 640, 360)
    assert spec.ground.control_points.shape == (4, 4)
    assert spec.vehicles.reference_points == {"T": 3.49, "R": -2.21}
    assert spec.vehicles.classes["truck"].height_m == 3.5
    assert spec.vehicles.classes["car"].height_m == 1.5  # defaults kept for classes not named
    assert spec.roadside.image_size == (1280, 720)
    np.testing.assert_allclose(spec.roadside.K, [[998.4, 0, 647.0], [0, 998.4, 355.0], [0, 0, 1]])
    assert spec.gps.point == "T" and spec.gps.origin_lat == pytest.approx(42.2995)
    with pytest.raises(AttributeError):
        spec.name = "other"  # frozen


def test_background_median_and_scale_ground(capture_dir: Path) -> None:
    doc = _doc()
    doc["drone"]["background"] = "median"
    doc["ground"] = {"px_per_m": 28.0, "origin_px": [0, 0]}
    spec = load_spec(_write(capture_dir, doc))
    assert spec.drone.background_is_median
    gm = spec.ground.ground_map()
    np.testing.assert_allclose(gm.to_ground([[28.0, 56.0]]), [[1.0, -2.0]])


def _mutate(path: str, value, delete: bool = False):
    def apply(doc: dict) -> dict:
        doc = copy.deepcopy(doc)
        keys = path.split(".")
        node = doc
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if delete:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
        return doc

    return apply


BAD_CASES = [
    ("wrong type", _mutate("fps", "sixty"), "fps", "expected a finite number"),
    ("missing required key", _mutate("drone.video", None, delete=True), "drone.video", "required key is missing"),
    ("unknown key", _mutate("drone.colour", True), "drone.colour", "unknown key"),
    ("unknown top key", _mutate("vehicle", {}), "vehicle", "unknown key"),
    ("too few control points", _mutate("ground.control_points", [[0, 0, 0, 0]] * 3), "ground.control_points", "at least 4 rows"),
    ("bad control point row", _mutate("ground.control_points.2", [1, 2, 3]), "ground.control_points[2]", "row of 4 numbers"),
    (
        "too few correspondences",
        _mutate("roadside.correspondences", [[1, 1, 1, 1]] * 3),
        "roadside.correspondences",
        "at least 4 rows",
    ),
    (
        "correspondence off image",
        _mutate("roadside.correspondences.3", [10, 350, 1500, 300]),
        "roadside.correspondences[3]",
        "outside the 1280x720 image",
    ),
    ("bad smoother", _mutate("kinematics.smoother", "kalman"), "kinematics.smoother", "expected one of"),
    ("gps point unknown", _mutate("gps.point", "Q"), "gps.point", "reference_points"),
    ("latitude range", _mutate("gps.origin.lat", 123.0), "gps.origin.lat", "latitude"),
    ("negative window", _mutate("kinematics.window", 0), "kinematics.window", ">= 1"),
]


@pytest.mark.parametrize("label,mutate,key,message", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_each_error_names_file_key_and_expectation(capture_dir: Path, label, mutate, key, message) -> None:
    path = _write(capture_dir, mutate(_doc()))
    with pytest.raises(SpecError) as info:
        load_spec(path)
    text = str(info.value)
    assert str(path) in text
    assert f"{key}:" in text and message in text, text


def test_missing_video_names_the_path(capture_dir: Path) -> None:
    (capture_dir / "drone.mp4").unlink()
    path = _write(capture_dir, _doc())
    with pytest.raises(SpecError, match=r"drone\.video: file does not exist: .*drone\.mp4"):
        load_spec(path)


def test_all_problems_reported_together(capture_dir: Path) -> None:
    doc = _mutate("fps", -1)(_mutate("drone.colour", 1)(_doc()))
    with pytest.raises(SpecError) as info:
        load_spec(_write(capture_dir, doc))
    assert len(info.value.problems) == 2


def test_unparseable_file(tmp_path: Path) -> None:
    path = tmp_path / "capture.json"
    path.write_text("{not json")
    with pytest.raises(SpecError, match="cannot parse"):
        load_spec(path)


def test_spec_hash_changes_with_content(capture_dir: Path) -> None:
    a = spec_hash(_write(capture_dir, _doc(), "a.json"))
    doc = _doc()
    doc["name"] = "other"
    assert a != spec_hash(_write(capture_dir, doc, "b.json"))


# -- loader and JSON Schema agree -------------------------------------------------

AGREEMENT_DOCS = [("valid", lambda d: d)] + [(c[0], c[1]) for c in BAD_CASES if c[0] not in ("gps point unknown", "correspondence off image")]
AGREEMENT_DOCS += [
    ("median background", _mutate("drone.background", "median")),
    ("scale ground", _mutate("ground", {"px_per_m": 27.5})),
    ("no ground mapping", _mutate("ground", {"origin_px": [0, 0]})),
    ("distortion of 8", _mutate("roadside.distortion", [0.1] * 8)),
    ("distortion of 6", _mutate("roadside.distortion", [0.1] * 6)),
    ("roi negative", _mutate("drone.roi", [-1, 0, 10, 10])),
    ("ref point named C", _mutate("vehicles.reference_points", {"C": 1.0})),
    ("class field unknown", _mutate("vehicles.classes", {"car": {"colour": 1}})),
    ("no roadside", _mutate("roadside", None, delete=True)),
    ("intrinsics missing fy", _mutate("roadside.intrinsics", {"fx": 1.0, "cx": 0, "cy": 0})),
    ("seed", _mutate("seed", 7)),
    ("negative seed", _mutate("seed", -7)),
    ("rts noise", _mutate("kinematics", {"smoother": "rts", "rts_jerk_psd": 0.5})),
    ("rts noise negative", _mutate("kinematics", {"smoother": "rts", "rts_yaw_noise_rad": -1.0})),
]


@pytest.mark.parametrize("label,mutate", AGREEMENT_DOCS, ids=[d[0] for d in AGREEMENT_DOCS])
def test_loader_and_json_schema_agree(label, mutate) -> None:
    schema = json.loads(SCHEMA_PATH.read_text())
    doc = mutate(_doc())
    schema_ok = jsonschema.Draft202012Validator(schema).is_valid(doc)
    try:
        parse_spec(doc, "/nonexistent/capture.json", check_files=False)
        loader_ok = True
    except SpecError:
        loader_ok = False
    assert loader_ok == schema_ok, f"{label}: loader {'accepts' if loader_ok else 'rejects'}, schema disagrees"


def test_json_schema_is_itself_valid() -> None:
    jsonschema.Draft202012Validator.check_schema(json.loads(SCHEMA_PATH.read_text()))


def test_json_schema_lists_every_field_of_the_config_objects() -> None:
    """Keys the loader accepts (the config dataclasses' fields) are the schema's properties."""
    from dataclasses import fields

    from truebox.generator.spec import KinematicsSpec, VehicleClass

    props = json.loads(SCHEMA_PATH.read_text())["properties"]
    assert {f.name for f in fields(KinematicsSpec)} == set(props["kinematics"]["properties"])
    classes = props["vehicles"]["properties"]["classes"]["additionalProperties"]["properties"]
    assert {f.name for f in fields(VehicleClass)} == set(classes)
    for key in props["kinematics"]["properties"]:
        value = {"smoother": "rts", "causal": True}.get(key, 1)
        doc = _mutate("kinematics", {key: value})(_doc())
        parse_spec(doc, "/nonexistent/capture.json", check_files=False)
