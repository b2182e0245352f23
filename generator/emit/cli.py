"""``truebox generate SPEC... --out DIR``: write the dataset (see ``truebox.generator.emit.job``)."""

from __future__ import annotations

import argparse
import sys

from truebox.generator.emit.shards import ROW_GROUP_ROWS
from truebox.generator.emit.splits import SplitRuleError, parse_split_rule

EPILOG = """\
split rules:
  capture[:train=0.8,val=0.1,test=0.1]     whole captures to one split (by hash of the capture id)
  block:block_s=60,gap_s=10,train=0.8,...  contiguous time blocks; frames within gap_s of a
                                           boundary between splits are dropped
  single:NAME                              everything in one split

backends:
  local  processes on this machine (--workers of them)
  ray    one Ray task per capture; connects to RAY_ADDRESS (e.g. ray://head:10001 or auto)
         when set, else starts a local Ray. Nodes must share the filesystem of the specs,
         their videos and --out. Needs the 'ray' extra: pip install 'truebox[ray]'.

A killed run, rerun with the same arguments, resumes and gives the same bytes.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("specs", nargs="+", metavar="SPEC", help="capture spec files (YAML or JSON)")
    parser.add_argument("--out", required=True, help="dataset folder")
    parser.add_argument("--workers", type=int, default=1, help="captures processed at once (default 1)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--jpeg-quality", type=int, default=90, help="1..100 (default 90)")
    parser.add_argument("--split-rule", default="capture", help="see below (default: capture)")
    parser.add_argument("--seed", type=int, default=0, help="mixed into the split assignment (default 0)")
    parser.add_argument("--source", choices=("extract", "truth"), default="extract",
                        help="drone tracks: run the extraction (default) or use a synthetic capture's truth")  # fmt: skip
    parser.add_argument("--max-shard-rows", type=int, default=5000, help="frames per shard at most (default 5000)")
    parser.add_argument("--max-shard-mb", type=float, default=500.0, help="shard size bound, MiB (default 500)")
    parser.add_argument("--row-group-rows", type=int, default=ROW_GROUP_ROWS, help=f"frames per row group, <= 100 (default {ROW_GROUP_ROWS})")
    parser.add_argument("--cache-dir", default=None, help="parts and extractions (default OUT/.cache)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from truebox.generator.emit.job import GenerateError, generate, summary
    from truebox.generator.spec import SpecError

    try:
        rule = parse_split_rule(args.split_rule, seed=args.seed)
        manifest = generate(
            args.specs, args.out, workers=args.workers, backend=args.backend, jpeg_quality=args.jpeg_quality,
            split_rule=rule, max_shard_rows=args.max_shard_rows, max_shard_mb=args.max_shard_mb,
            row_group_rows=args.row_group_rows, source=args.source, seed=args.seed, cache_dir=args.cache_dir,
            progress=not args.no_progress,
        )  # fmt: skip
    except (SpecError, SplitRuleError, GenerateError, ValueError, ImportError) as exc:
        print(f"truebox generate: {exc}", file=sys.stderr)
        return 1
    print(summary(manifest))
    return 0
