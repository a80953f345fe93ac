"""``fourwics analyze FILE``: the timing report of a CAN log of any format, with any DBC.

FILE is a log of our MCAP logger, a candump ``-L`` ``.log``, ``.blf``, ``.asc``,
``.trc``, ``.mf4`` or python-can ``.csv`` (text formats and BLF also ``.gz``), or a run
folder (its run.mcap). Per message: count, period p50/p99/max against the DBC's
``GenMsgCycleTime``, jitter, gaps over 1.5 periods, deadline misses, E2E counter gaps
and CRC errors where the DBC names counter and CRC signals; event-chain latencies
(ours from dbc/chains.toml, others from ``--chains FILE``); bus load per channel; unknown
ids. Timestamps are the log's own; the report says whose clock they are.

Prints a short summary and optionally writes the full JSON report, a Markdown report
and PNG plots (inter-arrival histograms, chain latency histograms, bus load over time).

Examples::

    fourwics analyze bench.log --dbc vehicle.dbc --channel-map can0=powertrain
    fourwics analyze trace.blf --dbc 0=body.dbc --dbc 1=chassis.dbc --chains chains.toml
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.harness.outputs import check_output
from hil.harness.run_folder import MCAP_NAME


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand."""
    p = subparsers.add_parser(
        "analyze",
        help="timing report (periods, jitter, latency chains, bus load) of a CAN log of "
             "any format, with any DBC",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, metavar="FILE|RUN_DIR",
                   help="CAN log (.mcap .log .blf .asc .trc .mf4 .csv), or a run folder")
    p.add_argument("--dbc", action="append", default=[], metavar="[BUS=]FILE",
                   help="DBC of every channel, or BUS=FILE for one channel (repeatable; "
                        "default: the fourwics DBC)")
    p.add_argument("--chains", type=Path, metavar="FILE",
                   help="event chains to measure (TOML, the format of dbc/chains.toml); "
                        "default: ours with the fourwics DBC, none with --dbc")
    p.add_argument("--channel-map", metavar="CH=BUS,...",
                   help="name the log's channels, e.g. can0=chassis,can1=corner_FR "
                        "(BLF/ASC channels are python-can's 0-based numbers)")
    p.add_argument("--bitrate", action="append", default=[], metavar="[BUS=]BPS",
                   help="nominal bit rate of every channel or of one (default: the DBC's "
                        "Baudrate, else 500000)")
    p.add_argument("--data-bitrate", type=int, metavar="BPS",
                   help="CAN FD data-phase bit rate (default: the DBC's, else 2000000)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the full report as JSON")
    p.add_argument("--md", type=Path, metavar="OUT.md", help="write a Markdown report")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--deadline-factor", type=float, default=1.5,
                   help="a receiver's deadline after a frame, in periods (default %(default)s)")
    p.add_argument("--window-s", type=float, default=1.0,
                   help="bus-load window in seconds (default %(default)s)")
    p.set_defaults(func=run)


def _log_path(path: Path) -> Path:
    """The log to read (``RUN_DIR/run.mcap`` for a run folder); UserError if unusable."""
    if path.is_dir():
        if not (path / MCAP_NAME).is_file():
            raise UserError(f"{path} is a folder without a {MCAP_NAME}")
        path = path / MCAP_NAME
    if not path.is_file():
        raise UserError(f"no such file: {path}")
    return path


def _split_bus(text: str, what: str) -> tuple[str | None, str]:
    """``BUS=VALUE`` -> (BUS, VALUE); a plain VALUE (or an existing file) -> (None, VALUE)."""
    if "=" in text and not Path(text).exists():
        bus, _, value = text.partition("=")
        if not bus or not value:
            raise UserError(f"{what} {text!r}: expected [BUS=]VALUE")
        return bus, value
    return None, text


def _networks(specs: list[str]) -> dict[str | None, Any] | None:
    from hil.analysis.network import Network

    if not specs:
        return None
    out: dict[str | None, Any] = {}
    for spec in specs:
        bus, file = _split_bus(spec, "--dbc")
        if bus in out:
            raise UserError(f"--dbc: two DBCs for {'every channel' if bus is None else bus}")
        out[bus] = Network.load(file)
    return out


def _bitrates(specs: list[str]) -> tuple[int | None, tuple[tuple[str, int], ...]]:
    default: int | None = None
    per_bus: dict[str, int] = {}
    for spec in specs:
        bus, value = _split_bus(spec, "--bitrate")
        try:
            bps = int(value)
        except ValueError:
            raise UserError(f"--bitrate {spec!r}: not a bit rate in bit/s") from None
        if not 1_000 <= bps <= 20_000_000:
            raise UserError(f"--bitrate {spec!r}: outside 1000..20000000 bit/s")
        if bus is None:
            default = bps
        else:
            per_bus[bus] = bps
    return default, tuple(per_bus.items())


def run(args: argparse.Namespace) -> int:
    """Analyse ``args.file``; returns the exit code (0)."""
    from hil.analysis.chains import load_chains
    from hil.analysis.timing import TimingConfig, analyze_log
    from hil.logs import CanLog, parse_channel_map
    from hil.reports.timing import markdown_report, summary_text, write_plots

    path = _log_path(args.file)
    if not args.deadline_factor > 1.0:
        raise UserError("--deadline-factor must be greater than 1")
    if not args.window_s > 0:
        raise UserError("--window-s must be positive")
    if args.data_bitrate is not None and not 1_000 <= args.data_bitrate <= 20_000_000:
        raise UserError("--data-bitrate must be within 1000..20000000 bit/s")
    # before the analysis, not after it: a wrong output path costs nothing
    for opt, target in (("--json", args.json), ("--md", args.md)):
        if target is not None:
            check_output(target, opt)
    if args.plots is not None:
        check_output(args.plots, "--plots", directory=True)
    CanLog(path)  # unknown suffix, not a file of its format: refused before the DBCs load
    channel_map = parse_channel_map(args.channel_map) if args.channel_map else None
    networks = _networks(args.dbc)
    chains = load_chains(args.chains) if args.chains is not None else (
        () if networks is not None else None)
    bitrate, per_bus = _bitrates(args.bitrate)
    cfg = TimingConfig(deadline_factor=args.deadline_factor, bus_window_s=args.window_s,
                       bitrate_bps=bitrate, data_bitrate_bps=args.data_bitrate,
                       bitrates=per_bus)
    result = analyze_log(path, networks=networks, chains=chains, config=cfg,
                         channel_map=channel_map)
    report = result.report
    log_names = set(report["source"]["channels_in_log"])
    if channel_map:
        absent = [c for c in channel_map if c not in log_names]
        if len(absent) == len(channel_map):
            raise UserError(f"--channel-map names no channel of the log (it has "
                            f"{', '.join(sorted(log_names)) or 'none'})")
        if absent:
            report["warnings"].append(f"--channel-map names channels not in the log: "
                                      f"{', '.join(absent)}")
    buses = set(report["channels"])
    for bus in [b for b in (networks or {}) if b is not None and b not in buses]:
        report["warnings"].append(f"--dbc {bus}=...: no channel {bus} in the log "
                                  f"(channels: {', '.join(sorted(buses))})")
    if path.suffix.lower() == ".mcap":
        from hil.mcap_log import read_metadata

        report["run_metadata"] = read_metadata(path).get("fourwics.run", {})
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
