"""Synthetic captures with exact truth: the demo, test and benchmark material of every stage.

``render_capture("mcity", out_dir, size=(960, 540), seconds=3)`` writes a capture
folder (spec, drone video, plate, truth tables, roadside camera, GPS);
``load_truth(out_dir)`` reads its exact tracks table.
"""

from truebox.generator.synth.capture import realdata_root, render_capture
from truebox.generator.synth.scenarios import SCENARIOS, ScenarioConfig, scenario_config
from truebox.generator.synth.truth import load_truth, load_truth_frames

__all__ = ["render_capture", "load_truth", "load_truth_frames", "realdata_root", "scenario_config", "ScenarioConfig", "SCENARIOS"]
