"""The evaluation report: JSON, Markdown and HTML with PR curves and a gallery.

``Report.write(out_dir)`` writes

- ``report.json``: every number (COCO ones under ``"coco"`` with pycocotools' names),
- ``detections.json``: the detections in COCO results format (image ids of the
  split's COCO file; ``quad_px`` added for oriented detectors),
- ``report.md`` and ``report.html``: tables, ``pr_curves.png`` and
  ``gallery/*.png`` (the frames with the most misses and false positives, truth
  in green, detections in red).

Every file is written under a temporary name and renamed.
"""

from __future__ import annotations

import html
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from truebox.generator.evaluation.breakdown import BreakdownRow
from truebox.generator.evaluation.metrics import EvalResult, Evaluator, Instances, instances_from_coco

__all__ = ["Report", "GALLERY_SCORE"]

# Detections drawn in the gallery and counted when ranking its frames.
GALLERY_SCORE = 0.25


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return None if math.isnan(v) else v
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        return _clean(v.item())
    return v


@dataclass(frozen=True)
class Report:
    """Result of ``evaluate``.

    Attributes:
        model, adapter, split: what was scored.
        n_images, n_truth, n_detections: counts.
        coco: pycocotools' summary numbers by name (``AP`` ... ``ARl``); -1 where undefined.
        per_category: category name -> AP (IoU .50:.95).
        quad: the same numbers with polygon IoU on quads (oriented detectors), or None.
        breakdown: AP by attribute bins (``breakdown`` module).
        errors_3d: nuScenes-style ATE / ASE / AOE when detections carry 3D boxes, or None.
        class_map: model class -> category name used.
        timing: ``inference_s``, ``total_s``, ``metrics_s``, ``images_per_s``.
        box_result, quad_result: full precision/recall arrays.
        detections: COCO results list.
        split_data: the ``EvalSplit`` scored (for the gallery).
        category_names: category id -> name.
    """

    model: str
    adapter: str
    split: str
    n_images: int
    n_truth: int
    n_detections: int
    coco: dict[str, float]
    per_category: dict[str, float]
    quad: dict[str, float] | None
    breakdown: list[BreakdownRow]
    errors_3d: dict | None
    class_map: dict[int, str]
    timing: dict[str, float]
    box_result: EvalResult | None = field(default=None, repr=False)
    quad_result: EvalResult | None = field(default=None, repr=False)
    detections: list[dict] = field(default_factory=list, repr=False)
    split_data: Any = field(default=None, repr=False)
    category_names: dict[int, str] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """The JSON-able numbers (no arrays, no detections)."""
        out = {
            "model": self.model, "adapter": self.adapter, "split": self.split,
            "n_images": self.n_images, "n_truth": self.n_truth, "n_detections": self.n_detections,
            "coco": self.coco, "per_category_AP": self.per_category, "quad": self.quad,
            "breakdown": [asdict(r) for r in self.breakdown], "errors_3d": self.errors_3d,
            "class_map": self.class_map, "timing": self.timing,
            "breakdown_rule": "truth outside the bin (or with the attribute unknown) is ignored as COCO ignores; "
            "unmatched detections are false positives in every bin",
        }  # fmt: skip
        if self.box_result is not None:
            out["pr_curves"] = self._curves()
        return _clean(out)

    def _curves(self) -> dict:
        r = self.box_result
        p = r.params
        t50 = int(np.argmin(np.abs(p.iou_thrs - 0.5)))
        t75 = int(np.argmin(np.abs(p.iou_thrs - 0.75)))
        curves = {"recall": p.rec_thrs.round(4).tolist()}
        for k, cid in enumerate(r.category_ids):
            name = self.category_names.get(int(cid), str(cid))
            prec50 = r.precision[t50, :, k, 0, -1]
            if (prec50 > -1).any():
                curves[name] = {"IoU50": prec50.round(5).tolist(), "IoU75": r.precision[t75, :, k, 0, -1].round(5).tolist()}
        return curves

    def write(self, out_dir: str | Path, gallery: int = 6) -> Path:
        """Write report.json, detections.json, report.md, report.html and figures to ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        _atomic_write(out / "report.json", json.dumps(self.to_dict(), indent=2).encode())
        _atomic_write(out / "detections.json", json.dumps(self.detections).encode())
        figures = []
        if self.box_result is not None:
            figures.append(self._plot_curves(out / "pr_curves.png"))
        worst = self._gallery(out / "gallery", gallery) if self.split_data is not None and gallery > 0 else []
        _atomic_write(out / "report.md", self._markdown(figures, worst).encode())
        _atomic_write(out / "report.html", self._html(figures, worst).encode())
        return out

    # -- figures -------------------------------------------------------------

    def _plot_curves(self, path: Path) -> str:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        curves = self._curves()
        rec = np.asarray(curves.pop("recall"))
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, key in zip(axes, ("IoU50", "IoU75")):
            for name, c in curves.items():
                ax.plot(rec, np.clip(c[key], 0, None), label=name)
            ax.set_title(f"precision-recall, IoU {key[3:5]}%")
            ax.set_xlabel("recall")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1.02)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("precision")
        if curves:
            axes[1].legend(loc="lower left", fontsize=8)
        fig.tight_layout()
        tmp = path.with_name(f".{path.name}.tmp")
        fig.savefig(tmp, format="png", dpi=100)
        plt.close(fig)
        os.replace(tmp, path)
        return path.name

    def _gallery(self, folder: Path, count: int) -> list[dict]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Polygon, Rectangle

        data = self.split_data
        coco = data.coco
        truth = instances_from_coco(coco)
        dets = [d for d in self.detections if d["score"] >= GALLERY_SCORE]
        det_inst = Instances.create(
            [d["image_id"] for d in dets], [d["category_id"] for d in dets],
            np.array([d["bbox"] for d in dets]).reshape(-1, 4), score=[d["score"] for d in dets],
        )  # fmt: skip
        res = Evaluator(truth, det_inst, [im["id"] for im in coco["images"]], [c["id"] for c in coco["categories"]]).evaluate()
        pi = res.per_image
        errors = (pi["n_truth"] - pi["n_matched"]) + pi["n_false_positive"]
        order = np.argsort(-errors, kind="stable")[:count]
        order = order[errors[order] > 0]
        folder.mkdir(parents=True, exist_ok=True)
        images = {im["id"]: im for im in coco["images"]}
        anns_of: dict[int, list] = {}
        for a in coco["annotations"]:
            anns_of.setdefault(a["image_id"], []).append(a)
        dets_of: dict[int, list] = {}
        for d in dets:
            dets_of.setdefault(d["image_id"], []).append(d)
        worst = []
        for i in order:
            img_id = int(pi["image_id"][i])
            im = images[img_id]
            rgb = data.load_image(im)
            h, w = rgb.shape[:2]
            zoom = max(1.0, 640.0 / w)  # small frames are drawn larger so labels stay legible
            fig = plt.figure(figsize=(w * zoom / 100, h * zoom / 100), dpi=100)
            ax = fig.add_axes([0, 0, 1, 1])
            ax.imshow(rgb)
            ax.set_axis_off()
            for a in anns_of.get(img_id, []):
                x, y, bw, bh = a["bbox"]
                ax.add_patch(Rectangle((x, y), bw, bh, fill=False, ec="lime", lw=1.2))
                q = (a.get("truebox") or {}).get("quad_px")
                if q is not None:
                    ax.add_patch(Polygon(np.asarray(q), closed=True, fill=False, ec="lime", lw=0.8, ls="--"))
            for d in dets_of.get(img_id, []):
                x, y, bw, bh = d["bbox"]
                ax.add_patch(Rectangle((x, y), bw, bh, fill=False, ec="red", lw=1.0))
                if "quad_px" in d:
                    ax.add_patch(Polygon(np.asarray(d["quad_px"]), closed=True, fill=False, ec="red", lw=0.8, ls="--"))
                name = self.category_names.get(d["category_id"], str(d["category_id"]))
                ax.text(x, y - 2, f"{name} {d['score']:.2f}", color="red", fontsize=6)
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
            name = f"image_{img_id}.png"
            tmp = folder / f".{name}.tmp"
            fig.savefig(tmp, format="png", dpi=100)
            plt.close(fig)
            os.replace(tmp, folder / name)
            worst.append({
                "image_id": img_id, "file_name": im["file_name"], "png": f"gallery/{name}",
                "missed": int(pi["n_truth"][i] - pi["n_matched"][i]), "false_positives": int(pi["n_false_positive"][i]),
            })  # fmt: skip
        return worst

    # -- pages ---------------------------------------------------------------

    def _tables(self) -> list[tuple[str, list[str], list[list[str]]]]:
        def f(v):
            return "n/a" if v is None or (isinstance(v, float) and (math.isnan(v) or v < 0)) else f"{v:.4f}"

        names = list(self.coco)
        tables = [("COCO box metrics", ["metric"] + names, [["box"] + [f(self.coco[k]) for k in names]])]
        if self.quad is not None:
            tables[0][2].append(["quad (polygon IoU)"] + [f(self.quad[k]) for k in names])
        if self.per_category:
            tables.append(("AP per category", ["category", "AP"], [[k, f(v)] for k, v in self.per_category.items()]))
        if self.breakdown:
            tables.append((
                "AP by truth attribute (truth outside the bin ignored; unmatched detections are false positives in every bin)",
                ["attribute", "bin", "truth", "AP", "AP50", "AR100"],
                [[r.attribute, r.label, str(r.n_truth), f(r.AP), f(r.AP50), f(r.AR100)] for r in self.breakdown],
            ))  # fmt: skip
        if self.errors_3d is not None:
            e = self.errors_3d
            tables.append(("3D errors (nuScenes-style, 2 m match)", ["ATE m", "ASE", "AOE rad", "matched", "truth"],
                           [[f(e["ATE"]), f(e["ASE"]), f(e["AOE"]), str(e["n_matched"]), str(e["n_truth"])]]))  # fmt: skip
        t = self.timing
        tables.append(("Timing", ["inference s", "images/s", "total s", "metrics s"],
                       [[f"{t['inference_s']:.2f}", f"{t['images_per_s']:.1f}", f"{t['total_s']:.2f}", f"{t['metrics_s']:.2f}"]]))  # fmt: skip
        return tables

    def _header(self) -> str:
        return (f"model `{self.model}`, adapter `{self.adapter}`, split `{self.split}`: {self.n_images} images, "
                f"{self.n_truth} truth boxes, {self.n_detections} detections")  # fmt: skip

    def _markdown(self, figures: list[str], worst: list[dict]) -> str:
        lines = ["# Detector evaluation", "", self._header().replace("`", "`"), ""]
        for title, head, rows in self._tables():
            lines += [f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
            lines.append("")
        for fig in figures:
            lines += [f"![{fig}]({fig})", ""]
        if worst:
            lines += ["## Worst frames (truth green, detections red, score >= %.2f)" % GALLERY_SCORE, ""]
            for w in worst:
                lines += [f"image {w['image_id']} (`{w['file_name']}`): {w['missed']} missed, {w['false_positives']} false positives", "",
                          f"![image {w['image_id']}]({w['png']})", ""]  # fmt: skip
        return "\n".join(lines)

    def _html(self, figures: list[str], worst: list[dict]) -> str:
        e = html.escape
        parts = ["<!doctype html><html><head><meta charset='utf-8'><title>Detector evaluation</title>",
                 "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:1.5em}"
                 "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}img{max-width:100%}</style></head><body>",
                 "<h1>Detector evaluation</h1>", f"<p>{e(self._header().replace('`', ''))}</p>"]  # fmt: skip
        for title, head, rows in self._tables():
            parts.append(f"<h2>{e(title)}</h2><table><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows]
            parts.append("</table>")
        for fig in figures:
            parts.append(f"<img src='{e(fig)}' alt='{e(fig)}'>")
        if worst:
            parts.append(f"<h2>Worst frames (truth green, detections red, score &ge; {GALLERY_SCORE:.2f})</h2>")
            for w in worst:
                parts.append(f"<p>image {w['image_id']} ({e(w['file_name'])}): {w['missed']} missed, "
                             f"{w['false_positives']} false positives</p><img src='{e(w['png'])}'>")  # fmt: skip
        parts.append("</body></html>")
        return "\n".join(parts)
