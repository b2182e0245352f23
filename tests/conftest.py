"""Shared pytest fixtures, rendered once per run: seeded synthetic captures with exact truth; the real data.

``synth_capture_small``: the mcity scene (the truck turning left, the standing
car, roadside camera, GPS) at 640x360, 2.5 s at 30 fps, starting as the truck
turns left. ``synth_random_small``: five vehicles of mixed classes
(two side by side, one that stops and stays, one creeping) at 640x360.
Each fixture returns the Path of the capture's ``capture.json``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SMALL = dict(size=(640, 360), seconds=2.5, fps=30.0, roadside_size=(640, 360), preset="veryfast", threads=1)


def realdata_dir() -> Path:
    """The VCI-DUT folder (env TRUEBOX_REALDATA, else <repo>/../shared/realdata), or skip the test."""
    from truebox.generator.synth import realdata_root

    try:
        return realdata_root()
    except FileNotFoundError as exc:
        pytest.skip(f"real drone data not available: {exc}")


@pytest.fixture(scope="session")
def synth_capture_small(tmp_path_factory) -> Path:
    from truebox.generator.synth import render_capture

    out = tmp_path_factory.mktemp("synth_mcity_small")
    return render_capture("mcity", out, seed=7, start_s=5.0, **SMALL)


@pytest.fixture(scope="session")
def synth_random_small(tmp_path_factory) -> Path:
    from truebox.generator.synth import render_capture

    out = tmp_path_factory.mktemp("synth_random_small")
    return render_capture("random", out, seed=3, n_vehicles=5, **SMALL)


@pytest.fixture(scope="session")
def realdata_path() -> Path:
    """Fixture form of :func:`realdata_dir` (skips the test when the real data is missing)."""
    return realdata_dir()
