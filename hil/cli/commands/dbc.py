"""``fourwics dbc``: the CAN message table and the planned bus load per configuration."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import cantools

from firmware_py.comm.busload import (
    CONFIGURATIONS,
    bus_load,
    data_bitrate_bps,
    fd_frame_bits,
    worst_case_frame_bits,
)
from firmware_py.comm.codec import CanDatabase, get_database
from hil.cli import UserError


def register(subparsers: Any) -> None:
    """Add the ``dbc`` subcommand."""
    parser = subparsers.add_parser(
        "dbc",
        help="print the CAN message table and bus load",
        description="Print every DBC message (id, sender, receivers, DLC, cycle) and the "
        "worst-case bus load of each configuration.",
    )
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--dbc", default=None, help="DBC file (default: dbc/fourwics.dbc)")
    parser.set_defaults(func=run)


def table(db: CanDatabase) -> dict[str, Any]:
    """The message table and bus loads as plain data."""
    messages = [
        {
            "id": f"0x{s.frame_id:03X}",
            "frame_id": s.frame_id,
            "name": s.name,
            "sender": ",".join(s.senders),
            "receivers": list(s.receivers),
            "dlc": s.dlc,
            "fd": bool(s.message.is_fd),
            "cycle_ms": s.cycle_time_ms,
            "e2e_data_id": f"0x{s.data_id:04X}",
        }
        for s in db.messages
    ]
    loads = {}
    for name in CONFIGURATIONS:
        b = bus_load(name, db)
        loads[name] = {
            "messages": len(b.messages),
            "frames_per_s": round(b.frames_per_s, 3),
            "bits_per_s": round(b.bits_per_s, 1),
            "load_percent": round(100.0 * b.load, 2),
        }
    return {
        "dbc": str(db.path),
        "bitrate_bps": db.bitrate_bps,
        "data_bitrate_bps": data_bitrate_bps(db),
        "worst_case_bits_per_8_byte_frame": worst_case_frame_bits(8),
        # CAN FD with bit rate switch: (bits at the nominal rate, bits at the data rate)
        "worst_case_fd_bits": {str(n): list(fd_frame_bits(n)) for n in
                               sorted({s.dlc for s in db.messages if s.message.is_fd})},
        "messages": messages,
        "bus_load": loads,
    }


def run(args: argparse.Namespace) -> int:
    """Print the table (text or JSON)."""
    if args.dbc is not None and not Path(args.dbc).is_file():
        raise UserError(f"DBC file not found: {args.dbc}")
    try:
        db = get_database(args.dbc)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise UserError(f"cannot load DBC {args.dbc}: {exc}") from exc
    data = table(db)
    print(render(data, args.json))  # noqa: T201 - CLI output
    return 0


def render(data: dict[str, Any], as_json: bool = False) -> str:
    """Text (or JSON) form of :func:`table` output."""
    if as_json:
        return json.dumps(data, indent=2)
    lines = [
        f"{data['dbc']}  ({data['bitrate_bps'] // 1000} kbit/s arbitration, "
        f"{data['data_bitrate_bps'] // 1000} kbit/s CAN FD data phase, 11-bit ids)",
        f"{'ID':>5}  {'Message':<18} {'Sender':<9} {'DLC':>3} {'FD':>3} {'Cycle':>6}  Receivers",
    ]
    for m in data["messages"]:
        lines.append(
            f"{m['id']:>5}  {m['name']:<18} {m['sender']:<9} {m['dlc']:>3} "
            f"{'yes' if m['fd'] else '-':>3} {m['cycle_ms']:>4}ms  {', '.join(m['receivers'])}"
        )
    bits = data["worst_case_bits_per_8_byte_frame"]
    fd = ", ".join(f"FD {n} bytes {a}+{b}" for n, (a, b) in data["worst_case_fd_bits"].items())
    lines.append(f"\nBus load (worst case: classic 8 bytes {bits} bits; {fd} bits at the "
                 "nominal + data rate):")
    for name, load in data["bus_load"].items():
        lines.append(
            f"  {name:<12} {load['messages']:>3} messages  {load['frames_per_s']:>7.1f} frames/s"
            f"  {load['load_percent']:>6.2f} %"
        )
    return "\n".join(lines)
