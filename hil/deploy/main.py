"""Entry point of a firmware bundle: ``python NODE.pyz --bus SPEC [--clock ...]``.

Checks the bundle against its manifest (every part's SHA-256), the calibration's vehicle
against the bundle's (and ``--vehicle`` when given), opens the bus and listens for a
node already sending this node's IDs; any of these failing is one line on stderr and
exit code 2. Then runs :class:`~hil.runtime.ecu_runner.EcuRunner` until SIGTERM/SIGINT
(exit 0). ``--replay-inputs FILE`` runs no bus: the frame-level ECU
(:class:`~firmware_py.ecu.frames.FrameEcu`) steps over recorded instants (a golden
file's inputs) and writes the frames it sends.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import zipfile
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from hil.deploy.manifest import CALIBRATION_NAME, KEYS_NAME, BundleError, verify

CLOCKS = ("realtime", "lockstep")
# firmware_py.comm.let.SCHEDULES (nothing heavy is imported before the bundle checks)
SCHEDULES = ("time-triggered", "burst")


def build_parser(manifest: dict[str, Any]) -> argparse.ArgumentParser:
    node = manifest.get("node", "?")
    p = argparse.ArgumentParser(
        prog=f"{node}.pyz",
        description=f"fourwics firmware bundle of node {node} (ECU {manifest.get('dbc_node')}, "
                    f"calibration {manifest.get('calibration', {}).get('id')}): receives its "
                    "frames, runs the ECU step and sends its commands and status. Exit codes: "
                    "0 stopped by SIGTERM/SIGINT, 2 refused to start.")
    p.add_argument("--bus", default="socketcan:can0", metavar="SPEC",
                   help="python-can bus: socketcan:can0 (default), udp_multicast:GROUP@PORT, "
                        "pcan:PCAN_USBBUS1@500000, ... (any INTERFACE:CHANNEL)")
    p.add_argument("--clock", choices=CLOCKS, default="realtime",
                   help="realtime: frames later than their give-up instant (the calibration's "
                        "D_apply) are misses, the ECU gives a cycle up at its instant "
                        "(default); lockstep: ECU time from the frames' cycles only (HIL "
                        "lockstep runs)")
    p.add_argument("--schedule", choices=SCHEDULES, default=SCHEDULES[0],
                   help="when the sensor ECUs send (their release instants, the cycle sync's "
                        "reference): time-triggered (default, the DBC's start offsets) or "
                        "burst (all at the control instant)")
    p.add_argument("--lockstep-timeout-ms", type=float, default=200.0, metavar="MS",
                   help="lockstep: a waiting cycle is given up after half this wall time "
                        "(default 200, as fourwics hil)")
    p.add_argument("--speed", type=float, metavar="KMH",
                   help="center: vehicle speed for the rear preview delay (default: the "
                        "calibration's design speed)")
    p.add_argument("--vehicle", metavar="FINGERPRINT",
                   help="refuse to start unless the calibration is for this vehicle "
                        "(its SHA-256 fingerprint, `fourwics --version`-style hex)")
    p.add_argument("--listen-s", type=float, metavar="S",
                   help="startup listen for another sender of this node's IDs (default: "
                        "2 x its slowest DBC cycle time, 1 s)")
    p.add_argument("--state", type=Path, metavar="FILE",
                   help="the node's non-volatile SecOC state (trip counters, highest "
                        "accepted freshness values; default: NODE.pyz.secoc.json beside "
                        "the bundle)")
    p.add_argument("--manifest", action="store_true",
                   help="print the manifest after checking every part against it, and exit")
    p.add_argument("--replay-inputs", type=Path, metavar="FILE",
                   help="no bus: step the frame-level ECU (lockstep semantics) over FILE, one "
                        'instant a line ({"t_ns": ..., "frames": [{"id": ..., "data": "HEX"}]}, '
                        "or a golden line holding it as \"inputs\"), and exit")
    p.add_argument("--outputs", type=Path, metavar="FILE",
                   help='--replay-inputs: write the sent frames here, {"frames": [...]} a line '
                        "(default: stdout)")
    p.add_argument("--log-level", default="WARNING", help="stderr log level (default WARNING)")
    return p


def replay_inputs(frame_ecu: Any, inputs: Path, outputs: Path | None) -> int:
    """``--replay-inputs``: one output line per input line; the exit code (0)."""
    out = outputs.open("w") if outputs is not None else sys.stdout
    try:
        with inputs.open() as f:
            for text in f:
                line = json.loads(text)
                step = line.get("inputs", line)
                frames = [(int(x["id"]), bytes.fromhex(x["data"])) for x in step["frames"]]
                sent = frame_ecu.step(frames, int(step["t_ns"]))
                out.write(json.dumps({"frames": [{"id": i, "data": d.hex().upper()}
                                                 for i, d in sent]},
                                     separators=(",", ":")) + "\n")
    finally:
        if outputs is not None:
            out.close()
    return 0


def _fail(node: str, text: str) -> int:
    sys.stderr.write(f"{node}: refused to start: {text}\n")
    return 2


def main(archive: str, argv: Sequence[str] | None = None) -> int:
    """Run the bundle at ``archive`` (its path, the zipapp itself)."""
    try:
        from hil.deploy.manifest import read_manifest

        manifest_guess = read_manifest(archive)
    except BundleError as exc:
        return _fail(Path(archive).stem, str(exc))
    node = str(manifest_guess.get("node"))
    args = build_parser(manifest_guess).parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        manifest = verify(archive)
    except BundleError as exc:
        return _fail(node, str(exc))
    if args.manifest:
        sys.stdout.write(json.dumps(manifest, indent=1) + "\n")
        return 0
    # the heavy imports only now: a bad bundle is refused before cantools loads
    from firmware_py.calibration import calibration_from_dict
    from firmware_py.comm.let import let_table
    from firmware_py.ecu.table import build_ecu
    from firmware_py.ecu.table import node as table_node
    from hil.can.bus import open_bus
    from hil.deploy.runner import (
        StartupRefusedError,
        bus_owner_check,
        listen_time_s,
        receive_filters,
    )
    from hil.runtime.ecu_runner import EcuRunner, FrameIO

    vehicle = str(manifest.get("vehicle_fingerprint", ""))
    try:
        with zipfile.ZipFile(archive) as z:
            cal_data = json.loads(z.read(CALIBRATION_NAME))
        if args.vehicle and args.vehicle != vehicle:
            raise ValueError(f"this bundle is for vehicle {vehicle[:12]}, not "
                             f"{args.vehicle[:12]}; build one for it")
        cal = calibration_from_dict(cal_data, expected_fingerprint=vehicle)
        spec = table_node(node)
        speed = args.speed / 3.6 if args.speed else cal.design_speed_m_s
        ecu = build_ecu(spec, cal, speed, str(manifest.get("controller", "4wics")))
        let = let_table(cal.control_period_ns, cal.apply_delay_ns, args.schedule)
    except (ValueError, KeyError) as exc:
        return _fail(node, f"calibration: {exc}")
    from firmware_py.comm.keys import KeyFileError, keys_from_data

    try:  # the node's pair keys, each checked against its KCV: one line if any is wrong
        with zipfile.ZipFile(archive) as z:
            key_data = json.loads(z.read(KEYS_NAME)) if KEYS_NAME in z.namelist() else None
        if key_data is None:
            raise KeyFileError("bundle has no keys.json (rebuild with --keys FILE)")
        keys = keys_from_data(key_data, "bundle keys", (ecu.dbc_node,))
    except (KeyFileError, ValueError) as exc:
        return _fail(node, f"keys: {exc}")
    from firmware_py.comm.keys import is_development

    state_path = args.state if args.state is not None else Path(archive + ".secoc.json")
    if args.replay_inputs is not None:
        from firmware_py.ecu.frames import FrameEcu

        try:  # a replay is a test: its SecOC state is not kept
            return replay_inputs(FrameEcu(ecu, keys), args.replay_inputs, args.outputs)
        except OSError as exc:
            return _fail(node, f"replay: {exc.strerror or exc}: {exc.filename}")
        except (ValueError, KeyError, TypeError) as exc:
            return _fail(node, f"replay: bad input line: {exc}")
    filters = receive_filters(ecu.dbc_node, ecu.rx_messages, with_own=True)
    try:
        bus = open_bus(args.bus, can_filters=filters)
    except ValueError as exc:
        return _fail(node, str(exc))
    io: FrameIO | None = None
    try:
        listen = args.listen_s if args.listen_s is not None else listen_time_s(ecu.dbc_node)
        bus_owner_check(bus, ecu.dbc_node, listen)
        if is_development(keys):  # said at every start on a bus: these protect nothing
            sys.stderr.write(f"{node}: WARNING: DEVELOPMENT KEYS (public: anyone can forge "
                             "this node's frames)\n")
        bus.set_filters(receive_filters(ecu.dbc_node, ecu.rx_messages, with_own=False))
        try:
            io = FrameIO(node, bus, (ecu.dbc_node,), ecu.rx_messages, keys, state_path)
        except (ValueError, OSError) as exc:  # an unusable state file: one line
            return _fail(node, str(exc))
        runner = EcuRunner(ecu, io, cal.control_period_ns, lockstep=args.clock == "lockstep",
                           lockstep_wait_s=args.lockstep_timeout_ms / 2e3, let=let)
        stop: list[int] = []

        def _stop(signum: int, frame: FrameType | None) -> None:
            stop.append(signum)

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, _stop)
        return runner.run(lambda: bool(stop))
    except StartupRefusedError as exc:
        return _fail(node, str(exc))
    finally:
        if io is not None:
            io.shutdown()  # the SecOC state written, the bus closed
        else:
            bus.shutdown()
