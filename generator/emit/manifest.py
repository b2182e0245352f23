"""``manifest.json``: what a dataset folder holds and how it was made.

Specs with their sha256, the seed, versions of truebox and its key
dependencies, the options, the split rule, per-file row counts and sha256, and
split counts. No wall-clock times and no absolute paths, so the same inputs
give the same bytes.

While a job runs the manifest says ``"status": "incomplete"`` and lists only
the files already complete (each renamed into place before it is listed), so
at every instant it is consistent with the folder.
"""

from __future__ import annotations

import json
import platform
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

from truebox.generator.emit.atomic import write_json_atomic

MANIFEST_NAME = "manifest.json"
FORMAT = "truebox-dataset"
FORMAT_VERSION = 1
STATUS_COMPLETE = "complete"
STATUS_INCOMPLETE = "incomplete"
VERSIONED_PACKAGES = ("truebox", "numpy", "scipy", "pyarrow", "opencv-python-headless", "av")


def package_versions() -> dict[str, str | None]:
    """Installed versions of truebox and the packages that shape its output (None if absent)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


@dataclass(frozen=True)
class FileRecord:
    """One file of the dataset: ``path`` relative to the folder, ``kind`` frames | tracks | coco."""

    path: str
    kind: str
    split: str
    rows: int
    bytes: int
    sha256: str


@dataclass(frozen=True)
class CaptureRecord:
    """One capture of the job.

    Attributes:
        capture_id: the spec's name. spec_file: the spec's file name.
        spec_sha256: sha256 of the spec file's bytes. spec: the spec document as written.
        part_key: hash of everything the capture's labelled frames depend on
            (spec, code, options); the cache key of its intermediate files.
        frames: roadside frames labelled; frames_per_split: where they went
            (frames in guard bands are in none). tracks_rows: drone-view rows.
    """

    capture_id: str
    spec_file: str
    spec_sha256: str
    spec: dict
    part_key: str
    frames: int
    frames_per_split: dict[str, int]
    tracks_rows: int


@dataclass(frozen=True)
class Manifest:
    job_key: str
    status: str
    seed: int
    versions: dict
    options: dict
    split_rule: dict
    captures: tuple[CaptureRecord, ...] = ()
    files: tuple[FileRecord, ...] = ()
    splits: dict = field(default_factory=dict)  # split -> {frames, objects, tracks_rows, shards}
    format: str = FORMAT
    format_version: int = FORMAT_VERSION

    @property
    def complete(self) -> bool:
        return self.status == STATUS_COMPLETE

    def file(self, path: str) -> FileRecord | None:
        return next((f for f in self.files if f.path == path), None)

    def to_dict(self) -> dict:
        d = asdict(self)
        head = {"format": d.pop("format"), "format_version": d.pop("format_version")}
        return {**head, **d}

    @classmethod
    def from_dict(cls, d: dict, source: str = MANIFEST_NAME) -> "Manifest":
        try:
            if d.get("format") != FORMAT:
                raise ValueError(f"format is {d.get('format')!r}, expected {FORMAT!r}")
            return cls(
                job_key=d["job_key"], status=d["status"], seed=int(d["seed"]), versions=d["versions"],
                options=d["options"], split_rule=d["split_rule"],
                captures=tuple(CaptureRecord(**c) for c in d["captures"]),
                files=tuple(FileRecord(**f) for f in d["files"]),
                splits=d["splits"], format=d["format"], format_version=int(d["format_version"]),
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: not a truebox manifest ({type(exc).__name__}: {exc})") from exc

    @classmethod
    def load(cls, path: Path | str) -> "Manifest":
        path = Path(path)
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: cannot read the manifest: {exc}") from exc
        return cls.from_dict(raw, str(path))

    def write(self, path: Path | str) -> None:
        write_json_atomic(path, self.to_dict())
