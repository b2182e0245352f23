import json

from truebox.generator.cli import main


def test_synth_command_writes_a_capture(tmp_path, capsys):
    out = tmp_path / "cap"
    rc = main(["synth", "random", "--out", str(out), "--seed", "4", "--seconds", "0.5", "--size", "160x96", "--fps", "10",
               "--no-roadside", "--no-gps", "--vehicles", "2", "--preset", "ultrafast"])  # fmt: skip
    assert rc == 0
    assert capsys.readouterr().out.strip().endswith("capture.json")
    doc = json.loads((out / "capture.json").read_text())
    assert doc["seed"] == 4 and doc["fps"] == 10 and "roadside" not in doc and "gps" not in doc


def test_synth_command_reports_bad_input(tmp_path, capsys):
    rc = main(["synth", "mcity", "--out", str(tmp_path), "--dropped-frames", "0.7"])
    assert rc == 2
    assert "dropped_frames" in capsys.readouterr().err
