"""Leak-free train/val/test splits.

A split never separates adjacent frames of one vehicle: either a whole capture
goes to one split (rule ``capture``), or a capture is cut into long contiguous
time blocks, each block going to one split, with a guard band around every
boundary between blocks of different splits dropped (rule ``block``).

Assignment is by hash (sha256 of the seed, capture id and block index mapped to
[0, 1) against the cumulative split fractions), so a capture's split does not
change when other captures are added to the job.

Rule strings (``--split-rule``)::

    capture                                   train 0.8, val 0.1, test 0.1
    capture:train=0.7,val=0.15,test=0.15
    block:block_s=60,gap_s=5,train=0.8,test=0.2
    single:train                              everything in one split
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

KINDS = ("capture", "block", "single")
DEFAULT_FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}


class SplitRuleError(ValueError):
    """A split rule string that cannot be used."""


@dataclass(frozen=True)
class SplitRule:
    """How frames are assigned to splits.

    Attributes:
        kind: ``capture``, ``block`` or ``single``.
        fractions: split name -> share in (0, 1], summing to 1, in this order.
        block_s: block length, seconds (``block`` only).
        gap_s: frames closer than this to a boundary between blocks of different
            splits are dropped, seconds (``block`` only); set it at least to the
            time a vehicle stays in view to keep every track in one split.
        seed: mixed into the hash, so another seed draws another assignment.
    """

    kind: str = "capture"
    fractions: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_FRACTIONS))
    block_s: float = 60.0
    gap_s: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SplitRuleError(f"split rule kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        if not self.fractions:
            raise SplitRuleError("split rule: expected at least one split")
        for name, frac in self.fractions.items():
            if not name.isidentifier():
                raise SplitRuleError(f"split name {name!r}: expected letters, digits and _")
            if not (0 < frac <= 1):
                raise SplitRuleError(f"split {name!r}: fraction must be in (0, 1], got {frac}")
        if not math.isclose(sum(self.fractions.values()), 1.0, abs_tol=1e-6):
            raise SplitRuleError(f"split fractions must sum to 1, got {sum(self.fractions.values())} ({self.fractions})")
        if self.kind == "block" and not (self.block_s > 0 and self.gap_s >= 0):
            raise SplitRuleError(f"block rule: expected block_s > 0 and gap_s >= 0, got {self.block_s}, {self.gap_s}")

    @property
    def splits(self) -> list[str]:
        return list(self.fractions)

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "fractions": dict(self.fractions), "seed": self.seed}
        if self.kind == "block":
            out.update(block_s=self.block_s, gap_s=self.gap_s)
        return out

    def describe(self) -> str:
        fr = ", ".join(f"{k} {v:g}" for k, v in self.fractions.items())
        if self.kind == "capture":
            return f"whole captures to one split by sha256(seed, capture_id) against cumulative fractions ({fr})"
        if self.kind == "single":
            return f"every frame to split {self.splits[0]!r}"
        return (
            f"contiguous {self.block_s:g} s blocks of each capture to one split by sha256(seed, capture_id, block) "
            f"against cumulative fractions ({fr}); frames within {self.gap_s:g} s of a boundary between "
            "blocks of different splits are dropped"
        )

    def _draw(self, *key: object) -> str:
        digest = hashlib.sha256("\x1f".join(str(k) for k in (self.seed, *key)).encode()).digest()
        u = int.from_bytes(digest[:8], "big") / 2**64
        acc = 0.0
        names = self.splits
        for name in names:
            acc += self.fractions[name]
            if u < acc:
                return name
        return names[-1]

    def assign(self, capture_id: str, time_s: np.ndarray) -> np.ndarray:
        """Split of every frame of one capture.

        Args:
            capture_id: the capture's id.
            time_s: ``(n,)`` frame times on the capture's drone clock, seconds;
                blocks are ``[k * block_s, (k + 1) * block_s)``.

        Returns:
            ``(n,)`` object array of split names; ``None`` where a frame falls
            in a guard band and is left out.
        """
        t = np.asarray(time_s, dtype=np.float64).ravel()
        out = np.empty(t.shape[0], dtype=object)
        if self.kind == "single":
            out[:] = self.splits[0]
            return out
        if self.kind == "capture":
            out[:] = self._draw(capture_id)
            return out
        if t.size == 0:
            return out
        # blocks count from t = 0 of the clock given, so the frames table (drone_time_s)
        # and the tracks table (drone time_s) of a capture fall into the same blocks
        t0 = 0.0
        block = np.floor((t - t0) / self.block_s).astype(np.int64)
        names = {b: self._draw(capture_id, b) for b in np.unique(block).tolist()}
        out[:] = [names[b] for b in block.tolist()]
        # guard bands: around each boundary whose two sides differ
        for b in sorted(names):
            if b + 1 in names and names[b] != names[b + 1]:
                edge = t0 + (b + 1) * self.block_s
                out[np.abs(t - edge) < self.gap_s] = None
        return out


def parse_split_rule(text: str, seed: int = 0) -> SplitRule:
    """Parse a ``--split-rule`` string (see the module docstring)."""
    text = text.strip()
    kind, _, rest = text.partition(":")
    if kind not in KINDS:
        raise SplitRuleError(f"split rule {text!r}: expected it to start with one of {', '.join(KINDS)}")
    if kind == "single":
        name = rest.strip() or "train"
        return SplitRule(kind="single", fractions={name: 1.0}, seed=seed)
    fractions: dict[str, float] = {}
    opts: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise SplitRuleError(f"split rule {text!r}: expected key=value, got {item!r}")
        try:
            num = float(val.rstrip("s")) if key in ("block_s", "gap_s") else float(val)
        except ValueError:
            raise SplitRuleError(f"split rule {text!r}: {key} must be a number, got {val!r}") from None
        if key in ("block_s", "gap_s"):
            if kind != "block":
                raise SplitRuleError(f"split rule {text!r}: {key} applies to the block rule only")
            opts[key] = num
        else:
            fractions[key] = num
    return SplitRule(kind=kind, fractions=fractions or dict(DEFAULT_FRACTIONS), seed=seed, **opts)
