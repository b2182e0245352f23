import shutil
from pathlib import Path

import pytest

from emit.fakes import LABELLER, write_spec
from truebox.generator.emit.job import generate

BLOCK_RULE = "block:block_s=1,gap_s=0.3,train=0.6,test=0.4"


@pytest.fixture(scope="session")
def spec_paths(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("specs")
    return [write_spec(folder, f"cap{i}", seed=i) for i in range(3)]


@pytest.fixture(scope="session")
def dataset(tmp_path_factory, spec_paths) -> Path:
    """A finished dataset of three fake captures, block split into train/test, small shards."""
    out = tmp_path_factory.mktemp("dataset")
    generate(spec_paths, out, labeller=LABELLER, split_rule=BLOCK_RULE, max_shard_rows=20)
    return out


@pytest.fixture
def dataset_copy(dataset, tmp_path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(dataset, dst)
    return dst


def tree_bytes(folder: Path) -> dict[str, bytes]:
    """Every file of a dataset folder except the cache, by relative path."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and ".cache" not in p.relative_to(folder).parts
    }
