import json

import pyarrow as pa
import pytest

from truebox.schemas import frames as F
from truebox.schemas import tracks as T


def test_frames_schema_declares_image_feature_and_fixed_shapes():
    s = F.frames_schema()
    feats = json.loads(s.metadata[b"huggingface"])["info"]["features"]
    assert feats[F.IMAGE] == {"_type": "Image"}
    assert set(feats) == set(s.names)
    obj = s.field(F.OBJECTS).type.value_type
    assert obj.field(F.OBJ_QUAD_PX).type == pa.list_(pa.list_(pa.float32(), 2), 4)
    assert obj.field(F.OBJ_CUBOID_PX).type == pa.list_(pa.list_(pa.float32(), 2), 8)
    assert obj.field(F.OBJ_BBOX_XYXY).type == pa.list_(pa.float32(), 4)
    # lists of structs use the [{...}] notation, fixed lists carry their length
    assert isinstance(feats[F.OBJECTS], list)
    assert feats[F.OBJECTS][0][F.OBJ_QUAD_PX]["length"] == 4
    assert feats[F.OBJECTS][0][F.OBJ_QUAD_PX]["feature"]["length"] == 2


def test_datasets_reads_the_features_back():
    datasets = pytest.importorskip("datasets")
    s = F.frames_schema()
    feats = datasets.Features.from_arrow_schema(s)
    assert isinstance(feats[F.IMAGE], datasets.Image)
    assert feats.arrow_schema.remove_metadata().equals(s.remove_metadata())


def test_tracks_shard_schema_prefixes_capture_id():
    s = F.tracks_shard_schema(["T"])
    assert s.names[0] == F.CAPTURE_ID
    assert s.names[1:] == T.tracks_schema(["T"]).names
    assert s.metadata[b"truebox.table"] == b"tracks"


def test_hf_feature_rejects_unknown_types():
    with pytest.raises(TypeError, match="no datasets feature"):
        F.hf_feature(pa.time64("us"))
