"""The ``truebox`` command line.

Each subcommand lives next to the stage it drives, in a module that defines
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only
when their command runs, so ``truebox spec check`` does not import torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "spec": ("truebox.generator.spec_cli", "check a capture spec: `truebox spec check SPEC`"),
    "synth": ("truebox.generator.synth.cli", "render a synthetic capture with exact truth"),
    "extract": ("truebox.generator.extract.cli", "drone video -> tracks.parquet (true oriented boxes, kinematics)"),
    "report": ("truebox.generator.report.cli", "figures and summary of an extraction"),
    "calibrate": ("truebox.generator.roadside.cli", "fit the drone->roadside homography and camera pose"),
    "generate": ("truebox.generator.emit.cli", "write the dataset: Parquet shards, COCO, manifest"),
    "validate": ("truebox.generator.emit.validate_cli", "check a dataset folder"),
    "evaluate": ("truebox.generator.evaluation.cli", "score an ONNX detector against the drone ground truth"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Build only the parser of the command asked for, so one command's heavy
    # imports never slow another.
    wanted = argv[0] if argv and argv[0] in COMMANDS else None
    if wanted is None:
        parser = argparse.ArgumentParser(prog="truebox", description="True bounding boxes from drone footage, as training sets.")
        sub = parser.add_subparsers(dest="command", metavar="COMMAND")
        for name, (_, help_text) in COMMANDS.items():
            sub.add_parser(name, help=help_text)
        parser.parse_args(argv)
        parser.print_help()
        return 2
    module, help_text = COMMANDS[wanted]
    parser = argparse.ArgumentParser(prog=f"truebox {wanted}", description=help_text)
    mod = importlib.import_module(module)
    mod.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    return int(mod.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
