"""truebox.generator.emit: the dataset on disk.

Parquet shards in the Hugging Face ``datasets`` layout (``data/`` frames,
``tracks/`` drone-view tracks), COCO files per split, and a manifest, written by
jobs that can be killed and resumed: every file goes to a temporary name and is
renamed when complete, and a rerun skips what is complete (checked by hash).

Public entry points: :func:`generate` (``truebox generate``) and
:func:`validate_dataset` (``truebox validate``), imported on first use so that
``import truebox.generator.emit.shards`` stays light.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "generate": "truebox.generator.emit.job",
    "Manifest": "truebox.generator.emit.manifest",
    "validate_dataset": "truebox.generator.emit.validate",
}

__all__ = list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
