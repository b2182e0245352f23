from pathlib import Path

import pyarrow as pa

from truebox.schemas import doc
from truebox.schemas import frames as F


def test_schema_document_is_up_to_date():
    path = Path(__file__).resolve().parents[2] / "docs" / "SCHEMA.md"
    assert path.read_text(encoding="utf-8") == doc.schema_markdown(), "run: python -m truebox.schemas.doc"


def test_document_lists_every_column_with_its_unit():
    text = doc.schema_markdown()
    for name, (_, unit, _) in F.OBJECT_COLUMNS.items():
        assert f"| `objects[].{name}` |" in text
    assert "| `objects[].cuboid_px` | float32[8, 2] | px |" in text
    assert "| `objects[].speed_mps` | float32 | m/s |" in text


def test_type_names():
    assert doc.type_name(pa.list_(pa.list_(pa.float32(), 2), 4)) == "float32[4, 2]"
    assert doc.type_name(pa.list_(pa.float64())) == "list<float64>"


def test_check_mode(tmp_path):
    p = tmp_path / "S.md"
    assert doc.main([str(p), "--check"]) == 1
    assert doc.main([str(p)]) == 0 and doc.main([str(p), "--check"]) == 0
