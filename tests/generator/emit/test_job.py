import errno
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from emit.conftest import BLOCK_RULE, tree_bytes
from emit.fakes import LABELLER, write_spec
from truebox.generator.emit import job as J
from truebox.generator.emit import shards as S
from truebox.generator.emit.manifest import Manifest
from truebox.generator.emit.validate import validate_dataset
from truebox.generator.spec import SpecError

KW = dict(labeller=LABELLER, split_rule=BLOCK_RULE, max_shard_rows=20)


def test_dataset_layout_manifest_and_card(dataset, spec_paths):
    m = Manifest.load(dataset / "manifest.json")
    assert m.complete and [c.capture_id for c in m.captures] == ["cap0", "cap1", "cap2"]
    assert m.split_rule["kind"] == "block"
    assert "dropped" in m.split_rule["description"]
    names = sorted(p.name for p in (dataset / "data").glob("*.parquet"))
    n_train = len([n for n in names if n.startswith("train-")])
    assert f"train-00000-of-{n_train:05d}.parquet" in names and n_train >= 2  # 20-frame shards
    for rec in m.files:
        assert (dataset / rec.path).is_file()
    assert sum(m.splits[s]["frames"] for s in m.splits) == sum(pq.ParquetFile(p).metadata.num_rows for p in (dataset / "data").glob("*.parquet"))
    card = (dataset / "README.md").read_text()
    assert "config_name: frames" in card and "path: data/train-*.parquet" in card and "config_name: tracks" in card
    text = (dataset / "manifest.json").read_text()
    assert str(dataset) not in text and "spec_sha256" in text  # no absolute output paths
    assert json.loads(text)["versions"]["pyarrow"]


def test_same_inputs_give_the_same_bytes_with_two_workers(dataset, spec_paths, tmp_path):
    J.generate(list(reversed(spec_paths)), tmp_path / "b", workers=2, **KW)
    assert tree_bytes(tmp_path / "b") == tree_bytes(dataset)


@pytest.mark.parametrize("where", ["parts", "data"])
def test_killed_job_resumes_to_identical_bytes(dataset, spec_paths, tmp_path, monkeypatch, where):
    out = tmp_path / "killed"
    real_exit = S.ShardWriter.__exit__
    calls = {"n": 0}

    def dying_exit(self, exc_type, exc, tb):
        in_scope = (self.path.parent.name == "data") == (where == "data")
        if in_scope and exc_type is None:
            calls["n"] += 1
            if calls["n"] == 3:  # killed while closing the third file
                real_exit(self, KeyboardInterrupt, KeyboardInterrupt(), None)
                raise KeyboardInterrupt
        return real_exit(self, exc_type, exc, tb)

    monkeypatch.setattr(S.ShardWriter, "__exit__", dying_exit)
    with pytest.raises(KeyboardInterrupt):
        J.generate(spec_paths, out, **KW)
    monkeypatch.setattr(S.ShardWriter, "__exit__", real_exit)
    if where == "data":
        partial = Manifest.load(out / "manifest.json")
        assert not partial.complete and len(partial.files) == 2
        for rec in partial.files:  # everything listed is complete
            assert (out / rec.path).stat().st_size == rec.bytes
    else:
        assert not (out / "manifest.json").exists()
    assert not [p for p in out.rglob(".*.tmp-*") if ".cache" not in p.parts]
    J.generate(spec_paths, out, **KW)
    assert tree_bytes(out) == tree_bytes(dataset)


def test_disk_full_midway_keeps_completed_shards_and_a_consistent_manifest(dataset_copy, spec_paths, monkeypatch):
    out = dataset_copy
    # a new job in the same folder (other shard size) that runs out of space on the second shard
    real = pq.ParquetWriter.write_table
    calls = {"n": 0}

    def full(self, table, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, table, *a, **k)

    monkeypatch.setattr(pq.ParquetWriter, "write_table", full)
    kw = {**KW, "max_shard_rows": 10}
    with pytest.raises(OSError, match="No space left"):
        J.generate(spec_paths, out, **kw)
    monkeypatch.setattr(pq.ParquetWriter, "write_table", real)
    m = Manifest.load(out / "manifest.json")
    assert not m.complete and len(m.files) >= 1
    report = validate_dataset(out)
    messages = [str(p) for p in report.problems]
    assert messages[0].startswith("manifest.json: status is 'incomplete'")
    assert not any("sha256" in s or "missing" in s for s in messages)
    assert not list(out.rglob(".*.tmp-*"))
    first = m.files[0]
    assert first.path == "data/train-00000-of-00004.parquet" or first.path.startswith("data/")
    J.generate(spec_paths, out, **kw)
    assert validate_dataset(out).ok


