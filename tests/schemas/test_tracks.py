"""The tracks table schema: required names, reference-point columns, units in metadata."""

from __future__ import annotations

import pytest

from truebox.schemas import tracks


def test_required_columns_and_point_columns() -> None:
    schema = tracks.tracks_schema(["T", "R"])
    for name in tracks.REQUIRED_COLUMNS:
        assert name in schema.names
    for p in ("T", "R"):
        for c in ("x_m", "y_m", "speed_mps", "v_lat_mps", "heading_rad", "slip_rad"):
            assert f"{p}_{c}" in schema.names
    assert tracks.reference_points_of(schema) == ["T", "R"]
    assert schema.field("T_speed_mps").metadata[b"unit"] == b"m/s"
    assert schema.field("yaw_rad").metadata[b"unit"] == b"rad"
    assert schema.field(tracks.CORNERS_PX).type.list_size == 8


def test_point_names_must_be_identifiers() -> None:
    with pytest.raises(ValueError, match="identifier"):
        tracks.point_column("T 1", "x_m")
