"""``truebox spec check SPEC``: print the parsed spec or its errors."""

from __future__ import annotations

import argparse
import json
import sys

from truebox.generator.spec import SpecError, load_spec


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    check = sub.add_parser("check", help="validate a capture spec and print it")
    check.add_argument("spec", help="capture spec (.yaml, .yml or .json)")


def run(args: argparse.Namespace) -> int:
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        print(exc, file=sys.stderr)
        return 1
    print(json.dumps(spec.to_dict(), indent=2))
    return 0
