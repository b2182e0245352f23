"""COCO-style average precision for axis-aligned boxes and for quadrilaterals.

The matching and accumulation follow pycocotools' ``COCOeval`` step for step, so
the numbers are the same on the same data: detections are ranked by score
(stable), greedily matched to the unmatched truth of highest IoU at each
threshold, truth that is crowd or ignored is matched last and makes its
detections ignored, precision is made monotone and sampled at 101 recall points.
What differs is the execution: every (image, category) group of the same size is
matched at once, with one numpy step per detection rank.

Truth may carry an extra ``ignore`` flag (used by the breakdowns): ignored
truth behaves like COCO's crowd-free ignore, a detection matched to it is
neither a true nor a false positive and it does not count as a miss.

Boxes are ``[x, y, w, h]`` in image pixels (COCO); quads are ``(4, 2)`` pixel
polygons (any boundary order, convex).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from truebox.generator.evaluation.polygons import polygon_area, polygon_iou_pairs

__all__ = [
    "COCO_STATS",
    "EvalParams",
    "Instances",
    "EvalResult",
    "Evaluator",
    "bbox_iou_pairs",
    "instances_from_coco",
    "instances_from_results",
    "evaluate_coco",
    "errors_3d",
]

COCO_STATS = ("AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10", "AR100", "ARs", "ARm", "ARl")


@dataclass(frozen=True)
class EvalParams:
    """COCO evaluation settings (pycocotools' defaults for ``iouType='bbox'``).

    Attributes:
        iou_thrs: ``(T,)`` IoU thresholds.
        rec_thrs: ``(R,)`` recall sample points.
        max_dets: detections kept per image and category, ascending; the last
            one bounds the matching.
        area_rngs: ``(A, 2)`` truth area ranges, square pixels, inclusive.
        area_labels: names of the area ranges.
    """

    iou_thrs: np.ndarray = field(default_factory=lambda: np.linspace(0.5, 0.95, 10))
    rec_thrs: np.ndarray = field(default_factory=lambda: np.linspace(0.0, 1.00, 101))
    max_dets: tuple[int, ...] = (1, 10, 100)
    area_rngs: np.ndarray = field(
        default_factory=lambda: np.array([[0, 1e10], [0, 32**2], [32**2, 96**2], [96**2, 1e10]], dtype=np.float64)
    )
    area_labels: tuple[str, ...] = ("all", "small", "medium", "large")


@dataclass(frozen=True)
class Instances:
    """Truth or detections of a whole split, as parallel arrays.

    Attributes:
        image_id: ``(n,)`` int64 COCO image ids.
        category_id: ``(n,)`` int64 COCO category ids.
        geometry: ``(n, 4)`` boxes ``[x, y, w, h]`` or ``(n, K, 2)`` polygons, pixels.
        area: ``(n,)`` float64 square pixels (truth: the annotation's ``area``;
            detections: box or polygon area).
        score: ``(n,)`` float64 confidence (detections; ones for truth).
        iscrowd: ``(n,)`` bool (truth).
        ignore: ``(n,)`` bool extra ignore flag (truth).
    """

    image_id: np.ndarray
    category_id: np.ndarray
    geometry: np.ndarray
    area: np.ndarray
    score: np.ndarray
    iscrowd: np.ndarray
    ignore: np.ndarray

    def __len__(self) -> int:
        return int(self.image_id.shape[0])

    @classmethod
    def create(
        cls,
        image_id,
        category_id,
        geometry,
        *,
        area=None,
        score=None,
        iscrowd=None,
        ignore=None,
    ) -> "Instances":
        image_id = np.asarray(image_id, dtype=np.int64).reshape(-1)
        n = image_id.shape[0]
        category_id = np.asarray(category_id, dtype=np.int64).reshape(-1)
        geometry = np.asarray(geometry, dtype=np.float64)
        if geometry.size == 0:
            geometry = geometry.reshape((0, 4) if geometry.ndim < 3 else (0,) + geometry.shape[1:])
        if category_id.shape[0] != n or geometry.shape[0] != n:
            raise ValueError(
                f"instances: image_id, category_id and geometry must have the same length, "
                f"got {n}, {category_id.shape[0]}, {geometry.shape[0]}"
            )
        if not (geometry.ndim == 2 and geometry.shape[1] == 4) and not (geometry.ndim == 3 and geometry.shape[2] == 2):
            raise ValueError(f"instances: geometry must be (n, 4) xywh boxes or (n, K, 2) polygons, got {geometry.shape}")
        if area is None:
            area = geometry[:, 2] * geometry[:, 3] if geometry.ndim == 2 else (polygon_area(geometry) if n else np.zeros(0))
        ones = np.ones(n)
        zeros = np.zeros(n, dtype=bool)
        return cls(
            image_id,
            category_id,
            geometry,
            np.asarray(area, dtype=np.float64).reshape(n),
            ones if score is None else np.asarray(score, dtype=np.float64).reshape(n),
            zeros if iscrowd is None else np.asarray(iscrowd, dtype=bool).reshape(n),
            zeros if ignore is None else np.asarray(ignore, dtype=bool).reshape(n),
        )

    def with_ignore(self, ignore: np.ndarray) -> "Instances":
        """The same instances with a new extra ignore flag ``(n,)``."""
        ignore = np.asarray(ignore, dtype=bool).reshape(-1)
        if ignore.shape[0] != len(self):
            raise ValueError(f"ignore: expected {len(self)} flags, got {ignore.shape[0]}")
        return Instances(self.image_id, self.category_id, self.geometry, self.area, self.score, self.iscrowd, ignore)


def bbox_iou_pairs(dt: np.ndarray, gt: np.ndarray, crowd: np.ndarray) -> np.ndarray:
    """IoU of ``[x, y, w, h]`` boxes paired row by row, as pycocotools computes it.

    Args:
        dt: ``(n, 4)`` detection boxes, pixels.
        gt: ``(n, 4)`` truth boxes, pixels.
        crowd: ``(n,)`` bool; crowd truth divides by the detection's area.

    Returns:
        ``(n,)`` float64.
    """
    w = np.minimum(dt[:, 2] + dt[:, 0], gt[:, 2] + gt[:, 0]) - np.maximum(dt[:, 0], gt[:, 0])
    h = np.minimum(dt[:, 3] + dt[:, 1], gt[:, 3] + gt[:, 1]) - np.maximum(dt[:, 1], gt[:, 1])
    inter = w * h
    da = dt[:, 2] * dt[:, 3]
    ga = gt[:, 2] * gt[:, 3]
    union = np.where(crowd, da, da + ga - inter)
    ok = (w > 0) & (h > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, inter / np.where(ok, union, 1.0), 0.0)


def _geometry_iou(dt: np.ndarray, gt: np.ndarray, crowd: np.ndarray) -> np.ndarray:
    if dt.ndim == 2:
        return bbox_iou_pairs(dt, gt, crowd)
    return polygon_iou_pairs(dt, gt, crowd)


@dataclass(frozen=True)
class EvalResult:
    """Accumulated precision / recall and the summary numbers.

    Attributes:
        stats: pycocotools' twelve summary numbers by name (``COCO_STATS``); -1
            where undefined (no truth).
        precision: ``(T, R, K, A, M)`` interpolated precision, -1 where undefined.
        recall: ``(T, K, A, M)``.
        scores: ``(T, R, K, A, M)`` score at each recall sample.
        category_ids: ``(K,)`` the categories evaluated, ascending.
        params: the settings used.
        per_image: per image id, the number of truth, matched truth at IoU 0.5 and
            false positives at IoU 0.5 (area "all", all detections).
    """

    stats: dict[str, float]
    precision: np.ndarray
    recall: np.ndarray
    scores: np.ndarray
    category_ids: np.ndarray
    params: EvalParams
    per_image: dict[str, np.ndarray]

    def per_category_ap(self, iou_index: int | None = None) -> dict[int, float]:
        """AP per category (area "all", the largest max_dets), -1 where undefined."""
        p = self.precision[:, :, :, 0, -1]
        if iou_index is not None:
            p = p[iou_index : iou_index + 1]
        out = {}
        for k, cat in enumerate(self.category_ids):
            s = p[:, :, k]
            s = s[s > -1]
            out[int(cat)] = float(np.mean(s)) if s.size else -1.0
        return out


class Evaluator:
    """COCO matching of detections to truth; the pair IoUs are computed once.

    Settings and the data to score go to ``__init__`` (the IoUs of every
    detection-truth pair in the same image and category are computed there);
    ``evaluate(ignore=None)`` matches and accumulates, optionally with extra
    truth flagged as ignored (the breakdowns call it once per bin).

    Args:
        truth: truth instances (boxes or polygons).
        detections: detection instances of the same geometry kind.
        image_ids: the images of the split (detections on other images are an error).
        category_ids: the categories evaluated (detections of others are dropped).
        params: ``EvalParams``.
        iou_fn: ``(dt (P, ...), gt (P, ...), crowd (P,)) -> (P,)`` pair IoU;
            default: box IoU for ``(n, 4)``, polygon IoU for ``(n, K, 2)``.
    """

    def __init__(
        self,
        truth: Instances,
        detections: Instances,
        image_ids: Sequence[int],
        category_ids: Sequence[int],
        params: EvalParams | None = None,
        iou_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    ):
        self.params = params or EvalParams()
        p = self.params
        img = np.unique(np.asarray(list(image_ids), dtype=np.int64))
        cat = np.unique(np.asarray(list(category_ids), dtype=np.int64))
        self.image_ids, self.category_ids = img, cat
        unknown = ~np.isin(detections.image_id, img)
        if unknown.any():
            bad = np.unique(detections.image_id[unknown])[:5].tolist()
            raise ValueError(f"detections: image ids {bad} are not images of the truth split")
        if len(truth) and len(detections) and truth.geometry.ndim != detections.geometry.ndim:
            raise ValueError(
                f"truth geometry {truth.geometry.shape[1:]} and detection geometry "
                f"{detections.geometry.shape[1:]} are of different kinds"
            )
        iou_fn = iou_fn or _geometry_iou
        n_img = img.shape[0]

        gt_keep = np.isin(truth.image_id, img) & np.isin(truth.category_id, cat)
        dt_keep = np.isin(detections.category_id, cat)
        gt_idx = np.nonzero(gt_keep)[0]
        dt_idx = np.nonzero(dt_keep)[0]
        g_key = np.searchsorted(cat, truth.category_id[gt_idx]) * n_img + np.searchsorted(img, truth.image_id[gt_idx])
        d_key = np.searchsorted(cat, detections.category_id[dt_idx]) * n_img + np.searchsorted(
            img, detections.image_id[dt_idx]
        )
        # Truth in file order within a group; detections by score, stable.
        g_order = np.argsort(g_key, kind="stable")
        gt_idx, g_key = gt_idx[g_order], g_key[g_order]
        d_order = np.lexsort((np.arange(dt_idx.shape[0]), -detections.score[dt_idx], d_key))
        dt_idx, d_key = dt_idx[d_order], d_key[d_order]
        d_rank = _rank_in_group(d_key)
        keep = d_rank < p.max_dets[-1]
        dt_idx, d_key, d_rank = dt_idx[keep], d_key[keep], d_rank[keep]
        g_rank = _rank_in_group(g_key)

        self._truth, self._dets = truth, detections
        self._gt_idx, self._g_key, self._g_rank = gt_idx, g_key, g_rank
        self._dt_idx, self._d_key, self._d_rank = dt_idx, d_key, d_rank
        self._n_img = n_img

        groups = np.union1d(np.unique(g_key), np.unique(d_key))
        n_g = np.searchsorted(g_key, groups, "right") - np.searchsorted(g_key, groups, "left")
        n_d = np.searchsorted(d_key, groups, "right") - np.searchsorted(d_key, groups, "left")
        g_start = np.searchsorted(g_key, groups, "left")
        d_start = np.searchsorted(d_key, groups, "left")
        self._groups, self._n_g, self._n_d, self._g_start, self._d_start = groups, n_g, n_d, g_start, d_start

        # IoU of every detection-truth pair of the same group.
        pairs = n_d * n_g
        total = int(pairs.sum())
        grp = np.repeat(np.arange(groups.shape[0]), pairs)
        local = np.arange(total) - np.repeat(np.cumsum(pairs) - pairs, pairs)
        ng_rep = n_g[grp]
        self._pair_grp = grp
        self._pair_d = local // np.maximum(ng_rep, 1)
        self._pair_g = local % np.maximum(ng_rep, 1)
        di = dt_idx[d_start[grp] + self._pair_d]
        gi = gt_idx[g_start[grp] + self._pair_g]
        if total:
            self._pair_iou = iou_fn(detections.geometry[di], truth.geometry[gi], truth.iscrowd[gi])
        else:
            self._pair_iou = np.zeros(0)

    @property
    def n_pairs(self) -> int:
        """Number of detection-truth pairs whose IoU was computed."""
        return int(self._pair_iou.shape[0])

    @property
    def truth_ignored(self) -> np.ndarray:
        """``(n_truth,)`` bool: truth that is crowd, flagged ignore, or outside the evaluated images/categories."""
        kept = np.zeros(len(self._truth), dtype=bool)
        kept[self._gt_idx] = True
        return self._truth.iscrowd | self._truth.ignore | ~kept

    def evaluate(self, ignore: np.ndarray | None = None) -> EvalResult:
        """Match and accumulate.

        Args:
            ignore: optional ``(n_truth,)`` bool, truth to ignore on top of crowd
                and of the truth's own ``ignore`` flags.

        Returns:
            ``EvalResult``.
        """
        p = self.params
        truth = self._truth
        gt_ig_all = truth.iscrowd | truth.ignore
        if ignore is not None:
            ignore = np.asarray(ignore, dtype=bool).reshape(-1)
            if ignore.shape[0] != len(truth):
                raise ValueError(f"ignore: expected {len(truth)} flags, got {ignore.shape[0]}")
            gt_ig_all = gt_ig_all | ignore
        T, A = len(p.iou_thrs), len(p.area_rngs)
        thr = np.minimum(p.iou_thrs, 1 - 1e-10)
        lo, hi = p.area_rngs[:, 0], p.area_rngs[:, 1]

        gt_area = truth.area[self._gt_idx]
        gt_ig = gt_ig_all[self._gt_idx][:, None] | (gt_area[:, None] < lo) | (gt_area[:, None] > hi)  # (nG, A)
        gt_crowd = truth.iscrowd[self._gt_idx]
        n_det = self._dt_idx.shape[0]
        dt_match = np.zeros((n_det, A, T), dtype=bool)
        dt_ig = np.zeros((n_det, A, T), dtype=bool)
        gt_matched_any = np.zeros((self._gt_idx.shape[0], T), dtype=bool)

        # Bucket groups by padded size so a few crowded images do not pad all.
        nd, ng = self._n_d, self._n_g
        bucket = _pow2(nd) * 4096 + _pow2(ng)
        pair_bucket = bucket[self._pair_grp]
        for b in np.unique(bucket[(nd > 0)]):
            sel = np.nonzero((bucket == b) & (nd > 0))[0]
            D, G = int(nd[sel].max()), int(max(ng[sel].max(), 1))
            B = sel.shape[0]
            pos = np.full(self._groups.shape[0], -1)
            pos[sel] = np.arange(B)
            iou = np.zeros((B, D, G))
            pm = pair_bucket == b
            iou[pos[self._pair_grp[pm]], self._pair_d[pm], self._pair_g[pm]] = self._pair_iou[pm]
            g_slot = np.arange(G)[None, :]
            g_valid = g_slot < ng[sel][:, None]
            g_index = np.where(g_valid, self._g_start[sel][:, None] + g_slot, 0)
            if self._gt_idx.shape[0] == 0:
                g_index = np.zeros_like(g_index)
                g_valid[:] = False
                ig = np.zeros((B, A, G), dtype=bool)
                crowd = np.zeros((B, G), dtype=bool)
            else:
                ig = np.transpose(gt_ig[g_index], (0, 2, 1)) & g_valid[:, None, :]  # (B, A, G)
                crowd = gt_crowd[g_index] & g_valid
            matched = np.zeros((B, A, T, G), dtype=bool)
            d_index = self._d_start[sel][:, None] + np.arange(D)[None, :]
            d_valid = np.arange(D)[None, :] < nd[sel][:, None]
            for d in range(D):
                rows = np.nonzero(d_valid[:, d])[0]
                iou_d = iou[rows, d][:, None, None, :]  # (b, 1, 1, G)
                ok = (iou_d >= thr[None, None, :, None]) & g_valid[rows][:, None, None, :]
                ok = ok & (~matched[rows] | crowd[rows][:, None, None, :])
                ig_r = ig[rows][:, :, None, :]
                has_real = (ok & ~ig_r).any(-1, keepdims=True)
                choose = ok & (ig_r ^ has_real)
                val = np.where(choose, iou_d, -1.0)
                m = G - 1 - np.argmax(val[..., ::-1], axis=-1)  # last of the best, as pycocotools
                found = choose.any(-1)
                hit_ig = np.take_along_axis(np.broadcast_to(ig_r, choose.shape), m[..., None], -1)[..., 0]
                di = d_index[rows, d]
                dt_match[di] = found
                dt_ig[di] = found & hit_ig
                r, a, t = np.nonzero(found)
                matched[rows[r], a, t, m[r, a, t]] = True
                gi = g_index[rows[r], m[r, a, t]]
                gt_matched_any[gi[a == 0], t[a == 0]] = True
        dt_area = self._dets.area[self._dt_idx]
        dt_out = (dt_area[:, None] < lo) | (dt_area[:, None] > hi)  # (nD, A)
        dt_ig |= ~dt_match & dt_out[:, :, None]
        return self._accumulate(dt_match, dt_ig, gt_ig, gt_matched_any)

    def _accumulate(self, dt_match, dt_ig, gt_ig, gt_matched_any) -> EvalResult:
        p = self.params
        T, R, K, A, M = len(p.iou_thrs), len(p.rec_thrs), len(self.category_ids), len(p.area_rngs), len(p.max_dets)
        precision = -np.ones((T, R, K, A, M))
        recall = -np.ones((T, K, A, M))
        scores = -np.ones((T, R, K, A, M))
        d_cat = self._d_key // self._n_img
        g_cat = self._g_key // self._n_img
        score = self._dets.score[self._dt_idx]
        for k in range(K):
            dk = np.nonzero(d_cat == k)[0]  # ordered by image, then score
            gk = g_cat == k
            npig = (~gt_ig[gk]).sum(axis=0)  # (A,)
            if not gk.any() and dk.shape[0] == 0:
                continue
            for m, max_det in enumerate(p.max_dets):
                sub = dk[self._d_rank[dk] < max_det]
                order = np.argsort(-score[sub], kind="mergesort")
                sub = sub[order]
                s_sorted = score[sub]
                nd = sub.shape[0]
                for a in range(A):
                    if npig[a] == 0:
                        continue
                    match = dt_match[sub, a].T  # (T, nd)
                    ign = dt_ig[sub, a].T
                    tp = np.cumsum(match & ~ign, axis=1).astype(np.float64)
                    fp = np.cumsum(~match & ~ign, axis=1).astype(np.float64)
                    rc = tp / npig[a]
                    pr = tp / (fp + tp + np.spacing(1))
                    recall[:, k, a, m] = rc[:, -1] if nd else 0.0
                    if nd == 0:
                        precision[:, :, k, a, m] = 0.0
                        scores[:, :, k, a, m] = 0.0
                        continue
                    pr = np.maximum.accumulate(pr[:, ::-1], axis=1)[:, ::-1]
                    for t in range(T):
                        inds = np.searchsorted(rc[t], p.rec_thrs, side="left")
                        inside = inds < nd
                        ci = np.minimum(inds, nd - 1)
                        precision[t, :, k, a, m] = np.where(inside, pr[t, ci], 0.0)
                        scores[t, :, k, a, m] = np.where(inside, s_sorted[ci], 0.0)
        stats = _summarize(precision, recall, p)
        per_image = self._per_image(dt_match, dt_ig, gt_ig, gt_matched_any)
        return EvalResult(stats, precision, recall, scores, self.category_ids, p, per_image)

    def _per_image(self, dt_match, dt_ig, gt_ig, gt_matched_any) -> dict[str, np.ndarray]:
        img_rank_d = self._d_key % self._n_img
        img_rank_g = self._g_key % self._n_img
        n = self._n_img
        real_gt = ~gt_ig[:, 0]
        fp = ~dt_match[:, 0, 0] & ~dt_ig[:, 0, 0]
        return {
            "image_id": self.image_ids,
            "n_truth": np.bincount(img_rank_g[real_gt], minlength=n),
            "n_matched": np.bincount(img_rank_g[real_gt & gt_matched_any[:, 0]], minlength=n),
            "n_false_positive": np.bincount(img_rank_d[fp], minlength=n),
        }


def _pow2(x: np.ndarray) -> np.ndarray:
    return (1 << np.ceil(np.log2(np.maximum(x, 1))).astype(np.int64)).astype(np.int64)


def _rank_in_group(sorted_keys: np.ndarray) -> np.ndarray:
    if sorted_keys.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    start = np.searchsorted(sorted_keys, sorted_keys, "left")
    return np.arange(sorted_keys.shape[0]) - start


def _summarize(precision: np.ndarray, recall: np.ndarray, p: EvalParams) -> dict[str, float]:
    def mean(s):
        s = s[s > -1]
        return float(np.mean(s)) if s.size else -1.0

    m100 = p.max_dets.index(100) if 100 in p.max_dets else len(p.max_dets) - 1
    t50 = int(np.argmin(np.abs(p.iou_thrs - 0.5)))
    t75 = int(np.argmin(np.abs(p.iou_thrs - 0.75)))
    stats = {
        "AP": mean(precision[:, :, :, 0, m100]),
        "AP50": mean(precision[t50, :, :, 0, m100]),
        "AP75": mean(precision[t75, :, :, 0, m100]),
        "APs": mean(precision[:, :, :, 1, m100]),
        "APm": mean(precision[:, :, :, 2, m100]),
        "APl": mean(precision[:, :, :, 3, m100]),
    }
    for m, md in enumerate(p.max_dets):
        stats[f"AR{md}"] = mean(recall[:, :, 0, m])
    stats.update(ARs=mean(recall[:, :, 1, m100]), ARm=mean(recall[:, :, 2, m100]), ARl=mean(recall[:, :, 3, m100]))
    return stats


def instances_from_coco(coco: dict) -> Instances:
    """Truth boxes of a COCO dict (``annotations`` with ``image_id, category_id, bbox``; ``area`` and ``iscrowd`` optional)."""
    anns = coco.get("annotations")
    if anns is None:
        raise ValueError("COCO truth: missing key 'annotations'")
    try:
        boxes = np.array([a["bbox"] for a in anns], dtype=np.float64).reshape(-1, 4)
        img = [a["image_id"] for a in anns]
        cat = [a["category_id"] for a in anns]
    except KeyError as e:
        raise ValueError(f"COCO truth: an annotation lacks key {e}") from None
    area = np.array([a.get("area", b[2] * b[3]) for a, b in zip(anns, boxes)], dtype=np.float64)
    crowd = np.array([bool(a.get("iscrowd", 0)) for a in anns], dtype=bool)
    return Instances.create(img, cat, boxes, area=area, iscrowd=crowd)


def instances_from_results(results: Sequence[dict]) -> Instances:
    """Detections in COCO results format (``image_id, category_id, bbox, score``)."""
    try:
        boxes = np.array([r["bbox"] for r in results], dtype=np.float64).reshape(-1, 4)
        img = [r["image_id"] for r in results]
        cat = [r["category_id"] for r in results]
        score = [r["score"] for r in results]
    except KeyError as e:
        raise ValueError(f"COCO results: a detection lacks key {e}") from None
    return Instances.create(img, cat, boxes, score=score)


def evaluate_coco(coco: dict, results: Sequence[dict] | Instances, params: EvalParams | None = None) -> EvalResult:
    """Box AP of COCO results against a COCO truth dict, equal to pycocotools' ``COCOeval(..., 'bbox')``.

    Args:
        coco: COCO truth (``images``, ``annotations``, ``categories``).
        results: detections in COCO results format, or ``Instances``.
        params: settings (pycocotools' defaults).
    """
    truth = instances_from_coco(coco)
    dets = results if isinstance(results, Instances) else instances_from_results(results)
    img_ids = [im["id"] for im in coco.get("images", [])]
    cat_ids = [c["id"] for c in coco.get("categories", [])]
    return Evaluator(truth, dets, img_ids, cat_ids, params).evaluate()


def errors_3d(
    truth_image: np.ndarray,
    truth_category: np.ndarray,
    truth_center_m: np.ndarray,
    truth_size_lwh_m: np.ndarray,
    truth_yaw_rad: np.ndarray,
    det_image: np.ndarray,
    det_category: np.ndarray,
    det_score: np.ndarray,
    det_center_m: np.ndarray,
    det_size_lwh_m: np.ndarray,
    det_yaw_rad: np.ndarray,
    distance_threshold_m: float = 2.0,
) -> dict[str, float]:
    """nuScenes-style true-positive errors of 3D boxes in the camera frame.

    Detections are taken by decreasing score and matched to the nearest
    unmatched truth of the same image and category whose bird's-eye centre
    distance (camera x and z, metres; y is down) is below the threshold, as the
    nuScenes detection benchmark matches. Over the matched pairs:

    - ATE: mean bird's-eye centre distance, metres;
    - ASE: mean 1 - IoU of the two boxes once centred and aligned (sizes only);
    - AOE: mean absolute yaw difference wrapped to [0, pi], radians.

    Args:
        truth_*: ``(n,)`` ids, ``(n, 3)`` centres (camera frame, metres), ``(n, 3)``
            length/width/height (metres), ``(n,)`` yaw about the camera y axis.
        det_*: the same for detections, plus ``(m,)`` scores.

    Returns:
        ``{"ATE": m, "ASE": ..., "AOE": rad, "n_matched": k, "n_truth": n, "n_detections": m}``;
        the errors are NaN when nothing matched.
    """
    tc = np.asarray(truth_center_m, np.float64).reshape(-1, 3)
    dc = np.asarray(det_center_m, np.float64).reshape(-1, 3)
    ts = np.asarray(truth_size_lwh_m, np.float64).reshape(-1, 3)
    ds = np.asarray(det_size_lwh_m, np.float64).reshape(-1, 3)
    ty = np.asarray(truth_yaw_rad, np.float64).reshape(-1)
    dy = np.asarray(det_yaw_rad, np.float64).reshape(-1)
    ti = np.asarray(truth_image).reshape(-1)
    tk = np.asarray(truth_category).reshape(-1)
    di = np.asarray(det_image).reshape(-1)
    dk = np.asarray(det_category).reshape(-1)
    valid_t = np.isfinite(tc).all(1) & np.isfinite(ts).all(1) & np.isfinite(ty)
    groups: dict[tuple[int, int], np.ndarray] = {}
    for key in set(zip(ti[valid_t].tolist(), tk[valid_t].tolist())):
        groups[key] = np.nonzero(valid_t & (ti == key[0]) & (tk == key[1]))[0]
    used = np.zeros(tc.shape[0], dtype=bool)
    pairs = []
    for d in np.argsort(-np.asarray(det_score, np.float64), kind="stable"):
        cand = groups.get((int(di[d]), int(dk[d])))
        if cand is None:
            continue
        cand = cand[~used[cand]]
        if cand.shape[0] == 0:
            continue
        dist = np.hypot(tc[cand, 0] - dc[d, 0], tc[cand, 2] - dc[d, 2])
        j = int(np.argmin(dist))
        if dist[j] < distance_threshold_m:
            used[cand[j]] = True
            pairs.append((d, cand[j]))
    out = {"n_matched": len(pairs), "n_truth": int(valid_t.sum()), "n_detections": int(dc.shape[0])}
    if not pairs:
        return {"ATE": float("nan"), "ASE": float("nan"), "AOE": float("nan"), **out}
    d_idx, t_idx = np.array(pairs).T
    ate = np.hypot(tc[t_idx, 0] - dc[d_idx, 0], tc[t_idx, 2] - dc[d_idx, 2])
    inter = np.prod(np.minimum(ts[t_idx], ds[d_idx]), axis=1)
    union = np.prod(ts[t_idx], axis=1) + np.prod(ds[d_idx], axis=1) - inter
    ase = 1.0 - inter / np.maximum(union, 1e-12)
    diff = np.abs((dy[d_idx] - ty[t_idx] + np.pi) % (2 * np.pi) - np.pi)
    return {"ATE": float(ate.mean()), "ASE": float(ase.mean()), "AOE": float(diff.mean()), **out}
