"""``fourwics bench-sweep``: the sweep benchmarks (not tests), see :mod:`hil.bench.sweep`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.harness.outputs import check_output


def register(subparsers: Any) -> None:
    """Add the ``bench-sweep`` subcommand."""
    from hil.bench import sweep as bench_sweep

    p = subparsers.add_parser(
        "bench-sweep", help="sweep benchmarks: the 200-case grid and scaling with workers",
        description=bench_sweep.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", type=Path, metavar="OUT",
                   help="write the numbers here (checked before the benchmarks run)")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="pool size for (a) (default %(default)s)")
    p.add_argument("--repeats", type=int, default=5, metavar="N",
                   help="pairs of 1- and 2-worker runs in (b) (default %(default)s)")
    p.add_argument("--skip-full", action="store_true", help="only the scaling part (b)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.bench.sweep import run_benchmark

    if args.json:
        check_output(args.json, "--json")
    result = run_benchmark(args.workers, args.repeats, args.skip_full)
    text = json.dumps(result, indent=1)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)
    return 0
