"""``truebox synth SCENARIO --out DIR``: render a synthetic capture with exact truth."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 960x540, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"expected positive WIDTHxHEIGHT, got {text!r}")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="mcity, random, replay or replay:<clip> (e.g. replay:intersection_04)")
    parser.add_argument("--out", required=True, type=Path, help="capture folder to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the one random generator (default 0)")
    parser.add_argument("--seconds", type=float, default=None, help="capture length (default: the scenario's)")
    parser.add_argument("--size", type=_size, default=None, help="plate/frame WIDTHxHEIGHT, e.g. 960x540 (same ground extent)")
    parser.add_argument("--gsd", type=float, default=None, help="metres per plate pixel")
    parser.add_argument("--fps", type=float, default=None, help="drone frame rate (default: 60; replay: 23.976)")
    parser.add_argument("--roadside", action=argparse.BooleanOptionalAction, default=True, help="render the roadside camera")
    parser.add_argument("--gps", action=argparse.BooleanOptionalAction, default=True, help="write the GPS log")
    parser.add_argument("--dropped-frames", type=float, default=0.0, metavar="P", help="probability of dropping a drone frame")
    parser.add_argument("--clip", default=None, help="VCI-DUT clip for replay (same as replay:<clip>)")
    parser.add_argument("--start", type=float, default=None, metavar="S", help="scenario time (replay: clip time) at which the capture starts")
    parser.add_argument("--vehicles", type=int, default=None, help="number of moving vehicles (random)")
    parser.add_argument("--relief-altitude", type=float, default=None, metavar="M",
                        help="drone altitude for relief displacement (tall vehicles lean away from the nadir); default: none")
    parser.add_argument("--realdata", type=Path, default=None, help="VCI-DUT folder (default: env TRUEBOX_REALDATA, else the shared copy)")
    parser.add_argument("--preset", default=None, help="x264 preset (default medium)")
    parser.add_argument("--crf", type=int, default=None, help="x264 CRF (default 18)")
    parser.add_argument("--progress", action="store_true", help="show a progress bar")


def run(args: argparse.Namespace) -> int:
    from truebox.generator.synth import render_capture

    overrides = {}
    if args.clip:
        overrides["clip"] = args.clip
    if args.start is not None:
        overrides["start_s"] = args.start
    if args.vehicles is not None:
        overrides["n_vehicles"] = args.vehicles
    if args.preset:
        overrides["preset"] = args.preset
    if args.crf is not None:
        overrides["crf"] = args.crf
    if args.relief_altitude is not None:
        overrides["relief_altitude_m"] = args.relief_altitude
    try:
        path = render_capture(
            args.scenario, args.out, seed=args.seed, seconds=args.seconds, size=args.size, gsd=args.gsd, fps=args.fps,
            roadside=args.roadside, gps=args.gps, dropped_frames=args.dropped_frames, realdata=args.realdata,
            progress=args.progress, **overrides,
        )  # fmt: skip
    except (ValueError, FileNotFoundError) as exc:
        print(f"truebox synth: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0
