"""``truebox extract SPEC --out DIR [--overlay] [--stage detect|full]``."""

from __future__ import annotations

import argparse
import json
import sys

from truebox.generator.spec import SpecError, load_spec


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", help="capture spec (.yaml, .yml or .json)")
    parser.add_argument("--out", required=True, help="output folder (tracks.parquet, extract.json, overlay.mp4)")
    parser.add_argument("--overlay", action="store_true", help="also write overlay.mp4 of the plate view with the boxes")
    parser.add_argument(
        "--stage",
        choices=("detect", "full"),
        default="full",
        help="detect: only the front half (registration, background, blobs); full: tracks.parquet (default)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        print(exc, file=sys.stderr)
        return 1
    try:
        if args.stage == "detect":
            from truebox.generator.extract.front import detect_to_dir

            path = detect_to_dir(spec, args.out, args.overlay)
        else:
            from truebox.generator.extract.pipeline import run_extract

            path = run_extract(spec, args.out, overlay=args.overlay, progress=not args.no_progress)
    except (ValueError, OSError) as exc:
        print(f"truebox extract: {args.spec}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(path, indent=2, default=str) if isinstance(path, dict) else path)
    return 0
