"""The `truebox` console script: installed, dispatches, `spec check` prints or fails with the errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import truebox.generator
from truebox.generator.cli import COMMANDS, main

BIN = Path(sys.executable).parent / "truebox"


def test_packages_map_to_the_top_level_folders() -> None:
    root = Path(__file__).resolve().parents[2]
    assert Path(truebox.generator.__file__).resolve().parent == root / "generator"


def test_spec_check_prints_parsed_spec(tmp_path: Path, capsys) -> None:
    (tmp_path / "v.mp4").write_bytes(b"x")
    doc = {
        "name": "cli",
        "drone": {"video": "v.mp4", "background": "median"},
        "ground": {"px_per_m": 28.0},
    }
    spec = tmp_path / "capture.json"
    spec.write_text(json.dumps(doc))
    assert main(["spec", "check", str(spec)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["name"] == "cli" and out["drone"]["video"] == str(tmp_path / "v.mp4")


def test_spec_check_reports_errors_with_exit_code(tmp_path: Path) -> None:
    spec = tmp_path / "capture.json"
    spec.write_text(json.dumps({"name": "cli", "drone": {"video": "missing.mp4", "background": "median"}}))
    proc = subprocess.run([str(BIN), "spec", "check", str(spec)], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "drone.video: file does not exist" in proc.stderr
    assert "ground: required key is missing" in proc.stderr


def test_help_lists_every_command() -> None:
    proc = subprocess.run([str(BIN)], capture_output=True, text=True)
    assert proc.returncode == 2
    for name in COMMANDS:
        assert name in proc.stdout
