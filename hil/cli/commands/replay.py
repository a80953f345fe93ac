"""``fourwics replay FILE.mcap --node NODE``: re-run one node's ECU on a recorded log.

Feeds the frames NODE received, in log order, into its ECU application and compares
what it sends with what the log holds (byte for byte, per message in order; Status
frames excluded). Use: regression-test a firmware or calibration change against
recorded runs (``--calibration FILE``). Exact on every log of this tool: the ECUs run on
logical execution time, so only the frames a node did not get in time matter, and a
HIL run records those (RUN/nodes/NODE.stats.json beside RUN/run.mcap; without it they
are judged from the log's receive times). Exit 0 when every frame matches, 1 with the
first differences when not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.cli import UserError


def register(subparsers: Any) -> None:
    """Add the ``replay`` subcommand."""
    from firmware_py.ecu.table import NODES

    nodes = [n.name for n in NODES if n.ecu is not None]
    p = subparsers.add_parser(
        "replay", help="re-run one node's ECU on a log and compare what it sends",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="HIL run.mcap or sim --mcap log")
    p.add_argument("--node", required=True, choices=nodes, metavar="NODE",
                   help=f"node to replay: {', '.join(nodes)}")
    p.add_argument("--calibration", type=Path, metavar="FILE",
                   help="calibration JSON to replay with (default: the run's)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.mcap_log import McapFormatError
    from hil.sim.replay import replay

    if not args.file.is_file():
        raise UserError(f"no such log: {args.file}")
    if args.calibration is not None and not args.calibration.is_file():
        raise UserError(f"no such calibration: {args.calibration}")
    try:
        res = replay(args.file, args.node, args.calibration)
    except McapFormatError as exc:
        raise UserError(f"{args.file}: not a readable MCAP log: {exc}") from exc
    doc = res.as_dict()
    if args.json:
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(doc, indent=1) + "\n")
        except OSError as exc:
            raise UserError(f"cannot write {args.json}: {exc.strerror or exc}") from exc
    rate = "-" if res.match_rate is None else f"{100 * res.match_rate:.2f} %"
    print(f"{args.node} ({res.clock} log): {res.frames_fed} frames fed, {res.matched} of "
          f"{res.compared} sent frames match ({rate})")
    if res.misses_from:
        print(f"  LET misses from {res.misses_from}: {res.misses} frames dropped")
    elif res.clock == "realtime":
        print("  no run record beside the log: LET misses judged from the log's times")
    for name, m in doc["messages"].items():
        extra = "".join(f", {v} only in the {k[5:]}" for k, v in m.items()
                        if k.startswith("only_") and v)
        print(f"  {name}: {m['matched']}/{m['compared']}{extra}")
    if res.differences:
        print("first differences (logged -> replayed):")
    for d in res.differences:
        changed = {k: (d["logged_signals"].get(k), v) for k, v in d["replayed_signals"].items()
                   if d["logged_signals"].get(k) != v}
        print(f"  {d['message']} #{d['index']}: "
              + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in changed.items()))
    if args.json:
        print(f"wrote {args.json}")
    return 0 if res.ok else 1
