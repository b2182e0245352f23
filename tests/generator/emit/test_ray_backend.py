import os
from pathlib import Path

import pytest

from emit.conftest import BLOCK_RULE, tree_bytes
from emit.fakes import LABELLER, write_spec
from truebox.generator.emit import job as J

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # starting a local Ray cluster dominates


@pytest.fixture(scope="module")
def local_ray():
    tests_dir = str(Path(__file__).resolve().parents[1])  # makes emit.fakes importable on the workers
    path = os.pathsep.join([tests_dir, os.environ.get("PYTHONPATH", "")]).strip(os.pathsep)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield
    ray.shutdown()


def test_ray_backend_writes_the_same_bytes_as_local(local_ray, dataset, spec_paths, tmp_path):
    J.generate(spec_paths, tmp_path / "ray", backend="ray", workers=2, labeller=LABELLER, split_rule=BLOCK_RULE, max_shard_rows=20)
    assert tree_bytes(tmp_path / "ray") == tree_bytes(dataset)


def test_ray_backend_names_a_failing_capture(local_ray, spec_paths, tmp_path):
    bad = write_spec(tmp_path / "more", "broken2")
    with pytest.raises(J.GenerateError, match=r"(?s)broken2.*failed on purpose"):
        J.generate([spec_paths[0], bad], tmp_path / "out", backend="ray", workers=2, labeller=LABELLER, split_rule=BLOCK_RULE)
