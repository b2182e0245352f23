"""The report of an extraction: the paper's figures per track, trajectories, GPS, summary JSON + Markdown."""

from truebox.generator.report.build import ReportInputs, build_report, reference_offsets_from_table
from truebox.generator.report.summary import is_standing, summarize_tracks, summary_markdown, track_arrays

__all__ = [
    "ReportInputs",
    "build_report",
    "reference_offsets_from_table",
    "is_standing",
    "summarize_tracks",
    "summary_markdown",
    "track_arrays",
]
