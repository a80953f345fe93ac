"""Rogue processes for the fault campaign (``python -m hil.faults.rogue KIND ...``).

* ``spoof``: sends DBC messages it is not a sender of (default ``LocalCmd_FR``) with a
  recognisable force (``--force``, N) and valid E2E, encoded by the project codec
  without a TX allowlist and without keys (it knows the codec, not the key: its MAC
  bytes are zeros): only the receivers' checks can stop it.
* ``babble``: floods the bus with one high-priority id (default 0x000, not in the DBC).
* ``cpuhog``: burns one core until stopped.

Each runs until SIGTERM/SIGINT (or ``--duration``) and prints one summary line.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from types import FrameType

import can

from firmware_py.comm.codec import Encoder, example_signals, get_database
from hil.can.bus import open_bus

_stop = False


def _handle(signum: int, frame: FrameType | None) -> None:
    global _stop
    _stop = True


def spoof_frames(names: Sequence[str], force_N: float, encoder: Encoder) -> list[can.Message]:
    """One spoofed frame per message name (codec-encoded, E2E valid, own counters)."""
    out = []
    for name in names:
        sig = example_signals(name)
        if "ForceCmd" in sig:
            sig["ForceCmd"] = force_N
        if "Mode" in sig:
            sig["Mode"] = 0  # ACTIVE
        fid, data = encoder.encode(name, sig)
        fd = len(data) > 8
        out.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd,
                               bitrate_switch=fd))
    return out


def _paced(bus: can.BusABC, rate_hz: float, duration_s: float | None, make: object) -> int:
    """Send ``make()`` frames at ``rate_hz`` on absolute deadlines; returns frames sent."""
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    next_t = t0
    sent = 0
    while not _stop and (duration_s is None or time.monotonic() - t0 < duration_s):
        for msg in make():  # type: ignore[operator]
            try:
                bus.send(msg)
                sent += 1
            except (can.CanError, OSError):
                pass
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # a rogue, not a controller: plain pacing is enough
        elif delay < -1.0:
            next_t = time.monotonic()
    return sent


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.faults.rogue", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=("spoof", "babble", "cpuhog"))
    p.add_argument("--bus", default="auto", help="bus spec (see fourwics hil --help)")
    p.add_argument("--ids", default="LocalCmd_FR", help="spoof: DBC names joined by +")
    p.add_argument("--id", type=lambda t: int(t, 0), default=0, help="babble: frame id")
    p.add_argument("--hz", type=float, default=None,
                   help="frames (spoof: per message) per s (default: spoof 50, babble 2000)")
    p.add_argument("--force", type=float, default=4321.0, help="spoof: ForceCmd, N")
    p.add_argument("--duration", type=float, default=None, help="s (default: until SIGTERM)")
    p.add_argument("--begin-at", type=float, default=None, metavar="EPOCH_S",
                   help="wall time (time.time()) to start at (start up early, act on time)")
    args = p.parse_args(argv)
    signal.signal(signal.SIGTERM, _handle)
    signal.signal(signal.SIGINT, _handle)
    bus = None if args.kind == "cpuhog" else open_bus(args.bus)
    if args.begin_at is not None:
        while not _stop and time.time() < args.begin_at:
            time.sleep(min(0.01, max(args.begin_at - time.time(), 0.0)))
    if args.kind == "cpuhog":
        t0 = time.monotonic()
        n = 0
        while not _stop and (args.duration is None or time.monotonic() - t0 < args.duration):
            n += 1
        print(f"cpuhog: {time.monotonic() - t0:.1f} s busy")  # noqa: T201 - CLI entry point
        return 0
    assert bus is not None
    try:
        if args.kind == "spoof":
            db = get_database()
            names = [db.spec(n).name for n in args.ids.split("+")]
            enc = Encoder()  # no node: no TX allowlist, that is the point

            sent = _paced(bus, args.hz or 50.0, args.duration,
                          lambda: spoof_frames(names, args.force, enc))
        else:
            frame = can.Message(arbitration_id=args.id, data=bytes(8), is_extended_id=False)
            sent = _paced(bus, args.hz or 2000.0, args.duration, lambda: [frame])
    finally:
        bus.shutdown()
    print(f"{args.kind}: sent {sent} frames")  # noqa: T201 - CLI entry point
    return 0


if __name__ == "__main__":
    sys.exit(main())
