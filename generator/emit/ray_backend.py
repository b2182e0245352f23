"""Ray backend for ``generate``: one Ray task per capture (the ``truebox[ray]`` extra).

Which cluster: an already initialised ``ray`` session is used as is; otherwise
``ray.init()`` connects to ``RAY_ADDRESS`` when it is set (e.g.
``RAY_ADDRESS=ray://head:10001`` or ``auto``) and starts a local cluster when it
is not. Every node must see the spec files, their videos and the output folder
at the same paths (a shared filesystem); workers write the parts there, and the
driver assembles them, so the dataset bytes are the same as the local backend's.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from truebox.generator.emit.job import PartInfo, PartTask, build_part


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError("the Ray backend needs the 'ray' extra: pip install 'truebox[ray]'") from exc
    return ray


def run_parts_ray(tasks: Sequence[PartTask], workers: int, progress: bool) -> list[PartInfo | BaseException]:
    """Build the parts as Ray tasks, at most ``workers`` at once (1 CPU each); errors are returned per task."""
    ray = _import_ray()
    from tqdm import tqdm

    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(build_part)
    limit = max(1, int(workers))
    results: list[PartInfo | BaseException] = [None] * len(tasks)  # type: ignore[list-item]
    pending: dict = {}
    queue = list(enumerate(tasks))
    bar = tqdm(total=len(tasks), desc="captures (ray)", unit="capture", disable=not progress, file=sys.stderr)
    while queue or pending:
        while queue and len(pending) < limit:
            i, task = queue.pop(0)
            pending[remote.remote(task)] = i
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            i = pending.pop(ref)
            try:
                results[i] = ray.get(ref)
            except Exception as exc:  # RayTaskError wraps the worker's exception
                cause = getattr(exc, "cause", None)
                results[i] = cause if isinstance(cause, BaseException) else exc
            bar.update()
    bar.close()
    return results
