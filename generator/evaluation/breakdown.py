"""AP broken down by truth attributes: occlusion, truncation, distance, speed, yaw rate.

Rule (as COCO's area ranges): to score bin b of attribute X, truth whose X is
outside b - or unknown - is *ignored*: a detection matched to it is neither a
true nor a false positive, and it is not a miss. Truth inside b is scored as
usual. A detection that matches no truth at all counts as a false positive in
every bin, since a detection has no attribute of its own to bin it by. So a
bin's AP answers "how well are the vehicles of this kind found", with the
detector's spurious boxes charged to every bin alike.

Attributes come from the ``truebox`` extension of each COCO annotation
(``schemas.coco``): ``occlusion_level``, ``truncation``, ``visible_fraction``,
``distance_m`` and, from ``kinematics``, ``speed_mps`` and ``|yaw_rate_radps|``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from truebox.generator.evaluation.metrics import Evaluator
from truebox.schemas import coco as C
from truebox.schemas import frames as F

__all__ = ["Bin", "DEFAULT_BINS", "BreakdownRow", "truth_attributes", "compute_breakdown"]


@dataclass(frozen=True)
class Bin:
    """Half-open interval ``lo <= value < hi`` of one attribute, with a label."""

    label: str
    lo: float
    hi: float

    def contains(self, values: np.ndarray) -> np.ndarray:
        return (values >= self.lo) & (values < self.hi)


INF = float("inf")
ABS_YAW_RATE = "abs_yaw_rate_radps"

DEFAULT_BINS: dict[str, tuple[Bin, ...]] = {
    F.OBJ_OCCLUSION_LEVEL: (
        Bin("0 fully visible", 0, 0.5), Bin("1 partly occluded", 0.5, 1.5),
        Bin("2 largely occluded", 1.5, 2.5), Bin("3 unknown", 2.5, 3.5),
    ),
    F.OBJ_TRUNCATION: (Bin("none (<1%)", 0, 0.01), Bin("1-30%", 0.01, 0.3), Bin(">=30%", 0.3, INF)),
    F.OBJ_DISTANCE_M: (Bin("0-20 m", 0, 20), Bin("20-40 m", 20, 40), Bin("40-80 m", 40, 80), Bin(">=80 m", 80, INF)),
    F.OBJ_SPEED_MPS: (
        Bin("stopped (<0.5 m/s)", 0, 0.5), Bin("0.5-5 m/s", 0.5, 5), Bin("5-10 m/s", 5, 10), Bin(">=10 m/s", 10, INF),
    ),
    ABS_YAW_RATE: (Bin("straight (<0.05 rad/s)", 0, 0.05), Bin("0.05-0.2 rad/s", 0.05, 0.2), Bin("turning (>=0.2 rad/s)", 0.2, INF)),
}  # fmt: skip


def truth_attributes(annotations: Sequence[dict]) -> dict[str, np.ndarray]:
    """Per-annotation attributes from the ``truebox`` extension, NaN where absent.

    Returns:
        attribute name -> ``(n_annotations,)`` float64, for the names of ``DEFAULT_BINS``.
    """
    n = len(annotations)
    out = {name: np.full(n, np.nan) for name in DEFAULT_BINS}

    def num(v):
        try:
            f = float(v)
        except (TypeError, ValueError):
            return np.nan
        return f

    for i, a in enumerate(annotations):
        ext = a.get(C.EXTENSION_KEY) or {}
        for key in (F.OBJ_OCCLUSION_LEVEL, F.OBJ_TRUNCATION, F.OBJ_DISTANCE_M):
            if key in ext:
                out[key][i] = num(ext[key])
        kin = ext.get(C.EXT_KINEMATICS) or {}
        if F.OBJ_SPEED_MPS in kin:
            out[F.OBJ_SPEED_MPS][i] = num(kin[F.OBJ_SPEED_MPS])
        if F.OBJ_YAW_RATE_RADPS in kin:
            out[ABS_YAW_RATE][i] = abs(num(kin[F.OBJ_YAW_RATE_RADPS]))
    return out


@dataclass(frozen=True)
class BreakdownRow:
    """AP of one bin: ``n_truth`` vehicles in the bin; AP, AP50, AR100 as COCO (area all)."""

    attribute: str
    label: str
    n_truth: int
    AP: float
    AP50: float
    AR100: float


def compute_breakdown(
    evaluator: Evaluator,
    attributes: Mapping[str, np.ndarray],
    bins: Mapping[str, Sequence[Bin]] = DEFAULT_BINS,
) -> list[BreakdownRow]:
    """AP per bin of each attribute (see the module docstring for the ignore rule).

    Args:
        evaluator: built on the split's truth (in annotation order) and the detections.
        attributes: name -> ``(n_truth,)`` values, NaN where unknown.
        bins: name -> bins; attributes with no known value are skipped.
    """
    rows = []
    for name, bin_list in bins.items():
        values = attributes.get(name)
        if values is None or not np.isfinite(values).any():
            continue
        values = np.asarray(values, dtype=np.float64)
        for b in bin_list:
            inside = b.contains(values)  # NaN compares False: unknown is ignored
            n_in = int((inside & ~evaluator.truth_ignored).sum())
            if n_in == 0:
                continue
            res = evaluator.evaluate(ignore=~inside)
            rows.append(BreakdownRow(name, b.label, n_in, res.stats["AP"], res.stats["AP50"], res.stats["AR100"]))
    return rows
