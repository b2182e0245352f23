"""``generate``: capture specs -> a dataset folder, resumable and deterministic.

Two phases:

1. **Parts** (one per capture, run in parallel on the local or the Ray backend):
   extract the drone tracks (or reuse the cached extraction, keyed by the spec's
   sha256 and the extraction code's hash), calibrate the roadside camera,
   label every roadside frame inside the drone's time span, encode the frames
   as JPEG once, and write ``{cache}/parts/{capture_id}-{key}/``: frames and
   tracks Parquet, the capture's COCO images and annotations (``coco.json``),
   the JPEG files, and ``done.json``, written last. A part whose ``done.json``
   matches its key and whose files match their sha256 is reused as is.
2. **Assembly** (in this process): assign frames to splits, cut each split
   into shards, stream the parts' row groups into ``data/`` and ``tracks/``,
   hard-link (or copy) the parts' JPEG files into ``images/{split}/``, merge
   and renumber the parts' COCO annotations per split, write the dataset card
   and the manifest. Each file is renamed into place when
   complete and then listed in the (incomplete) manifest; a rerun with the same
   arguments skips every listed file whose sha256 still matches.

Output layout::

    DIR/README.md                               dataset card (configs: frames, tracks)
    DIR/manifest.json
    DIR/data/{split}-{i:05d}-of-{n:05d}.parquet frames (schemas.frames)
    DIR/tracks/{split}-{i:05d}-of-{n:05d}.parquet drone-view tracks
    DIR/annotations/instances_{split}.json      COCO
    DIR/images/{split}/{capture_id}_{frame:06d}.jpg
    DIR/.cache/                                 parts and extractions (safe to delete)

Determinism: captures in capture_id order, frames in frame order, pinned
Parquet writer options, no times or absolute paths in any file.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from truebox.generator.emit import shards as S
from truebox.generator.emit.atomic import (
    remove_stale_temporaries,
    sha256_file,
    write_bytes_atomic,
    write_json_atomic,
)
from truebox.generator.emit.coco import CocoWriter
from truebox.generator.emit.manifest import (
    MANIFEST_NAME,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    CaptureRecord,
    FileRecord,
    Manifest,
    package_versions,
)
from truebox.generator.emit.splits import SplitRule, parse_split_rule
from truebox.schemas import coco as C
from truebox.schemas import frames as F

DEFAULT_LABELLER = "truebox.generator.emit.job:label_capture"
SOURCES = ("extract", "truth")
BACKENDS = ("local", "ray")
CACHE_DIR = ".cache"
PART_DONE = "done.json"
PART_COCO = "coco.json"  # the capture's COCO images and annotations, ids local to the part
PART_IMAGES = "images"  # the capture's JPEG files, linked (or copied) into images/{split}/
TRACKS_ROW_GROUP_ROWS = 10_000
TRACKS_SHARD_ROWS = 1_000_000


class GenerateError(RuntimeError):
    """A job that could not finish; the message names each failing capture and why."""


# -- options and per-capture data ------------------------------------------------------


@dataclass(frozen=True)
class GenerateOptions:
    """Settings of a job (all recorded in the manifest).

    Attributes:
        jpeg_quality: 1..100, OpenCV's libjpeg quality.
        max_shard_rows: frames per shard at most.
        max_shard_mb: a frames shard closes before it passes this size (JPEG bytes), MiB.
        row_group_rows: frames per Parquet row group (random access granularity), <= 100.
        source: ``extract`` (run the drone pipeline on the video) or ``truth``
            (a synthetic capture's exact ``truth`` tracks).
        seed: mixed into the split assignment.
        labeller: ``module:function`` with ``(spec, cache_dir, source) -> LabelledCapture``;
            the default runs extraction, calibration and roadside labelling.
    """

    jpeg_quality: int = 90
    max_shard_rows: int = 5000
    max_shard_mb: float = 500.0
    row_group_rows: int = S.ROW_GROUP_ROWS
    source: str = "extract"
    seed: int = 0
    labeller: str = DEFAULT_LABELLER

    def __post_init__(self) -> None:
        if not (1 <= int(self.jpeg_quality) <= 100):
            raise ValueError(f"jpeg_quality: expected 1..100, got {self.jpeg_quality}")
        if self.max_shard_rows < 1 or self.max_shard_mb <= 0:
            raise ValueError(f"shard limits must be positive, got rows={self.max_shard_rows}, mb={self.max_shard_mb}")
        if not (1 <= self.row_group_rows <= 100):
            raise ValueError(f"row_group_rows: expected 1..100, got {self.row_group_rows}")
        if self.source not in SOURCES:
            raise ValueError(f"source: expected one of {', '.join(SOURCES)}, got {self.source!r}")
        if ":" not in self.labeller:
            raise ValueError(f"labeller: expected 'module:function', got {self.labeller!r}")


@dataclass(frozen=True)
class LabelledFrame:
    """One roadside frame and its labels.

    Attributes:
        index: frame index in the roadside video; time_s: its PTS time (roadside clock);
        drone_time_s: the same instant on the drone clock;
        image: ``(H, W, 3)`` uint8 BGR; labels: a ``roadside.FrameLabels``.
    """

    index: int
    time_s: float
    drone_time_s: float
    image: np.ndarray
    labels: Any


@dataclass(frozen=True)
class LabelledCapture:
    """What the labeller hands the writer for one capture.

    Attributes:
        capture_id: the spec's name. camera: the roadside camera.
        tracks: the drone-view tracks table (``schemas.tracks`` columns).
        reference_points: names of the reference points in ``tracks``.
        frames: the labelled frames in frame order (consumed once; may stream).
    """

    capture_id: str
    camera: S.Camera
    tracks: pa.Table
    reference_points: tuple[str, ...]
    frames: Iterable[LabelledFrame]


@dataclass(frozen=True)
class PartTask:
    spec_path: str
    capture_id: str
    part_key: str
    part_dir: str
    cache_dir: str
    options: GenerateOptions


@dataclass(frozen=True)
class PartInfo:
    """A finished part (``done.json``): per-frame index, drone time and JPEG size, file hashes."""

    capture_id: str
    part_key: str
    frame: list[int]
    drone_time_s: list[float]
    jpeg_bytes: list[int]
    tracks_rows: int
    tracks_time_s_min: float | None
    reference_points: list[str]
    files: dict[str, str]  # name -> sha256
    objects: int = 0

    @property
    def frames(self) -> int:
        return len(self.frame)


# -- code versions (cache keys) -------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def code_hash(*folders: str) -> str:
    """sha256 of the truebox sources under ``folders`` (paths relative to the package roots)."""
    import truebox.generator as gen
    import truebox.schemas as sch

    roots = {"generator": Path(gen.__file__).parent, "schemas": Path(sch.__file__).parent}
    h = hashlib.sha256()
    for folder in folders:
        top, _, rest = folder.partition("/")
        base = roots[top] / rest if rest else roots[top]
        files = [base] if base.is_file() else sorted(base.rglob("*.py"))
        for p in files:
            h.update(str(p.relative_to(roots[top])).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


EXTRACTION_CODE = (
    "generator/extract", "generator/kinematics", "generator/geometry.py", "generator/groundmap.py",
    "generator/spec.py", "schemas/tracks.py",
)  # fmt: skip
LABEL_CODE = EXTRACTION_CODE + ("generator/roadside", "generator/emit/job.py", "generator/emit/shards.py", "schemas/frames.py")


@functools.lru_cache(maxsize=256)
def _file_sha256(path: str, size: int, mtime_ns: int) -> str:
    return sha256_file(path)


def input_files(spec: Any) -> list[Path]:
    """Every file a capture's labels are made from: the spec, videos, background, truth, GPS log."""
    files = [spec.source, spec.drone.video, spec.drone.background, spec.truth]
    if spec.roadside is not None:
        files += [spec.roadside.video, spec.roadside.truth]
    if spec.gps is not None:
        files.append(spec.gps.file)
    return [Path(f) for f in files if f is not None]


def inputs_sha256(spec: Any) -> str:
    """sha256 over the sha256 of every input file (name and content), in a fixed order.

    Videos change without their spec changing; this, not the spec's own hash,
    keys the cached parts and extractions.
    """
    h = hashlib.sha256()
    for p in input_files(spec):
        st = p.stat()
        h.update(f"{p.name}\0{_file_sha256(str(p), st.st_size, st.st_mtime_ns)}\0".encode())
    return h.hexdigest()


def part_key(spec_sha256: str, capture_id: str, options: GenerateOptions) -> str:
    """Key of everything a capture's part depends on: inputs, code, the options that change its bytes.

    Args:
        spec_sha256: :func:`inputs_sha256` of the capture.
    """
    doc = {
        "inputs": spec_sha256,
        "capture_id": capture_id,
        "code": code_hash(*LABEL_CODE),
        "jpeg_quality": int(options.jpeg_quality),
        "row_group_rows": options.row_group_rows,
        "source": options.source,
        "labeller": options.labeller,
        "versions": package_versions(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


# -- the default labeller: extraction + calibration + roadside labels ---------------------------


def video_times(path: Path) -> np.ndarray:
    """``(n,)`` presentation times of a video's frames from the container PTS, seconds, ascending.

    Read from the packets (no decoding); decoding is the fallback when packets lack a PTS.
    """
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        base = stream.time_base
        pts = [p.pts for p in container.demux(stream) if p.size > 0]
    if pts and all(p is not None for p in pts):
        return np.array(sorted(float(Fraction(p) * base) for p in pts))
    with av.open(str(path)) as container:
        return np.array([float(f.time) for f in container.decode(video=0)])


def iter_video(path: Path) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(index, time_s, (H, W, 3) uint8 BGR)`` for each decoded frame, in presentation order."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for i, frame in enumerate(container.decode(stream)):
            t = float(frame.pts * stream.time_base) if frame.pts is not None else float(frame.time)
            yield i, t, frame.to_ndarray(format="bgr24")


def cached_tracks(spec: Any, cache_dir: Path, source: str) -> pa.Table:
    """The capture's tracks table: its truth, or its extraction (run once per spec + code version)."""
    if source == "truth":
        if spec.truth is None:
            raise GenerateError(f"{spec.source}: --source truth needs a 'truth' file in the capture spec")
        return pq.read_table(spec.truth)
    key = hashlib.sha256((inputs_sha256(spec) + code_hash(*EXTRACTION_CODE)).encode()).hexdigest()[:24]
    final = cache_dir / "extract" / f"{spec.name}-{key}"
    done = final / "tracks.parquet"
    if not done.is_file():
        from truebox.generator.extract.pipeline import run_extract

        work = final.with_name(final.name + ".work")
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        produced = Path(run_extract(spec, work, progress=False))
        if produced != work / "tracks.parquet":
            shutil.copyfile(produced, work / "tracks.parquet")
        shutil.rmtree(final, ignore_errors=True)
        work.rename(final)
    return pq.read_table(done)


def label_capture(spec: Any, cache_dir: Path, source: str) -> LabelledCapture:
    """The default labeller: tracks (extracted or truth), roadside calibration, labels per frame.

    Roadside frames whose drone time falls outside the drone video's time span
    are left out: nothing is known about them.
    """
    from truebox.generator.roadside import calibrate, label_frames
    from truebox.schemas.tracks import reference_points_of

    if spec.roadside is None:
        raise GenerateError(f"{spec.source}: the capture spec has no roadside section; nothing to label")
    tracks = cached_tracks(spec, Path(cache_dir), source)
    calib = calibrate(spec)
    camera = S.Camera.from_calibration(calib)
    times = video_times(spec.roadside.video)
    drone = video_times(spec.drone.video)
    if times.size == 0 or drone.size == 0:
        raise GenerateError(f"{spec.source}: roadside video {spec.roadside.video} or drone video {spec.drone.video} has no frames")
    drone_t = times - calib.time_offset_s
    half = 0.5 / spec.fps if spec.fps else 0.0
    keep = (drone_t >= drone[0] - half) & (drone_t <= drone[-1] + half)
    # classes the spec does not list (e.g. an unclassified "vehicle") get the spec's default body
    names = sorted(set(tracks.column("class").to_pylist()))
    classes = {**{n: spec.vehicle_class(n) for n in names}, **spec.vehicles.classes}
    labels = label_frames(tracks, calib, times[keep], classes)
    kept = np.flatnonzero(keep)
    w, h = camera.image_size

    def frames() -> Iterator[LabelledFrame]:
        j = 0
        for i, t, image in iter_video(spec.roadside.video):
            if j >= kept.size:
                break
            if i != kept[j]:
                continue
            if abs(t - times[i]) > 1e-6:
                raise GenerateError(f"{spec.roadside.video}: frame {i} decodes at {t:.6f} s, the container lists {times[i]:.6f} s")
            if image.shape[:2] != (h, w):
                raise GenerateError(
                    f"{spec.roadside.video}: frame {i} is {image.shape[1]}x{image.shape[0]}, "
                    f"roadside.image_size in {spec.source} says {w}x{h}"
                )
            lab = labels[j]
            yield LabelledFrame(index=i, time_s=t, drone_time_s=float(lab.drone_time_s), image=image, labels=lab)
            j += 1
        if j < kept.size:
            raise GenerateError(f"{spec.roadside.video}: decoding stopped after {j} of {kept.size} labelled frames")

    return LabelledCapture(
        capture_id=spec.name, camera=camera, tracks=tracks,
        reference_points=tuple(reference_points_of(tracks.schema)), frames=frames(),
    )  # fmt: skip


def resolve_labeller(path: str) -> Callable[[Any, Path, str], LabelledCapture]:
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise GenerateError(f"labeller {path!r} cannot be imported: {exc}") from exc


# -- phase 1: parts ------------------------------------------------------------------------


def image_name(capture_id: str, frame: int) -> str:
    return f"{capture_id}_{frame:06d}.jpg"


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """``(H, W, 3)`` uint8 BGR -> baseline JPEG bytes (OpenCV / libjpeg-turbo, 4:2:0)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise GenerateError(f"JPEG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def load_part(part_dir: Path, key: str) -> PartInfo | None:
    """The finished part in ``part_dir`` if its key and file hashes match, else None."""
    done = part_dir / PART_DONE
    try:
        info = PartInfo(**json.loads(done.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError):
        return None
    if info.part_key != key:
        return None
    for name, digest in info.files.items():
        p = part_dir / name
        if not p.is_file() or sha256_file(p) != digest:
            return None
    for fr, size in zip(info.frame, info.jpeg_bytes):
        p = part_dir / PART_IMAGES / image_name(info.capture_id, fr)
        if not p.is_file() or p.stat().st_size != size:
            return None
    return info


def build_part(task: PartTask) -> PartInfo:
    """Label one capture and write its part (or return the finished one); see the module docstring."""
    from truebox.generator.spec import load_spec

    part_dir = Path(task.part_dir)
    info = load_part(part_dir, task.part_key)
    if info is not None:
        return info
    shutil.rmtree(part_dir, ignore_errors=True)
    part_dir.mkdir(parents=True)
    spec = load_spec(task.spec_path)
    cap = resolve_labeller(task.options.labeller)(spec, Path(task.cache_dir), task.options.source)
    if cap.capture_id != task.capture_id:
        raise GenerateError(f"{task.spec_path}: labeller returned capture {cap.capture_id!r}, expected {task.capture_id!r}")
    q, rg = task.options.jpeg_quality, task.options.row_group_rows
    frame, drone_t, sizes = [], [], []
    objects = 0
    batch: list[LabelledFrame] = []
    jpegs: list[bytes] = []
    coco = CocoWriter(cap.capture_id)  # this capture's annotations, ids local; renumbered in assembly
    images = part_dir / PART_IMAGES
    images.mkdir()

    def flush(writer: S.ShardWriter) -> None:
        nonlocal objects
        if not batch:
            return
        table = S.frames_table(
            capture_id=cap.capture_id, frame=[f.index for f in batch], time_s=[f.time_s for f in batch],
            drone_time_s=[f.drone_time_s for f in batch], jpeg=jpegs,
            image_names=[image_name(cap.capture_id, f.index) for f in batch], camera=cap.camera,
            labels=[f.labels for f in batch],
        )  # fmt: skip
        writer.write(table)
        coco.add(table)
        for f, data in zip(batch, jpegs):
            write_bytes_atomic(images / image_name(cap.capture_id, f.index), data, fsync=False)
        objects += sum(len(np.asarray(f.labels.track_id)) for f in batch)
        batch.clear()
        jpegs.clear()

    last = -1
    with S.ShardWriter(part_dir / "frames.parquet", F.frames_schema(), row_group_rows=rg) as writer:
        for f in cap.frames:
            if f.index <= last:
                raise GenerateError(f"{task.spec_path}: frames out of order (frame {f.index} after {last})")
            last = f.index
            data = encode_jpeg(f.image, q)
            batch.append(f)
            jpegs.append(data)
            frame.append(int(f.index))
            drone_t.append(float(f.drone_time_s))
            sizes.append(len(data))
            if len(batch) >= rg:
                flush(writer)
        flush(writer)
    tracks = S.tracks_table(cap.capture_id, cap.tracks, cap.reference_points)
    with S.ShardWriter(part_dir / "tracks.parquet", tracks.schema, row_group_rows=TRACKS_ROW_GROUP_ROWS) as writer:
        writer.write(tracks)
    t_min = pc.min(tracks.column(F.TIME_S)).as_py() if tracks.num_rows else None
    write_json_atomic(part_dir / PART_COCO, coco.to_dict(), compact=True)
    info = PartInfo(
        capture_id=cap.capture_id, part_key=task.part_key, frame=frame, drone_time_s=drone_t, jpeg_bytes=sizes,
        tracks_rows=tracks.num_rows, tracks_time_s_min=t_min, reference_points=list(cap.reference_points),
        files={n: sha256_file(part_dir / n) for n in ("frames.parquet", "tracks.parquet", PART_COCO)}, objects=objects,
    )  # fmt: skip
    write_json_atomic(part_dir / PART_DONE, asdict(info))
    return info


def _worker_sys_path(tasks: Sequence[PartTask]) -> list[str]:
    """This process's sys.path, plus the folder the labeller's top package was imported from."""
    path = list(sys.path)
    top = tasks[0].options.labeller.partition(":")[0].split(".")[0] if tasks else ""
    mod = sys.modules.get(top)
    if mod is not None and getattr(mod, "__file__", None):
        f = Path(mod.__file__)
        root = str(f.parent.parent if f.name == "__init__.py" else f.parent)
        if root not in path:
            path.append(root)
    return path


def _pool_init(parent_sys_path: list[str]) -> None:
    # the forkserver does not apply the parent's sys.path (Python < 3.12): labeller
    # modules found through it must stay importable in the workers
    sys.path[:] = parent_sys_path
    # one process per capture: keep OpenCV from spawning a thread per core in each
    import cv2

    cv2.setNumThreads(1)


def run_parts_local(tasks: Sequence[PartTask], workers: int, progress: bool) -> list[PartInfo | BaseException]:
    """Build parts in this process (workers = 1) or a process pool; errors are returned, not raised."""
    from tqdm import tqdm

    results: list[PartInfo | BaseException] = [None] * len(tasks)  # type: ignore[list-item]
    bar = tqdm(total=len(tasks), desc="captures", unit="capture", disable=not progress, file=sys.stderr)
    if workers <= 1 or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            try:
                results[i] = build_part(task)
            except Exception as exc:  # reported per capture by generate()
                results[i] = exc
            bar.update()
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # forkserver: the server imports the heavy modules once and forks each worker from a
        # single-threaded process, so N workers do not pay N start-ups (and no threads are forked)
        ctx = mp.get_context("forkserver") if "forkserver" in mp.get_all_start_methods() else mp.get_context("spawn")
        if ctx.get_start_method() == "forkserver":
            import importlib.util

            labeller_module = tasks[0].options.labeller.partition(":")[0]
            # pyarrow imports pandas on its first array when it is installed: do it once, here
            extra = ["pandas"] if importlib.util.find_spec("pandas") is not None else []
            ctx.set_forkserver_preload(["truebox.generator.emit.job", "cv2", *extra, labeller_module])
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_init, initargs=(_worker_sys_path(tasks),)) as pool:
            futures = {pool.submit(build_part, t): i for i, t in enumerate(tasks)}
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except Exception as exc:
                    results[i] = exc
                bar.update()
    bar.close()
    return results


# -- phase 2: assembly --------------------------------------------------------------------------


@dataclass(frozen=True)
class ShardPlan:
    path: str  # relative to the dataset folder
    kind: str  # frames | tracks
    split: str
    rows: int


@dataclass
class _Routing:
    """Where each frame of each part goes: (split, shard index) or None (guard band)."""

    split: list[np.ndarray] = field(default_factory=list)  # per part: (n,) object
    shard: list[np.ndarray] = field(default_factory=list)  # per part: (n,) int, -1 = dropped


def _plan_frames(infos: Sequence[PartInfo], rule: SplitRule, opts: GenerateOptions) -> tuple[list[ShardPlan], _Routing]:
    routing = _Routing()
    seq: dict[str, list[tuple[int, int]]] = {s: [] for s in rule.splits}
    sizes: dict[str, list[int]] = {s: [] for s in rule.splits}
    for p, info in enumerate(infos):
        sp = rule.assign(info.capture_id, np.asarray(info.drone_time_s))
        routing.split.append(sp)
        routing.shard.append(np.full(info.frames, -1, dtype=np.int64))
        for r, s in enumerate(sp.tolist()):
            if s is not None:
                seq[s].append((p, r))
                sizes[s].append(info.jpeg_bytes[r])
    plans: list[ShardPlan] = []
    for s in rule.splits:
        if not seq[s]:
            continue
        ranges = S.plan_shards(np.asarray(sizes[s]), opts.max_shard_rows, int(opts.max_shard_mb * 2**20))
        for k, (a, b) in enumerate(ranges):
            plans.append(ShardPlan(f"data/{S.shard_name(s, k, len(ranges))}", "frames", s, b - a))
            for p, r in seq[s][a:b]:
                routing.shard[p][r] = len(plans) - 1
    return plans, routing


def _union_reference_points(infos: Sequence[PartInfo]) -> list[str]:
    out: list[str] = []
    for info in infos:
        for p in info.reference_points:
            if p not in out:
                out.append(p)
    return out


def _dataset_card(manifest_splits: dict, frames_plans: list[ShardPlan], tracks_plans: list[ShardPlan]) -> bytes:
    lines = ["---", "configs:", "- config_name: frames", "  default: true", "  data_files:"]
    for s in dict.fromkeys(p.split for p in frames_plans):
        lines += [f"  - split: {s}", f"    path: data/{s}-*.parquet"]
    if tracks_plans:
        lines += ["- config_name: tracks", "  data_files:"]
        for s in dict.fromkeys(p.split for p in tracks_plans):
            lines += [f"  - split: {s}", f"    path: tracks/{s}-*.parquet"]
    lines += ["---", "", "# truebox roadside dataset", ""]
    lines += [
        "Roadside-camera frames with vehicle labels derived from hovering-drone footage:",
        "footprint quadrilaterals, 3D cuboids (8 corners, pixels), camera-frame boxes and",
        "rigid-body kinematics per object. Column names, dtypes and units: docs/SCHEMA.md of",
        "truebox (`truebox.schemas.frames`). COCO files: `annotations/instances_{split}.json`",
        "with images under `images/{split}/`. `manifest.json` lists specs, versions and checksums.",
        "",
        "```python",
        "from datasets import load_dataset",
        'frames = load_dataset("parquet", data_dir="data")  # or load_dataset(DIR)',
        "```",
        "",
        "| split | frames | objects | tracks rows |",
        "|---|---|---|---|",
    ]
    for s, c in manifest_splits.items():
        lines.append(f"| {s} | {c['frames']} | {c['objects']} | {c['tracks_rows']} |")
    return ("\n".join(lines) + "\n").encode()


def _link_or_copy(src: Path, dst: Path) -> None:
    """Put ``src``'s bytes at ``dst`` atomically: a hard link where the filesystem allows, else a copy."""
    import os

    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _manifest_ok(out: Path, rec: FileRecord) -> bool:
    p = out / rec.path
    return p.is_file() and p.stat().st_size == rec.bytes and sha256_file(p) == rec.sha256


def _record(out: Path, rel: str, kind: str, split: str, rows: int) -> FileRecord:
    p = out / rel
    return FileRecord(path=rel, kind=kind, split=split, rows=rows, bytes=p.stat().st_size, sha256=sha256_file(p))


def _remove_unplanned(out: Path, keep: set[str], images: dict[str, set[str]]) -> None:
    for folder, pattern in (("data", "*.parquet"), ("tracks", "*.parquet"), ("annotations", "instances_*.json")):
        for p in sorted((out / folder).glob(pattern)):
            if f"{folder}/{p.name}" not in keep:
                p.unlink()
    img_root = out / "images"
    if img_root.is_dir():
        for d in sorted(img_root.iterdir()):
            if not d.is_dir():
                continue
            wanted = images.get(d.name, set())
            for p in sorted(d.glob("*.jpg")):
                if p.name not in wanted:
                    p.unlink()
            if not wanted and not any(d.iterdir()):
                d.rmdir()


def assemble(
    out: Path,
    infos: Sequence[PartInfo],
    part_dirs: Sequence[Path],
    captures: Sequence[CaptureRecord],
    rule: SplitRule,
    opts: GenerateOptions,
    progress: bool,
) -> Manifest:
    """Phase 2: parts -> shards, COCO, card and manifest (see the module docstring)."""
    from tqdm import tqdm

    frames_plans, routing = _plan_frames(infos, rule, opts)
    refs = _union_reference_points(infos)
    tracks_schema = F.tracks_shard_schema(refs)

    # tracks: split per row (drone clock), in capture order
    tracks_rows: dict[str, int] = {s: 0 for s in rule.splits}
    tracks_split_of: list[np.ndarray] = []
    for info, d in zip(infos, part_dirs):
        t = pq.read_table(d / "tracks.parquet", columns=[F.CAPTURE_ID, F.TIME_S])
        sp = rule.assign(info.capture_id, t.column(F.TIME_S).to_numpy())
        tracks_split_of.append(sp)
        for s in rule.splits:
            tracks_rows[s] += int(np.sum(sp == s))
    tracks_plans: list[ShardPlan] = []
    for s in rule.splits:
        if tracks_rows[s]:
            n = -(-tracks_rows[s] // TRACKS_SHARD_ROWS)
            for k in range(n):
                rows = min(TRACKS_SHARD_ROWS, tracks_rows[s] - k * TRACKS_SHARD_ROWS)
                tracks_plans.append(ShardPlan(f"tracks/{S.shard_name(s, k, n)}", "tracks", s, rows))

    options = {**asdict(opts), "tracks_row_group_rows": TRACKS_ROW_GROUP_ROWS, "tracks_shard_rows": TRACKS_SHARD_ROWS}
    key_doc = {
        "parts": [[i.capture_id, i.part_key] for i in infos],
        "rule": rule.to_dict(),
        "options": options,
        "plans": [asdict(p) for p in frames_plans + tracks_plans],
    }
    job_key = hashlib.sha256(json.dumps(key_doc, sort_keys=True).encode()).hexdigest()
    base = Manifest(
        job_key=job_key, status=STATUS_INCOMPLETE, seed=opts.seed, versions=package_versions(), options=options,
        split_rule={**rule.to_dict(), "description": rule.describe()}, captures=tuple(captures),
    )  # fmt: skip

    image_names: dict[str, set[str]] = {s: set() for s in rule.splits}
    image_sizes: dict[tuple[str, str], int] = {}
    for info, sp in zip(infos, routing.split):
        for fr, s, size in zip(info.frame, sp.tolist(), info.jpeg_bytes):
            if s is not None:
                image_names[s].add(image_name(info.capture_id, fr))
                image_sizes[(s, image_name(info.capture_id, fr))] = size

    previous: dict[str, FileRecord] = {}
    mpath = out / MANIFEST_NAME
    if mpath.is_file():
        try:
            old = Manifest.load(mpath)
        except ValueError:
            old = None
        if old is not None and old.job_key == job_key:
            previous = {r.path: r for r in old.files if _manifest_ok(out, r)}
            images_ok = all((out / "images" / s / n).is_file() and (out / "images" / s / n).stat().st_size == size
                            for (s, n), size in image_sizes.items())  # fmt: skip
            if old.complete and len(previous) == len(old.files) and images_ok and old == replace(old, captures=tuple(captures)):
                return old
    done: list[FileRecord] = [previous[p.path] for p in frames_plans + tracks_plans if p.path in previous]
    replace(base, files=tuple(done)).write(mpath)

    keep = {p.path for p in frames_plans + tracks_plans} | {C.annotations_path(p.split) for p in frames_plans}
    _remove_unplanned(out, keep, image_names)

    def commit(rec: FileRecord) -> None:
        done.append(rec)
        replace(base, files=tuple(done)).write(mpath)

    # -- frames shards + COCO images, one streaming pass over the parts ----------------------
    reused = {i for i, p in enumerate(frames_plans) if p.path in previous}
    written = [0] * len(frames_plans)
    open_writers: dict[int, S.ShardWriter] = {}
    schema = F.frames_schema()
    bar = tqdm(total=sum(p.rows for p in frames_plans), desc="frames", unit="frame", disable=not progress, file=sys.stderr)
    try:
        for p, (info, d) in enumerate(zip(infos, part_dirs)):
            pf = pq.ParquetFile(d / "frames.parquet")
            start = 0
            for g in range(pf.metadata.num_row_groups):
                n = pf.metadata.row_group(g).num_rows
                targets = routing.shard[p][start : start + n]
                splits = routing.split[p][start : start + n]
                names = [image_name(info.capture_id, fr) for fr in info.frame[start : start + n]]
                sizes = info.jpeg_bytes[start : start + n]
                for j in np.flatnonzero(targets >= 0).tolist():
                    dst = out / "images" / splits[j] / names[j]
                    if not (dst.is_file() and dst.stat().st_size == sizes[j]):
                        _link_or_copy(d / PART_IMAGES / names[j], dst)
                need_rows = any(t >= 0 and t not in reused for t in targets.tolist())
                if need_rows:
                    table = pf.read_row_group(g)
                    for t in dict.fromkeys(targets.tolist()):
                        if t < 0 or t in reused:
                            continue
                        rows = table.filter(pa.array(targets == t))
                        if t not in open_writers:
                            w = S.ShardWriter(out / frames_plans[t].path, schema, row_group_rows=opts.row_group_rows)
                            w.__enter__()
                            open_writers[t] = w
                        open_writers[t].write(rows)
                        written[t] += rows.num_rows
                        if written[t] == frames_plans[t].rows:
                            open_writers.pop(t).__exit__(None, None, None)
                            commit(_record(out, frames_plans[t].path, "frames", frames_plans[t].split, frames_plans[t].rows))
                bar.update(int(np.sum(targets >= 0)))
                start += n
    except BaseException as exc:
        for w in open_writers.values():
            w.__exit__(type(exc), exc, exc.__traceback__)
        raise
    finally:
        bar.close()
    if open_writers:
        raise GenerateError(f"internal: shards left open after the last part: {[frames_plans[t].path for t in open_writers]}")

    # -- tracks shards -----------------------------------------------------------------------
    for s in rule.splits:
        plans = [p for p in tracks_plans if p.split == s]
        if not plans or all(p.path in previous for p in plans):
            continue
        parts = []
        for info, d, sp in zip(infos, part_dirs, tracks_split_of):
            t = pq.read_table(d / "tracks.parquet")
            t = S.tracks_table(info.capture_id, t.drop_columns([F.CAPTURE_ID]), refs) if t.schema != tracks_schema else t
            parts.append(t.filter(pa.array(sp == s)))
        table = pa.concat_tables(parts)
        off = 0
        for p in plans:
            if p.path not in previous:
                with S.ShardWriter(out / p.path, tracks_schema, row_group_rows=TRACKS_ROW_GROUP_ROWS) as w:
                    w.write(table.slice(off, p.rows))
                commit(_record(out, p.path, "tracks", s, p.rows))
            off += p.rows

    # -- COCO files: the parts' annotations, renumbered in dataset order -------------------------
    split_counts: dict[str, dict] = {}
    part_coco = [json.loads((d / PART_COCO).read_text(encoding="utf-8")) for d in part_dirs]
    by_image = []
    for pc_ in part_coco:
        groups: dict[int, list[dict]] = {}
        for ann in pc_["annotations"]:
            groups.setdefault(ann["image_id"], []).append(ann)
        by_image.append(groups)
    for s in rule.splits:
        plans = [p for p in frames_plans if p.split == s]
        if not plans:
            continue
        coco = CocoWriter(s)
        for p, (info, sp) in enumerate(zip(infos, routing.split)):
            for r in np.flatnonzero(sp == s).tolist():
                img = dict(part_coco[p]["images"][r], id=len(coco.images) + 1)
                coco.images.append(img)
                for ann in by_image[p].get(r + 1, []):
                    coco.annotations.append(dict(ann, id=len(coco.annotations) + 1, image_id=img["id"]))
            if np.any(sp == s):
                coco.cameras.update(part_coco[p][C.EXTENSION_KEY]["cameras"])
        rel = C.annotations_path(s)
        if rel not in previous:
            coco.write(out / rel)
            commit(_record(out, rel, "coco", s, len(coco.images)))
        split_counts[s] = {
            "frames": len(coco.images),
            "objects": len(coco.annotations),
            "tracks_rows": tracks_rows[s],
            "shards": len(plans),
        }
    for s in rule.splits:
        if s not in split_counts and tracks_rows[s]:
            split_counts[s] = {"frames": 0, "objects": 0, "tracks_rows": tracks_rows[s], "shards": 0}

    card = _dataset_card(split_counts, frames_plans, tracks_plans)
    write_bytes_atomic(out / "README.md", card)
    done = [r for r in done if r.path != "README.md"]
    done.append(FileRecord("README.md", "card", "", 0, len(card), hashlib.sha256(card).hexdigest()))
    order = {p.path: i for i, p in enumerate(frames_plans + tracks_plans)}
    done.sort(key=lambda r: (0, order[r.path]) if r.path in order else (1, r.path))
    final = replace(base, status=STATUS_COMPLETE, files=tuple(done), splits=split_counts)
    final.write(mpath)
    return final


# -- the job -------------------------------------------------------------------------------------


def generate(
    specs: Sequence[Path | str],
    out_dir: Path | str,
    *,
    workers: int = 1,
    backend: str = "local",
    jpeg_quality: int = 90,
    split_rule: str | SplitRule = "capture",
    max_shard_rows: int = 5000,
    max_shard_mb: float = 500.0,
    row_group_rows: int = S.ROW_GROUP_ROWS,
    source: str = "extract",
    seed: int = 0,
    labeller: str = DEFAULT_LABELLER,
    cache_dir: Path | str | None = None,
    progress: bool = False,
) -> Manifest:
    """Write the dataset of ``specs`` into ``out_dir``; returns its manifest.

    Rerunning with the same arguments after a kill resumes: finished parts and
    files are reused (checked by sha256) and the result is byte-identical to an
    uninterrupted run.

    Args:
        specs: capture spec files (YAML/JSON); their names must be unique.
        out_dir: the dataset folder (created).
        workers: captures processed at once.
        backend: ``local`` (processes on this machine) or ``ray`` (tasks on a Ray
            cluster: ``RAY_ADDRESS`` or an already initialised ``ray``; every
            node must see ``out_dir`` and the specs at the same paths).
        jpeg_quality, max_shard_rows, max_shard_mb, row_group_rows, source, seed,
            labeller: see :class:`GenerateOptions`.
        split_rule: a :class:`SplitRule` or its string form (``truebox.generator.emit.splits``).
        cache_dir: parts and extractions (default ``out_dir/.cache``).
        progress: tqdm bars on stderr.

    Raises:
        GenerateError: naming every capture that failed (the others' parts are
            kept for the rerun; the dataset files and manifest are left as they were).
        SpecError: a spec file that does not load.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if not specs:
        raise ValueError("generate: no capture specs given")
    opts = GenerateOptions(
        jpeg_quality=jpeg_quality, max_shard_rows=max_shard_rows, max_shard_mb=max_shard_mb,
        row_group_rows=row_group_rows, source=source, seed=seed, labeller=labeller,
    )  # fmt: skip
    rule = parse_split_rule(split_rule, seed=seed) if isinstance(split_rule, str) else split_rule
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache_dir) if cache_dir is not None else out / CACHE_DIR
    with _FolderLock(out):
        remove_stale_temporaries(out)
        if not cache.resolve().is_relative_to(out.resolve()):
            remove_stale_temporaries(cache)
        return _generate_locked(specs, out, cache, opts, rule, workers, backend, progress)


def _generate_locked(specs, out: Path, cache: Path, opts: GenerateOptions, rule: SplitRule, workers: int, backend: str, progress: bool) -> Manifest:
    from truebox.generator.spec import load_spec, read_spec_document, spec_hash

    loaded = []
    for path in specs:
        spec = load_spec(path)
        loaded.append((Path(path), spec, spec_hash(path), read_spec_document(path)))
    names = [s.name for _, s, _, _ in loaded]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        files = [str(p) for p, s, _, _ in loaded if s.name in dupes]
        raise GenerateError(f"capture names must be unique within a dataset; repeated: {dupes} in {files}")
    for n in names:
        if not n or any(ch in n for ch in "/\\") or n.startswith("."):
            raise GenerateError(f"capture name {n!r} cannot be used as a file name prefix")
    loaded.sort(key=lambda x: x[1].name)

    tasks = []
    for path, spec, _, _ in loaded:
        key = part_key(inputs_sha256(spec), spec.name, opts)
        part_dir = cache / "parts" / f"{spec.name}-{key[:16]}"
        tasks.append(PartTask(str(path.resolve()), spec.name, key, str(part_dir), str(cache), opts))
    if backend == "ray":
        from truebox.generator.emit.ray_backend import run_parts_ray

        results = run_parts_ray(tasks, workers, progress)
    else:
        results = run_parts_local(tasks, workers, progress)
    failures = [(t, r) for t, r in zip(tasks, results) if isinstance(r, BaseException)]
    if failures:
        lines = "\n".join(f"  - {t.capture_id} ({t.spec_path}): {type(r).__name__}: {r}" for t, r in failures)
        raise GenerateError(f"{len(failures)} of {len(tasks)} captures failed; the dataset was not updated:\n{lines}")
    infos: list[PartInfo] = list(results)  # type: ignore[arg-type]

    captures = []
    for (path, spec, digest, doc), info in zip(loaded, infos):
        sp = rule.assign(info.capture_id, np.asarray(info.drone_time_s))
        per = {s: int(np.sum(sp == s)) for s in rule.splits}
        captures.append(CaptureRecord(
            capture_id=spec.name, spec_file=path.name, spec_sha256=digest, spec=doc, part_key=info.part_key,
            frames=info.frames, frames_per_split=per, tracks_rows=info.tracks_rows,
        ))  # fmt: skip
    manifest = assemble(out, infos, [Path(t.part_dir) for t in tasks], captures, rule, opts, progress)
    _remove_obsolete_parts(cache, tasks)
    return manifest


LOCK_NAME = ".truebox-generate.lock"


class _FolderLock:
    """One job per dataset folder: ``LOCK_NAME`` holds the job's pid; a dead job's lock is taken over."""

    def __init__(self, folder: Path):
        self.path = folder / LOCK_NAME

    def __enter__(self) -> "_FolderLock":
        import os

        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and _alive(pid):
                    raise GenerateError(f"{self.path.parent}: another generate job (pid {pid}) is writing this folder") from None
                self.path.unlink(missing_ok=True)  # left by a killed job
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise GenerateError(f"{self.path}: cannot take the folder lock")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_obsolete_parts(cache: Path, tasks: Sequence[PartTask]) -> None:
    """Delete cached parts of this job's captures made under other keys (older inputs, code or options)."""
    keep = {Path(t.part_dir).name for t in tasks}
    prefixes = tuple(f"{t.capture_id}-" for t in tasks)
    root = cache / "parts"
    if not root.is_dir():
        return
    for d in sorted(root.iterdir()):
        rest = d.name[len(d.name.rsplit("-", 1)[0]) + 1 :]
        if d.is_dir() and d.name not in keep and d.name.startswith(prefixes) and len(rest) == 16:
            shutil.rmtree(d, ignore_errors=True)


def summary(manifest: Manifest) -> str:
    """A few lines for the terminal: splits, frames, objects, shards."""
    lines = [f"dataset {manifest.status}: {len(manifest.captures)} captures, split rule: {manifest.split_rule['description']}"]
    for s, c in manifest.splits.items():
        lines.append(f"  {s:>8}: {c['frames']} frames, {c['objects']} objects, {c['tracks_rows']} track rows, {c['shards']} shards")
    total = sum(f.bytes for f in manifest.files)
    lines.append(f"  {len(manifest.files)} files, {total / 2**20:.1f} MiB")
    empty = [s for s in manifest.split_rule.get("fractions", {}) if manifest.splits.get(s, {}).get("frames", 0) == 0]
    if empty:
        hint = " (few captures for the capture rule: consider --split-rule block:...)" if manifest.split_rule.get("kind") == "capture" else ""
        lines.append(f"  note: no frames in split(s) {', '.join(empty)}{hint}")
    return "\n".join(lines)
