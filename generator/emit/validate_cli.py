"""``truebox validate DIR``: check a dataset folder; exit status 1 when a problem is found."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", metavar="DIR", help="dataset folder written by `truebox generate`")
    parser.add_argument("--tolerance-px", type=float, default=0.5,
                        help="largest accepted cuboid re-projection error, pixels (default 0.5)")  # fmt: skip
    parser.add_argument("--max-problems", type=int, default=200, help="problems listed at most (default 200)")


def run(args: argparse.Namespace) -> int:
    from truebox.generator.emit.validate import validate_dataset

    report = validate_dataset(args.folder, reprojection_tol_px=args.tolerance_px, max_problems=args.max_problems)
    print(report.text())
    return 0 if report.ok else 1
