"""Score trained roadside detectors against the drone-derived truth.

``evaluate(model, dataset)`` runs an ONNX model (or a session, or a Python
callable) over a dataset split and returns a ``Report``; ``truebox evaluate``
is the command line. Importing this package pulls in numpy and the schemas
only: onnxruntime, OpenCV (image decoding) and matplotlib are imported when
they are first needed, so training loops can call it cheaply.
"""

from pathlib import Path

from truebox.generator.evaluation.adapters import ADAPTERS, Detections, select_adapter
from truebox.generator.evaluation.api import EvalSplit, evaluate
from truebox.generator.evaluation.metrics import EvalParams, Evaluator, Instances, evaluate_coco
from truebox.generator.evaluation.report import Report

#: The tiny detector trained on truebox's synthetic shards (assets/README.md), for tests and the demo.
DEFAULT_MODEL = Path(__file__).resolve().parent / "assets" / "tiny_detector.onnx"

__all__ = [
    "ADAPTERS",
    "DEFAULT_MODEL",
    "Detections",
    "EvalParams",
    "EvalSplit",
    "Evaluator",
    "Instances",
    "Report",
    "evaluate",
    "evaluate_coco",
    "select_adapter",
]
