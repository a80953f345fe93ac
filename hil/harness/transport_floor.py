"""The transport floor of a bus: one-hop latency between two idle processes, measured.

Before a HIL run starts, the orchestrator pings an echo process on the run's own bus
(:func:`measure_transport_floor`): a ``PING`` frame out, the echo answers with ``PONG``,
one exchange in flight at a time; one hop is half the round trip. Every latency chain
of the run is then reported against this floor (ratio of p99s), which separates what
the transport costs from what scheduling and contention add.

The frames are data-less (DLC 0) and told apart by ID only, outside the DBC's ID range
(nothing is packed), and they are sent before the logger starts, so no run log holds
them. On python-can ``virtual`` (in-process only) the echo runs in a thread.
Both sides try the controllers' SCHED_FIFO priority (as the nodes do), so the floor is
measured under the scheduling the chains run with; where RT is not permitted both run
at normal priority and the result says so.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import can

from hil.analysis.stats import p50_p99_max
from hil.can.bus import open_bus, resolve_bus_spec

PING_ID = 0x7F0  # above every DBC ID (Status_* end at 0x70A)
PONG_ID = 0x7F1
STOP_ID = 0x7F2
DEFAULT_PINGS = 200
PING_INTERVAL_S = 0.005  # between exchanges: the echo is idle when the ping arrives
REPLY_TIMEOUT_S = 0.05  # a pong later than this counts as lost
READY_TIMEOUT_S = 10.0  # wall time for the echo process to answer its first ping
ECHO_IDLE_EXIT_S = 30.0  # an echo that hears nothing this long exits by itself


def _filters(can_id: int) -> list[dict[str, Any]]:
    return [{"can_id": can_id, "can_mask": 0x7FF, "extended": False}]


def _try_fifo(priority: int) -> int:
    """SCHED_FIFO at ``priority`` for this thread/process; the priority got (0: none)."""
    if priority <= 0:
        return 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return 0
    return priority


def _normal_scheduling() -> None:
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def echo(spec: str, priority: int = 0, stop: threading.Event | None = None,
         idle_exit_s: float = ECHO_IDLE_EXIT_S) -> int:
    """Answer every PING with a PONG until STOP, ``stop`` or ``idle_exit_s`` of silence."""
    _try_fifo(priority)
    bus = open_bus(spec, can_filters=_filters(PING_ID) + _filters(STOP_ID))
    pong = can.Message(arbitration_id=PONG_ID, is_extended_id=False, data=b"")
    answered = 0
    last = time.monotonic()
    try:
        while stop is None or not stop.is_set():
            msg = bus.recv(0.05)
            if msg is None:
                if time.monotonic() - last > idle_exit_s:
                    break
                continue
            last = time.monotonic()
            if msg.arbitration_id == STOP_ID:
                break
            if msg.arbitration_id == PING_ID:
                bus.send(pong)
                answered += 1
    finally:
        bus.shutdown()
    return answered


def _start_echo(spec: str, priority: int) -> tuple[subprocess.Popen[bytes] | None,
                                                     threading.Thread | None,
                                                     threading.Event]:
    stop = threading.Event()
    if resolve_bus_spec(spec).interface == "virtual":
        t = threading.Thread(target=echo, args=(spec, 0, stop), daemon=True)
        t.start()
        return None, t, stop
    argv = [sys.executable, "-m", "hil.harness.transport_floor", "--echo", "--priority",
            str(priority), spec]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    return proc, None, stop


def measure_transport_floor(spec: str, pings: int = DEFAULT_PINGS, priority: int = 0,
                            interval_s: float = PING_INTERVAL_S) -> dict[str, Any]:
    """Ping-pong ``pings`` times with an echo process on bus ``spec``.

    Returns ``one_hop_us`` (p50/p99/max of half the round trip, µs), ``round_trip_us``,
    ``pings``, ``answered``, ``lost``, ``priority`` (the SCHED_FIFO priority both sides
    asked for; ``sched_fifo`` whether this side got it) and ``method``. An echo that
    never answers gives ``answered`` 0 and no percentiles (``error`` says why).
    """
    if pings < 1:
        raise ValueError(f"transport floor needs at least 1 ping, got {pings}")
    proc, thread, stop = _start_echo(spec, priority)
    got_fifo = _try_fifo(priority) if thread is None else 0
    bus = open_bus(spec, can_filters=_filters(PONG_ID))
    ping = can.Message(arbitration_id=PING_ID, is_extended_id=False, data=b"")
    rtt_ns: list[int] = []
    lost = 0
    result: dict[str, Any] = {"bus": spec, "pings": pings, "priority": priority,
                              "sched_fifo": bool(got_fifo),
                              "method": "ping-pong with an idle echo "
                                        f"{'thread' if thread else 'process'}, DLC 0, "
                                        "one hop = round trip / 2"}
    try:
        if not _wait_ready(bus, ping):
            result.update(answered=0, lost=pings, one_hop_us=None, round_trip_us=None,
                          error=f"no echo within {READY_TIMEOUT_S:g} s")
            return result
        for _ in range(pings):
            time.sleep(interval_s)
            t0 = time.perf_counter_ns()
            bus.send(ping)
            reply = bus.recv(REPLY_TIMEOUT_S)
            t1 = time.perf_counter_ns()
            if reply is None or reply.arbitration_id != PONG_ID:
                lost += 1
                continue
            rtt_ns.append(t1 - t0)
        result.update(answered=len(rtt_ns), lost=lost,
                      round_trip_us=p50_p99_max(rtt_ns, 1e-3),
                      one_hop_us=p50_p99_max([r / 2 for r in rtt_ns], 1e-3))
        return result
    finally:
        if got_fifo:
            _normal_scheduling()
        with contextlib.suppress(can.CanError, OSError):
            bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False, data=b""))
        bus.shutdown()
        stop.set()
        if thread is not None:
            thread.join(2.0)
        if proc is not None:
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _wait_ready(bus: can.BusABC, ping: can.Message) -> bool:
    """Ping every 20 ms until the echo answers (it takes a moment to start)."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        bus.send(ping)
        if bus.recv(0.02) is not None:
            while bus.recv(0.02) is not None:  # answers to earlier warm-up pings
                pass
            return True
    return False


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.harness.transport_floor [--echo] SPEC``: the echo side (or a measurement)."""
    ap = argparse.ArgumentParser(prog="python -m hil.harness.transport_floor")
    ap.add_argument("spec")
    ap.add_argument("--echo", action="store_true")
    ap.add_argument("--priority", type=int, default=0)
    ap.add_argument("--pings", type=int, default=DEFAULT_PINGS)
    args = ap.parse_args(argv)
    if args.echo:
        echo(args.spec, args.priority)
        return 0
    import json

    sys.stdout.write(json.dumps(measure_transport_floor(args.spec, args.pings,
                                                        args.priority), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
