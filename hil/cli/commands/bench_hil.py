"""``fourwics bench-hil``: HIL benchmarks - logger throughput, log writing and analysis.

(a) logger throughput at ``--rate`` frames/s for ``--seconds`` (the logger node process
and an in-process writer, see :mod:`hil.bench.hil`); (b) ``fourwics analyze`` of a
synthetic log of ``--analyze-frames`` frames (default 2 M) in each of
``--analyze-formats`` (MCAP, candump, BLF, ASC, TRC, MF4, CSV);
(c) with ``--writer-frames N``: MCAP writer and analysis speed in-process
(:mod:`hil.bench.timing`). Numbers as JSON on stdout (and ``--json OUT``).
Timings are noisy on a shared machine: they are reported, never pass/fail.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.cli.progress import progress_bar
from hil.harness.outputs import check_output


def register(subparsers: Any) -> None:
    """Add the ``bench-hil`` subcommand."""
    p = subparsers.add_parser(
        "bench-hil", help="HIL benchmarks: logger throughput, log writing and analysis",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", type=Path, metavar="OUT",
                   help="write the numbers here (checked before the benchmarks run)")
    p.add_argument("--rate", type=float, default=9000.0, metavar="FPS",
                   help="load generator frames/s (default %(default)g)")
    p.add_argument("--seconds", type=float, default=10.0, metavar="S",
                   help="load duration (default %(default)g s)")
    p.add_argument("--logger", choices=("node", "inprocess", "both", "none"), default="both",
                   help="which logger to load (default %(default)s; none: skip (a))")
    p.add_argument("--rcvbuf", type=int, default=4 << 20, metavar="BYTES",
                   help="receive buffer tried with the in-process logger (default 4 MiB)")
    p.add_argument("--analyze-frames", type=int, default=2_000_000, metavar="N",
                   help="frames of the synthetic log for (b) (default %(default)s, 0: skip)")
    p.add_argument("--analyze-formats", default="all", metavar="F,...|all",
                   help="log formats analysed in (b): mcap,log,blf,asc,trc,mf4,csv "
                        "(default %(default)s)")
    p.add_argument("--writer-frames", type=int, default=0, metavar="N",
                   help="frames for the in-process writer/analysis benchmark (c) (0: skip)")
    p.add_argument("--decoded-frames", type=int, default=100_000, metavar="N",
                   help="frames of the decoded-write part of (c) (default %(default)s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.bench import timing as timing_bench
    from hil.bench.hil import LARGE_LOG_FORMATS, analyze_big_log, logger_throughput

    if args.rate <= 0 or args.seconds <= 0:
        raise UserError("--rate and --seconds must be > 0")
    if min(args.analyze_frames, args.writer_frames, args.decoded_frames) < 0:
        raise UserError("frame counts must be >= 0")
    formats = LARGE_LOG_FORMATS if args.analyze_formats == "all" else tuple(
        f.strip().lstrip(".") for f in args.analyze_formats.split(",") if f.strip())
    bad = sorted(set(formats) - set(LARGE_LOG_FORMATS))
    if bad or not formats:
        raise UserError(f"--analyze-formats: unknown {', '.join(bad) or '(none)'}; choose "
                        f"from {', '.join(LARGE_LOG_FORMATS)}")
    if args.json:
        check_output(args.json, "--json")
    numbers: dict[str, Any] = {"logger_throughput": []}
    variants: list[tuple[str, int | None]] = []
    if args.logger in ("node", "both"):
        variants.append(("node", None))
    if args.logger in ("inprocess", "both"):
        variants += [("inprocess", None), ("inprocess", args.rcvbuf)]
    steps = [f"logger {k}" + (f" rcvbuf {b}" if b else "") for k, b in variants]
    if args.analyze_frames > 0:
        steps.append(f"analyze {args.analyze_frames} frames")
    if args.writer_frames > 0:
        steps.append(f"writer {args.writer_frames} frames")
    with progress_bar(total=len(steps), desc="bench-hil", unit="step") as bar:
        for kind, buf in variants:
            bar.set_postfix_str(f"logger {kind}")
            numbers["logger_throughput"].append(
                logger_throughput(args.rate, args.seconds, logger=kind, rcvbuf=buf))
            bar.update(1)
        if args.analyze_frames > 0:
            bar.set_postfix_str("analyze")
            numbers["analyze"] = analyze_big_log(args.analyze_frames, formats=formats)
            bar.update(1)
        if args.writer_frames > 0:
            bar.set_postfix_str("writer")
            with tempfile.TemporaryDirectory() as tmp:
                numbers["writer_and_analysis"] = timing_bench.run(
                    args.writer_frames, Path(tmp), args.decoded_frames)
            bar.update(1)
    text = json.dumps(numbers, indent=1)
    if args.json:
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(text + "\n")
        except OSError as exc:
            raise UserError(f"cannot write {args.json}: {exc.strerror or exc}") from exc
    print(text)
    return 0
