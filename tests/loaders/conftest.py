import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from shardgen import write_shards  # noqa: E402


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory):
    """Two shards (23 + 17 rows, row groups of 5) of seeded frames; returns (folder, rows written)."""
    folder = tmp_path_factory.mktemp("frames")
    _, rows = write_shards(folder, np.random.default_rng(7))
    return folder, rows


@pytest.fixture
def dataset_copy(dataset_dir, tmp_path):
    """A private copy of the dataset folder, for tests that damage it."""
    folder, rows = dataset_dir
    dst = tmp_path / "copy"
    shutil.copytree(folder, dst)
    return dst, rows
