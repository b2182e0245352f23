"""GPS logs (CSV, NMEA 0183) against drone kinematics: parse, convert to the local frame, align, compare."""

from truebox.generator.gps.compare import (
    GpsComparison,
    compare_gps,
    estimate_clock_offset,
    gps_speed,
    low_pass,
    track_at_point,
)
from truebox.generator.gps.io import GpsFormatError, GpsTrack, read_gps, read_gps_csv, read_nmea, to_local_enu
from truebox.generator.gps.simulate import SimulatedGps, simulate_gps_log, write_gps_csv

__all__ = [
    "GpsComparison",
    "compare_gps",
    "estimate_clock_offset",
    "gps_speed",
    "low_pass",
    "track_at_point",
    "GpsFormatError",
    "GpsTrack",
    "read_gps",
    "read_gps_csv",
    "read_nmea",
    "to_local_enu",
    "SimulatedGps",
    "simulate_gps_log",
    "write_gps_csv",
]
