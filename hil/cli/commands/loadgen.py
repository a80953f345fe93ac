"""``fourwics loadgen --bus SPEC``: send valid DBC frames at a fixed rate (bus/logger load).

Every DBC message in turn, AliveCounters rolling, CRCs valid; absolute-deadline bursts
(every ``--burst-ms``). 9,000 frames/s saturates a 1 Mbit/s classic CAN bus. Prints
(or writes with ``--json``) the frames sent per message, so a logger's file can be
checked for loss. Also runs as ``python -m hil.cli.commands.loadgen``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

from hil.can.bus import open_bus
from hil.cli import UserError
from hil.cli.progress import progress_bar
from hil.harness.loadgen import SATURATED_1MBIT_FPS, LoadGenerator
from hil.harness.outputs import check_output


def register(subparsers: Any) -> None:
    """Add the ``loadgen`` subcommand."""
    p = subparsers.add_parser("loadgen", help="send valid DBC frames at a fixed rate",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="bus spec, e.g. udp_multicast:239.0.0.1@45000 or socketcan:vcan0")
    p.add_argument("--rate", type=float, default=SATURATED_1MBIT_FPS, metavar="FPS",
                   help="frames per second (default %(default)g)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="seconds to send (default %(default)g)")
    p.add_argument("--burst-ms", type=float, default=1.0, metavar="MS",
                   help="burst period in ms (default %(default)g)")
    p.add_argument("--messages", nargs="*", metavar="NAME", help="DBC messages (default: all)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the statistics as JSON")


def run(args: argparse.Namespace) -> int:
    """Send for ``--duration`` seconds (SIGTERM/SIGINT stop early); exit code 0."""
    if not args.rate > 0 or not args.duration > 0 or not args.burst_ms > 0:
        raise UserError("--rate, --duration and --burst-ms must be > 0")
    if args.json:
        check_output(args.json, "--json")  # before sending, not after
    stop: list[int] = []
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda signum, _f: stop.append(signum))
    bus = open_bus(args.bus)
    bar = progress_bar(args.duration, "loadgen", "s",
                       bar_format="{desc} {n:.0f}/{total:g} s |{bar}| {postfix}")
    t0 = time.monotonic()
    next_s = [0.0]

    def should_stop() -> bool:  # called per burst: the bar moves once a second
        elapsed = time.monotonic() - t0
        if elapsed >= next_s[0] and not bar.disable:
            bar.update(min(elapsed, args.duration) - bar.n)
            next_s[0] = elapsed + 1.0
        return bool(stop)

    try:
        gen = LoadGenerator(bus, args.rate, messages=args.messages,
                            burst_period_s=args.burst_ms / 1e3)
        bar.set_postfix_str(f"{args.rate:g} frames/s on {args.bus}")
        stats = gen.run(args.duration, should_stop=should_stop)
    finally:
        bar.close()
        bus.shutdown()
    text = json.dumps(stats.to_dict(), indent=1)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    else:
        print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.cli.commands.loadgen", description=__doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (UserError, ValueError) as exc:
        print(f"loadgen: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