def test_a_capture_that_fails_is_named_and_the_dataset_left_alone(dataset_copy, spec_paths):
    before = tree_bytes(dataset_copy)
    bad = write_spec(spec_paths[0].parent / "more", "broken1")
    with pytest.raises(J.GenerateError, match=r"(?s)1 of 4 captures failed.*broken1.*failed on purpose"):
        J.generate(spec_paths + [bad], dataset_copy, **KW)
    assert tree_bytes(dataset_copy) == before


def test_an_invalid_spec_is_rejected_before_any_work(spec_paths, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x", "drone": {"video": "missing.mp4", "background": "median"}, "ground": {"px_per_m": 10}}')
    with pytest.raises(SpecError, match="drone.video: file does not exist"):
        J.generate(spec_paths + [bad], tmp_path / "out", **KW)
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_duplicate_capture_names_are_refused(spec_paths, tmp_path):
    twin = write_spec(tmp_path / "twin", "cap0")
    with pytest.raises(J.GenerateError, match="repeated: \\['cap0'\\]"):
        J.generate(spec_paths + [twin], tmp_path / "out", **KW)


def test_parts_are_reused_and_rebuilt_when_corrupt(dataset_copy, spec_paths):
    part = sorted((dataset_copy / ".cache" / "parts").iterdir())[0]
    frames = part / "frames.parquet"
    good = frames.read_bytes()
    frames.write_bytes(good[:-10] + b"0123456789")
    J.generate(spec_paths, dataset_copy, **KW)
    assert frames.read_bytes() == good  # rebuilt, same bytes


def test_video_times_and_frames_from_pyav(tmp_path):
    av = pytest.importorskip("av")
    path = tmp_path / "v.mp4"
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        for i in range(10):
            img = np.full((48, 64, 3), i * 20, np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    times = J.video_times(path)
    np.testing.assert_allclose(times, np.arange(10) / 25, atol=1e-6)
    decoded = list(J.iter_video(path))
    assert [i for i, _, _ in decoded] == list(range(10))
    np.testing.assert_allclose([t for _, t, _ in decoded], times)
    assert decoded[3][2].shape == (48, 64, 3) and abs(int(decoded[3][2].mean()) - 60) < 6


def test_cli_generates_a_synthetic_capture_end_to_end(synth_capture_small, tmp_path, capsys):
    from truebox.generator.cli import main

    out = tmp_path / "ds"
    argv = ["generate", str(synth_capture_small), "--out", str(out), "--source", "truth", "--split-rule", "single:train", "--no-progress", "--jpeg-quality", "85"]
    assert main(argv) == 0
    assert "train:" in capsys.readouterr().out
    report = validate_dataset(out)
    assert report.ok, report.text()
    assert report.frames > 0 and report.objects > 0 and report.max_reprojection_px < 0.01
    m = Manifest.load(out / "manifest.json")
    assert m.options["jpeg_quality"] == 85 and m.captures[0].spec_file == "capture.json"
    assert main(argv) == 0  # a rerun reuses everything
    assert validate_dataset(out).ok


def test_cli_reports_bad_arguments(tmp_path, capsys):
    from truebox.generator.cli import main

    spec = write_spec(tmp_path, "c")
    assert main(["generate", str(spec), "--out", str(tmp_path / "o"), "--split-rule", "capture:train=2"]) == 1
    assert "fraction must be in (0, 1]" in capsys.readouterr().err


def test_a_changed_video_invalidates_the_cached_part(tmp_path):
    spec = write_spec(tmp_path / "s", "solo")
    out = tmp_path / "o"
    J.generate([spec], out, labeller=LABELLER, split_rule="single:train")
    first = {p.name for p in (out / ".cache" / "parts").iterdir()}
    (tmp_path / "s" / "drone.mp4").write_bytes(b"another take")
    J.generate([spec], out, labeller=LABELLER, split_rule="single:train")
    second = {p.name for p in (out / ".cache" / "parts").iterdir()}
    assert len(second) == 1 and second != first  # same spec file, new input bytes: rebuilt under a new key


def test_one_job_per_folder(tmp_path):
    import os

    spec = write_spec(tmp_path / "s", "solo")
    out = tmp_path / "o"
    out.mkdir()
    (out / J.LOCK_NAME).write_text(str(os.getppid()))  # a live process holds it
    with pytest.raises(J.GenerateError, match="another generate job"):
        J.generate([spec], out, labeller=LABELLER, split_rule="single:train")
    (out / J.LOCK_NAME).write_text("999999999")  # a dead one: taken over
    J.generate([spec], out, labeller=LABELLER, split_rule="single:train")
    assert not (out / J.LOCK_NAME).exists()
