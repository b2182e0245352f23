"""GPS log parsing (NMEA 0183, CSV) and the WGS84 -> local ENU conversion."""

from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np
import pytest

from truebox.generator.gps import GpsFormatError, GpsTrack, read_gps, to_local_enu

# The textbook sentences (their checksums are the published ones).
GGA = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
RMC = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"


def xor_checksum(body: str) -> str:
    value = 0
    for ch in body.encode("ascii"):
        value ^= ch
    return f"{value:02X}"


def sentence(body: str) -> str:
    return f"${body}*{xor_checksum(body)}"


def test_textbook_gga_and_rmc_form_one_fix(tmp_path) -> None:
    p = tmp_path / "log.nmea"
    p.write_text("\n".join([GGA, RMC, sentence("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1")]) + "\n")
    tr = read_gps(p)
    assert len(tr) == 1
    assert tr.lat_deg[0] == pytest.approx(48 + 7.038 / 60, abs=1e-9)
    assert tr.lon_deg[0] == pytest.approx(11 + 31.0 / 60, abs=1e-9)
    assert tr.alt_m[0] == pytest.approx(545.4)
    assert tr.fix_quality[0] == 1
    assert tr.speed_mps[0] == pytest.approx(22.4 * 1852 / 3600)
    assert tr.heading_rad[0] == pytest.approx(math.radians(90 - 84.4))
    want = datetime(1994, 3, 23, 12, 35, 19, tzinfo=timezone.utc).timestamp()
    assert tr.time_s[0] == pytest.approx(want)


def test_vtg_fills_speed_and_course_and_southern_western_hemispheres(tmp_path) -> None:
    lines = []
    for i in range(3):
        hhmmss = f"2359{58 + i if 58 + i < 60 else 0:02d}.50" if i < 2 else "000000.50"
        lines.append(sentence(f"GNGGA,{hhmmss},3351.{i:03d},S,15112.500,W,4,12,0.6,20.0,M,0,M,,"))
        lines.append(sentence("GNVTG,270.0,T,,M,10.0,N,18.52,K,A"))
    p = tmp_path / "south.nmea"
    p.write_text("\n".join(lines))
    tr = read_gps(p)
    assert len(tr) == 3
    assert np.all(tr.lat_deg < -33.8) and np.all(tr.lon_deg < -151.2)
    np.testing.assert_allclose(np.diff(tr.time_s), 1.0)  # midnight unrolled, no date known
    np.testing.assert_allclose(tr.speed_mps, 18.52 / 3.6)
    np.testing.assert_allclose(np.abs(tr.heading_rad), math.pi)  # course west
    assert (tr.fix_quality == 4).all()


def test_bad_checksum_names_the_line(tmp_path) -> None:
    p = tmp_path / "bad.nmea"
    bad = GGA[:-2] + "00"
    p.write_text("\n".join([RMC, "", bad]))
    with pytest.raises(GpsFormatError, match=r"bad\.nmea:3: .*checksum 00 does not match 47"):
        read_gps(p)
    tr = read_gps(p, on_error="skip")
    assert len(tr) == 1 and tr.skipped[0][0] == 3


def test_malformed_nmea_field_names_the_line(tmp_path) -> None:
    p = tmp_path / "field.nmea"
    p.write_text("\n".join([GGA, sentence("GPGGA,123520,48X7.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")]))
    with pytest.raises(GpsFormatError, match=r"field\.nmea:2: bad NMEA sentence"):
        read_gps(p)


def test_csv_with_common_headers_units_and_iso_times(tmp_path) -> None:
    p = tmp_path / "log.csv"
    p.write_text(
        "Timestamp,Latitude,Longitude,Speed (km/h),Course,Fix\n"
        "2024-05-01T10:00:00.0Z,42.2995,-83.6985,36.0,0.0,4\n"
        "2024-05-01T10:00:00.1Z,42.29951,-83.6985,36.0,90.0,4\n"
    )
    tr = read_gps(p)
    assert len(tr) == 2
    np.testing.assert_allclose(np.diff(tr.time_s), 0.1, atol=1e-6)
    np.testing.assert_allclose(tr.speed_mps, 10.0)
    np.testing.assert_allclose(tr.heading_rad, [math.pi / 2, 0.0], atol=1e-12)  # north, east
    assert list(tr.fix_quality) == [4, 4]


def test_csv_bad_row_names_the_line_and_column_problem(tmp_path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("time_s,lat,lon\n0.0,42.0,-83.0\n0.1,abc,-83.0\n0.2,42.0,-83.0\n")
    with pytest.raises(GpsFormatError, match=r"bad\.csv:3: bad GPS row"):
        read_gps(p)
    assert len(read_gps(p, on_error="skip")) == 2
    q = tmp_path / "nolat.csv"
    q.write_text("time,x,y\n0,1,2\n")
    with pytest.raises(GpsFormatError, match=r"nolat\.csv:1: .*lacks lat, lon"):
        read_gps(q)


def _radii(lat_deg: float) -> tuple[float, float]:
    """WGS84 meridional and prime-vertical radii of curvature, metres."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s2 = math.sin(math.radians(lat_deg)) ** 2
    n = a / math.sqrt(1 - e2 * s2)
    m = a * (1 - e2) / (1 - e2 * s2) ** 1.5
    return m, n


def test_enu_against_the_ellipsoid_radii() -> None:
    lat0, lon0 = 42.2995, -83.6985
    d = 1e-3
    tr = GpsTrack(
        time_s=np.arange(3.0), lat_deg=np.array([lat0, lat0 + d, lat0]), lon_deg=np.array([lon0, lon0, lon0 + d]),
        alt_m=np.full(3, np.nan), speed_mps=np.full(3, np.nan), heading_rad=np.full(3, np.nan), fix_quality=np.ones(3, int),
    )  # fmt: skip
    xy = to_local_enu(tr, lat0, lon0)
    m, n = _radii(lat0)
    np.testing.assert_allclose(xy[0], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(xy[1], [0.0, m * math.radians(d)], atol=0.01)
    np.testing.assert_allclose(xy[2], [n * math.cos(math.radians(lat0)) * math.radians(d), 0.0], atol=0.01)
