"""GPS logs: CSV and NMEA 0183 (GGA, RMC, VTG) into one `GpsTrack`, and WGS84 -> local ENU.

CSV: a header row, then one fix per row. Column names are matched without
case, spaces or punctuation, so ``Latitude``, ``lat_deg`` and ``LAT`` all work:

- time (required): ``time_s``, ``time``, ``t``, ``timestamp``, ``utc``, ``gps_time``...
  Numbers are seconds; ISO 8601 strings are converted to seconds (UTC).
- ``lat`` / ``latitude``, ``lon`` / ``lng`` / ``longitude`` (required), degrees.
- altitude (optional): ``alt``, ``alt_m``, ``altitude``, ``height``.
- speed (optional): ``speed_mps`` / ``speed`` (m/s), ``speed_kmh``, ``speed_kn`` / ``speed_knots``.
- course (optional): ``heading_deg`` / ``course_deg`` / ``course`` / ``track``, degrees
  clockwise from true north (the GPS convention); ``heading_rad`` is taken as
  truebox's convention (CCW from east).
- fix quality (optional): ``fix``, ``fix_quality``, ``quality``, ``status``.

NMEA: ``$..GGA`` (time, position, fix quality, altitude), ``$..RMC`` (time,
date, position, speed, course), ``$..VTG`` (course and speed of the epoch
before it). Every sentence's checksum is verified; other sentence types are
ignored. Sentences with the same time stamp form one fix. Without a date (no
RMC) the time is seconds of the UTC day, and a midnight wrap is unrolled.

A bad row raises `GpsFormatError` naming the file, the line and what was
expected; ``on_error="skip"`` skips such rows instead and lists them in
``GpsTrack.skipped``.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from truebox.generator.geometry import wrap_angle

__all__ = ["GpsTrack", "GpsFormatError", "read_gps", "read_gps_csv", "read_nmea", "to_local_enu", "nmea_checksum", "course_to_heading"]

KNOT_MPS = 1852.0 / 3600.0


class GpsFormatError(ValueError):
    """A GPS log that cannot be read; the message names the file and line."""


@dataclass(frozen=True)
class GpsTrack:
    """One receiver's fixes, sorted by time.

    Attributes:
        time_s: ``(n,)`` GPS clock, seconds (UTC epoch seconds when a date is
            known, else as in the file).
        lat_deg, lon_deg: ``(n,)`` WGS84, degrees.
        alt_m: ``(n,)`` ellipsoid/MSL height as logged, metres (NaN if absent).
        speed_mps: ``(n,)`` receiver speed over ground, m/s (NaN if absent).
        heading_rad: ``(n,)`` course over ground in truebox's convention
            (CCW from east, wrapped), NaN if absent.
        fix_quality: ``(n,)`` int, GGA fix quality (1 GPS, 2 DGPS, 4 RTK fixed...;
            -1 unknown).
        source: the file read.
        skipped: ``(line, reason)`` of rows skipped with ``on_error="skip"``.
    """

    time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    fix_quality: np.ndarray
    source: str = ""
    skipped: tuple[tuple[int, str], ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


def course_to_heading(course_deg: np.ndarray) -> np.ndarray:
    """GPS course (degrees clockwise from north) -> heading (radians CCW from east), wrapped."""
    return wrap_angle(np.deg2rad(90.0 - np.asarray(course_deg, float)))


def to_local_enu(track: GpsTrack, origin_lat: float, origin_lon: float, origin_alt: float = 0.0) -> np.ndarray:
    """WGS84 fixes -> ``(n, 2)`` local east, north metres from the origin (pymap3d geodetic2enu).

    The height used is the logged one when present, else the origin's; the
    horizontal position hardly depends on it near the origin.
    """
    import pymap3d

    alt = np.where(np.isfinite(track.alt_m), track.alt_m, origin_alt)
    e, n, _ = pymap3d.geodetic2enu(track.lat_deg, track.lon_deg, alt, origin_lat, origin_lon, origin_alt)
    return np.stack([np.asarray(e, float), np.asarray(n, float)], axis=-1)


def read_gps(path: str | Path, on_error: str = "raise") -> GpsTrack:
    """Read a ``.csv`` / ``.txt`` CSV log or a ``.nmea`` / ``.log`` / ``.gps`` NMEA log.

    The format is decided by the content: a first non-empty line starting with
    ``$`` is NMEA, anything else CSV.
    """
    p = Path(path)
    if not p.is_file():
        raise GpsFormatError(f"{p}: GPS file does not exist")
    with p.open("r", encoding="utf-8", errors="replace") as fh:
        first = next((ln for ln in fh if ln.strip()), "")
    if first.lstrip().startswith("$"):
        return read_nmea(p, on_error)
    return read_gps_csv(p, on_error)


# -- CSV ---------------------------------------------------------------------------

_ALIASES = {
    "time": ("times", "time", "t", "timestamp", "utc", "gpstime", "timeutc", "datetime", "stamp", "epoch", "sec", "seconds"),
    "lat": ("lat", "latdeg", "latitude", "latitudedeg"),
    "lon": ("lon", "londeg", "lng", "long", "longitude", "longitudedeg"),
    "alt": ("alt", "altm", "altitude", "altitudem", "height", "heightm", "h"),
    "speed_mps": ("speedmps", "speed", "speedms", "sog", "vel", "velocity", "groundspeed"),
    "speed_kmh": ("speedkmh", "speedkph", "kmh", "kph"),
    "speed_kn": ("speedkn", "speedknots", "knots", "sogkn", "sogknots"),
    "course_deg": ("headingdeg", "coursedeg", "course", "heading", "track", "cog", "trackdeg", "bearing", "azimuth"),
    "heading_rad": ("headingrad",),
    "fix": ("fix", "fixquality", "quality", "status", "fixtype", "mode"),
}


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.strip().lower())


def _parse_time(text: str) -> float:
    s = text.strip()
    if re.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", s):
        return float(s)
    s = s.replace("Z", "+00:00")
    dt = datetime.fromisoformat(s)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    return dt.timestamp()


def read_gps_csv(path: str | Path, on_error: str = "raise") -> GpsTrack:
    """Read a CSV GPS log (see the module docstring for the accepted column names)."""
    p = Path(path)
    _check_mode(on_error)
    with p.open("r", encoding="utf-8-sig", errors="replace", newline="") as fh:
        sample = fh.read(4096)
        fh.seek(0)
        try:
            dialect = csv.Sniffer().sniff(sample, delimiters=",;\t ")
        except csv.Error:
            dialect = csv.excel
        reader = csv.reader(fh, dialect)
        header = None
        header_line = 0
        for row in reader:
            header_line = reader.line_num
            if row and not row[0].lstrip().startswith("#"):
                header = row
                break
        if header is None:
            raise GpsFormatError(f"{p}: empty GPS CSV (expected a header row with time, lat, lon)")
        cols: dict[str, int] = {}
        for i, name in enumerate(header):
            key = _norm(name)
            for role, names in _ALIASES.items():
                if key in names and role not in cols:
                    cols[role] = i
        missing = [r for r in ("time", "lat", "lon") if r not in cols]
        if missing:
            raise GpsFormatError(
                f"{p}:{header_line}: header {header!r} lacks {', '.join(missing)} "
                "(expected columns such as time_s, lat, lon)"
            )
        rows: list[tuple] = []
        skipped: list[tuple[int, str]] = []
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            try:
                rows.append(_csv_row(row, cols))
            except (ValueError, IndexError) as exc:
                reason = f"{exc}"
                if on_error == "raise":
                    raise GpsFormatError(f"{p}:{line}: bad GPS row {row!r}: {reason}") from None
                skipped.append((line, reason))
    if not rows:
        raise GpsFormatError(f"{p}: no GPS fixes found")
    arr = list(zip(*rows))
    return _make_track(*(np.asarray(a, float) for a in arr[:6]), np.asarray(arr[6], int), str(p), skipped)


def _field(row: list[str], cols: dict[str, int], role: str) -> float:
    if role not in cols:
        return math.nan
    text = row[cols[role]].strip()
    if not text or text.lower() in ("nan", "na", "null", "none"):
        return math.nan
    return float(text)


def _csv_row(row: list[str], cols: dict[str, int]) -> tuple:
    if len(row) <= max(cols.values()):
        raise ValueError(f"expected at least {max(cols.values()) + 1} fields, got {len(row)}")
    try:
        t = _parse_time(row[cols["time"]])
    except ValueError:
        raise ValueError(f"time {row[cols['time']]!r} is neither seconds nor an ISO 8601 time") from None
    lat, lon = _field(row, cols, "lat"), _field(row, cols, "lon")
    if not (math.isfinite(lat) and -90 <= lat <= 90):
        raise ValueError(f"latitude {row[cols['lat']]!r} not in [-90, 90]")
    if not (math.isfinite(lon) and -180 <= lon <= 180):
        raise ValueError(f"longitude {row[cols['lon']]!r} not in [-180, 180]")
    if not math.isfinite(t):
        raise ValueError("time is not finite")
    speed = _field(row, cols, "speed_mps")
    if math.isnan(speed):
        speed = _field(row, cols, "speed_kmh") / 3.6
    if math.isnan(speed):
        speed = _field(row, cols, "speed_kn") * KNOT_MPS
    heading = _field(row, cols, "heading_rad")
    if math.isnan(heading):
        course = _field(row, cols, "course_deg")
        heading = float(course_to_heading(course)) if math.isfinite(course) else math.nan
    fix = -1
    if "fix" in cols and row[cols["fix"]].strip():
        text = row[cols["fix"]].strip()
        try:
            fix = int(float(text))
        except ValueError:
            fix = {"a": 1, "v": 0, "fix": 1, "nofix": 0, "rtk": 4, "float": 5, "dgps": 2, "gps": 1}.get(_norm(text), -1)
    return t, lat, lon, _field(row, cols, "alt"), speed, heading, fix


# -- NMEA --------------------------------------------------------------------------


def nmea_checksum(body: str) -> str:
    """Two-hex-digit XOR checksum of the characters between ``$`` and ``*``."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def _nmea_latlon(value: str, hemi: str, degree_digits: int, what: str) -> float:
    if not value:
        raise ValueError(f"empty {what}")
    v = float(value)
    deg = int(v // 100)
    minutes = v - 100 * deg
    if minutes >= 60 or deg > (90 if degree_digits == 2 else 180):
        raise ValueError(f"{what} {value!r} is not [d]ddmm.mmmm")
    out = deg + minutes / 60.0
    if hemi not in ("N", "S", "E", "W"):
        raise ValueError(f"{what} hemisphere {hemi!r} is not N/S/E/W")
    return -out if hemi in ("S", "W") else out


def _nmea_time(value: str) -> float:
    if len(value) < 6:
        raise ValueError(f"time {value!r} is not hhmmss[.ss]")
    h, m, s = int(value[0:2]), int(value[2:4]), float(value[4:])
    if h > 23 or m > 59 or s >= 61:
        raise ValueError(f"time {value!r} is not hhmmss[.ss]")
    return 3600.0 * h + 60.0 * m + s


def _nmea_date(value: str) -> float:
    if len(value) != 6:
        raise ValueError(f"date {value!r} is not ddmmyy")
    yy = int(value[4:6])
    d = datetime(yy + (1900 if yy >= 80 else 2000), int(value[2:4]), int(value[0:2]), tzinfo=timezone.utc)
    return d.timestamp()


def read_nmea(path: str | Path, on_error: str = "raise") -> GpsTrack:
    """Read GGA / RMC / VTG sentences of an NMEA 0183 log into fixes (checksums verified)."""
    p = Path(path)
    _check_mode(on_error)
    epochs: dict[float, dict] = {}
    order: list[float] = []
    last_key: float | None = None
    skipped: list[tuple[int, str]] = []
    dates: dict[float, float] = {}
    with p.open("r", encoding="ascii", errors="replace") as fh:
        for line_no, raw in enumerate(fh, start=1):
            line = raw.strip()
            if not line:
                continue
            try:
                kind, f = _nmea_fields(line)
                if kind in ("GGA", "RMC"):
                    tod = _nmea_time(f[0])
                    key = tod
                    rec = epochs.get(key)
                    if rec is None:
                        rec = {"lat": math.nan, "lon": math.nan, "alt": math.nan, "speed": math.nan,
                               "course": math.nan, "fix": -1, "line": line_no}  # fmt: skip
                        epochs[key] = rec
                        order.append(key)
                    last_key = key
                    if kind == "GGA":
                        if len(f) < 9:
                            raise ValueError(f"GGA needs at least 9 fields, got {len(f)}")
                        rec["fix"] = int(f[5]) if f[5] else 0
                        if rec["fix"] > 0:
                            rec["lat"] = _nmea_latlon(f[1], f[2], 2, "latitude")
                            rec["lon"] = _nmea_latlon(f[3], f[4], 3, "longitude")
                            rec["alt"] = float(f[8]) if f[8] else math.nan
                    else:
                        if len(f) < 9:
                            raise ValueError(f"RMC needs at least 9 fields, got {len(f)}")
                        valid = f[1] == "A"
                        if valid and math.isnan(rec["lat"]):
                            rec["lat"] = _nmea_latlon(f[2], f[3], 2, "latitude")
                            rec["lon"] = _nmea_latlon(f[4], f[5], 3, "longitude")
                        if valid:
                            rec["speed"] = float(f[6]) * KNOT_MPS if f[6] else math.nan
                            rec["course"] = float(f[7]) if f[7] else math.nan
                            if rec["fix"] < 0:
                                rec["fix"] = 1
                        elif rec["fix"] < 0:
                            rec["fix"] = 0
                        if f[8]:
                            dates[key] = _nmea_date(f[8])
                elif kind == "VTG":
                    if last_key is not None:
                        rec = epochs[last_key]
                        if len(f) < 7:
                            raise ValueError(f"VTG needs at least 7 fields, got {len(f)}")
                        if f[0] and math.isnan(rec["course"]):
                            rec["course"] = float(f[0])
                        if math.isnan(rec["speed"]):
                            if f[6]:
                                rec["speed"] = float(f[6]) / 3.6
                            elif f[4]:
                                rec["speed"] = float(f[4]) * KNOT_MPS
            except (ValueError, IndexError) as exc:
                if on_error == "raise":
                    raise GpsFormatError(f"{p}:{line_no}: bad NMEA sentence {line!r}: {exc}") from None
                skipped.append((line_no, str(exc)))
    if not order:
        raise GpsFormatError(f"{p}: no GGA or RMC sentences found")
    # Seconds of day -> a continuous clock: unroll midnight, then add a date if known.
    tod = np.array(order, float)
    days = np.concatenate([[0], np.cumsum(np.diff(tod) < -43200.0)])
    t = tod + 86400.0 * days
    if dates:
        k0 = next(k for k in order if k in dates)
        i0 = order.index(k0)
        t = t - t[i0] + dates[k0] + tod[i0]
    recs = [epochs[k] for k in order]
    lat = np.array([r["lat"] for r in recs])
    lon = np.array([r["lon"] for r in recs])
    keep = np.isfinite(lat) & np.isfinite(lon)
    if not keep.any():
        raise GpsFormatError(f"{p}: no sentence has a valid fix")
    course = np.array([r["course"] for r in recs])
    return _make_track(
        t[keep], lat[keep], lon[keep], np.array([r["alt"] for r in recs])[keep],
        np.array([r["speed"] for r in recs])[keep],
        np.where(np.isfinite(course), course_to_heading(np.nan_to_num(course)), np.nan)[keep],
        np.array([r["fix"] for r in recs], int)[keep], str(p), skipped,
    )  # fmt: skip


def _nmea_fields(line: str) -> tuple[str, list[str]]:
    if not line.startswith("$"):
        raise ValueError("expected a sentence starting with '$'")
    star = line.rfind("*")
    if star < 0 or len(line) < star + 3:
        raise ValueError("missing '*hh' checksum")
    body, given = line[1:star], line[star + 1 : star + 3].upper()
    want = nmea_checksum(body)
    if given != want:
        raise ValueError(f"checksum {given} does not match {want}")
    parts = body.split(",")
    if len(parts[0]) < 5:
        raise ValueError(f"sentence id {parts[0]!r} is not a talker + type like GPGGA")
    return parts[0][2:5] if not parts[0].startswith("P") else parts[0], parts[1:]


# -- shared ------------------------------------------------------------------------


def _check_mode(on_error: str) -> None:
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")


def _make_track(t, lat, lon, alt, speed, heading, fix, source: str, skipped) -> GpsTrack:
    order = np.argsort(t, kind="stable")
    t = t[order]
    dup = np.flatnonzero(np.diff(t) <= 0)
    if dup.size:
        raise GpsFormatError(f"{source}: repeated GPS time {t[dup[0]]!r} s")
    return GpsTrack(
        time_s=t, lat_deg=lat[order], lon_deg=lon[order], alt_m=alt[order], speed_mps=speed[order],
        heading_rad=heading[order], fix_quality=fix[order], source=source, skipped=tuple(skipped),
    )  # fmt: skip
