"""``fourwics analyze FILE.mcap``: rebuild the timing report from a CAN log alone.

Prints a short summary (messages with deadline misses / lost frames / CRC errors, chain
latency p99s, bus load) and optionally writes the full JSON report, a Markdown report
and PNG plots (inter-arrival histograms per message group, chain latency histograms,
bus load over time).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.analysis.timing import TimingConfig, analyze_file
from hil.cli import UserError
from hil.harness.outputs import check_output
from hil.harness.run_folder import MCAP_NAME
from hil.mcap_log import McapFormatError, read_metadata
from hil.mcap_log.records import MCAP_MAGIC
from hil.reports.timing import markdown_report, summary_text, write_plots


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand."""
    p = subparsers.add_parser(
        "analyze",
        help="timing report (periods, jitter, latency chains, bus load) from an MCAP log",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, metavar="FILE.mcap|RUN_DIR",
                   help="log written by the HIL logger, or a run folder (its run.mcap)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the full report as JSON")
    p.add_argument("--md", type=Path, metavar="OUT.md", help="write a Markdown report")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots into DIR")
    p.add_argument(
        "--deadline-factor",
        type=float,
        default=TimingConfig.deadline_factor,
        help="gap over this many nominal periods is a deadline miss (default %(default)s)",
    )
    p.add_argument(
        "--window-s",
        type=float,
        default=TimingConfig.bus_window_s,
        help="bus-load window in seconds (default %(default)s)",
    )
    p.set_defaults(func=run)


def _check_file(path: Path) -> Path:
    """The log to read (``RUN_DIR/run.mcap`` for a run folder); UserError if unusable."""
    if path.is_dir():
        if not (path / MCAP_NAME).is_file():
            raise UserError(f"{path} is a folder without a {MCAP_NAME}")
        path = path / MCAP_NAME
    if not path.is_file():
        raise UserError(f"no such file: {path}")
    with path.open("rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise UserError(f"{path} is not an MCAP file")
    return path


def run(args: argparse.Namespace) -> int:
    """Analyse ``args.file``; returns the exit code (0)."""
    path = _check_file(args.file)
    if not args.deadline_factor > 1.0:
        raise UserError("--deadline-factor must be greater than 1")
    if not args.window_s > 0:
        raise UserError("--window-s must be positive")
    # before the analysis, not after it: a wrong output path costs nothing
    for opt, target in (("--json", args.json), ("--md", args.md)):
        if target is not None:
            check_output(target, opt)
    if args.plots is not None:
        check_output(args.plots, "--plots", directory=True)
    cfg = TimingConfig(deadline_factor=args.deadline_factor, bus_window_s=args.window_s)
    try:
        result = analyze_file(path, config=cfg)
        run_meta = read_metadata(path).get("fourwics.run", {})
    except McapFormatError as exc:
        raise UserError(f"{path}: {exc}") from exc
    report = result.report
    report["run_metadata"] = run_meta
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(markdown_report(report, title=path.name))
    if args.plots:
        write_plots(result, args.plots)
    print(summary_text(report, path))  # noqa: T201 - CLI output
    return 0
