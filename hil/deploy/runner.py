"""The lean ECU runner: recv -> decode -> ``ecu.step`` -> encode -> send, nothing else.

What a firmware bundle runs on a target (python-can, msgpack, cantools only). Time:
realtime, the wall clock since start; lockstep, ``cycle * period`` where ``cycle``
counts the ECU's trigger frames (deterministic, as in a HIL lockstep run). A frame
waiting for its partner (a local's sensor frame for its cycle's target) is released by
the ECU's own deadline in realtime, after ``lockstep_wait_s`` of wall time in lockstep.
``Status_<NODE>`` goes out on an absolute 500 ms schedule (:class:`~hil.runtime.rate.Rate`,
the DBC cycle time), in lockstep every 500 ms of ECU time (25 cycles of 20 ms).

Before it sends anything the runner listens (:func:`bus_owner_check`): a frame with one
of its own IDs means another node already sends them, and it refuses to start.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from firmware_py.comm.codec import (
    CodecError,
    Decoded,
    Decoder,
    DecodeStatus,
    Encoder,
    NodeState,
    SignalValue,
    get_database,
)
from firmware_py.comm.secoc import Freshness, KeyRing
from firmware_py.ecu import Ecu, Tx
from hil.runtime.clock import Clock, MonotonicClock
from hil.runtime.rate import Rate

log = logging.getLogger("fourwics.target")

POLL_S = 0.05  # longest blocking receive: a stop request is seen within 50 ms
LISTEN_CYCLES = 2  # startup listen: this many cycle times of the node's slowest TX message


class StartupRefusedError(Exception):
    """The runner must not start (the message is one line for the user)."""


def status_message(dbc_node: str) -> str:
    return f"Status_{dbc_node}"


def listen_time_s(dbc_node: str) -> float:
    """Startup listen window: ``LISTEN_CYCLES`` x the longest DBC cycle time of the node's
    TX messages (its status frame, 500 ms: 1 s), so a running twin is heard at least once."""
    db = get_database()
    return LISTEN_CYCLES * max(db.spec(n).cycle_time_ns for n in db.tx_allowlist(dbc_node)) / 1e9


def bus_owner_check(bus: can.BusABC, dbc_node: str, listen_s: float,
                    clock: Callable[[], float] = time.monotonic) -> None:
    """Listen ``listen_s`` s for frames with ``dbc_node``'s TX IDs; refuse if one is heard.

    The bus must pass those IDs (the runner opens it with its RX and TX filters).
    """
    db = get_database()
    own = {db.spec(n).frame_id: n for n in db.tx_allowlist(dbc_node)}
    end = clock() + listen_s
    while (left := end - clock()) > 0:
        msg = bus.recv(min(left, POLL_S))
        if msg is not None and not msg.is_extended_id and msg.arbitration_id in own:
            raise StartupRefusedError(
                f"another node already sends {own[msg.arbitration_id]} "
                f"(0x{msg.arbitration_id:03X}) on this bus; stop it before starting "
                f"{dbc_node}")


class WaitRelease:
    """When a frame the ECU holds for its partner is released (shared with the HIL
    controller node): realtime, at the ECU's own deadline; lockstep, after
    ``lockstep_wait_s`` of wall time (ECU time does not move while it waits)."""

    def __init__(self, ecu: Ecu, lockstep: bool, lockstep_wait_s: float) -> None:
        self.ecu = ecu
        self.lockstep = lockstep
        self.lockstep_wait_s = lockstep_wait_s
        self._wall_ns: int | None = None

    def note(self) -> None:
        """After every step: start (or stop) the lockstep wall timer."""
        if not self.ecu.waiting:
            self._wall_ns = None
        elif self._wall_ns is None:
            self._wall_ns = time.monotonic_ns()

    def left_s(self, now_ns: int) -> float | None:
        """Seconds until a waiting frame must be released (None: nothing waits)."""
        if not self.ecu.waiting:
            return None
        if self.lockstep:
            assert self._wall_ns is not None
            return self.lockstep_wait_s - (time.monotonic_ns() - self._wall_ns) / 1e9
        deadline = self.ecu.deadline_ns()
        return None if deadline is None else (deadline - now_ns) / 1e9

    def release(self, now_ns: int) -> list[Tx]:
        """Handle the waiting frame now (lockstep: flush; realtime: the ECU's deadline)."""
        return self.ecu.flush(now_ns) if self.lockstep else self.ecu.step([], now_ns)


class EcuRunner:
    """One ECU application on one bus (``lockstep``: ECU time from trigger frames)."""

    def __init__(self, ecu: Ecu, bus: can.BusABC, period_ns: int, *, lockstep: bool,
                 lockstep_wait_s: float = 0.1, clock: Clock | None = None,
                 keys: KeyRing | None = None) -> None:
        self.ecu = ecu
        self.bus = bus
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.waits = WaitRelease(ecu, lockstep, lockstep_wait_s)
        self.clock = clock or MonotonicClock()
        self.trigger = getattr(ecu, "trigger", "")
        db = get_database()
        fresh = Freshness()  # the node's SecOC freshness manager (encoder and decoder)
        self.encoder = Encoder(ecu.dbc_node, keys=keys, freshness=fresh)
        self.decoder = Decoder(keys=keys, nodes=(ecu.dbc_node,), freshness=fresh)
        self.monitored = frozenset(ecu.rx_messages)
        self.rx_ids = frozenset(db.spec(n).frame_id for n in self.monitored)
        self.own_ids = frozenset(db.spec(n).frame_id for n in db.tx_allowlist(ecu.dbc_node))
        self.status_period_ns = db.spec(status_message(ecu.dbc_node)).cycle_time_ns
        self.status_cycles = max(self.status_period_ns // period_ns, 1)
        self.t0_ns = self.clock.now_ns()
        self.cycle = -1
        self.state = NodeState.INIT
        self.stop_requested = False
        self.last_compute_ns = 0
        self.deadline_misses = 0
        self.tx_frames = 0
        self.rx_good = 0
        self.rx_bad = 0
        self.encode_errors = 0
        self._last_trigger_ns: int | None = None
        self._status_due = False
        self.status_rate = Rate(self.status_period_ns, self.clock, start_ns=self.t0_ns)

    @staticmethod
    def filters(dbc_node: str, rx: Iterable[str], with_own: bool) -> list[Any]:
        """Receive filters: the RX messages (``with_own``: and the node's TX IDs, to listen)."""
        db = get_database()
        names = set(rx) | (set(db.tx_allowlist(dbc_node)) if with_own else set())
        return db.filters_for(names)

    # -- time --------------------------------------------------------------------------
    def now_ns(self) -> int:
        if self.lockstep:
            return max(self.cycle, 0) * self.period_ns
        return self.clock.now_ns() - self.t0_ns

    # -- receive -----------------------------------------------------------------------
    def receive(self, timeout_s: float) -> Decoded | None:
        """One monitored frame (any status), or None; never raises."""
        try:
            msg = self.bus.recv(max(timeout_s, 0.0))
        except (can.CanError, OSError, ValueError, TypeError) as exc:
            log.warning("receive error: %s", exc)
            return None
        if msg is None or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return None
        fid = msg.arbitration_id
        if fid in self.own_ids and fid not in self.rx_ids:
            return None
        d = self.decoder.decode(fid, msg.data)
        if d.status is DecodeStatus.UNKNOWN_ID or d.name not in self.monitored:
            return None
        if d.ok:
            self.rx_good += 1
        else:
            self.rx_bad += 1
        return d

    # -- send --------------------------------------------------------------------------
    def send(self, name: str, signals: dict[str, SignalValue]) -> None:
        try:
            fid, data = self.encoder.encode(name, signals, strict=False)
        except CodecError as exc:  # NaN or a missing signal: a bug upstream, keep running
            self.encode_errors += 1
            log.error("cannot encode %s: %s", name, exc)
            return
        fd = len(data) > 8  # CAN FD frames, with bit rate switch
        try:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                      timestamp=time.time(), is_fd=fd, bitrate_switch=fd))
        except (can.CanError, OSError) as exc:
            log.warning("send %s failed: %s", name, exc)
            return
        self.tx_frames += 1

    def send_status(self) -> None:
        # before the first cycle no input is expected yet: READY reports no faults
        faults = 0 if self.state == NodeState.READY else self.ecu.faults(self.now_ns())
        self.send(status_message(self.ecu.dbc_node), {
            "State": int(self.state),
            "ComputeTimeUs": min(max(round(self.last_compute_ns / 1e3), 0), 65535),
            "DeadlineMisses": min(self.deadline_misses, 65535),
            "Faults": faults & 0xFF,
        })

    def _sent(self, tx: list[Tx], t0: int) -> None:
        if tx:
            self.last_compute_ns = time.perf_counter_ns() - t0
            for name, signals in tx:
                self.send(name, signals)
            self.state = self.ecu.state
            if self._status_due:
                self._status_due = False
                self.send_status()
        self.waits.note()

    # -- one event ---------------------------------------------------------------------
    def on_frame(self, d: Decoded) -> None:
        if d.name == self.trigger:
            self._begin_cycle()
        t0 = time.perf_counter_ns()
        self._sent(self.ecu.step([d], self.now_ns()), t0)

    def _begin_cycle(self) -> None:
        self.cycle += 1
        wall = self.clock.now_ns()
        if self.lockstep:
            # cycles drive status: push the idle-time wall schedule a period on
            self.status_rate.next_ns = wall + self.status_period_ns
            if self.cycle % self.status_cycles == 0:
                self._status_due = True
        elif self._last_trigger_ns is not None and (
                wall - self._last_trigger_ns > 1.5 * self.period_ns):
            self.deadline_misses += 1
        self._last_trigger_ns = wall

    def poll(self) -> None:
        """Release a frame that waited long enough."""
        left = self.waits.left_s(self.now_ns())
        if left is None or left > 0:
            return
        t0 = time.perf_counter_ns()
        self._sent(self.waits.release(self.now_ns()), t0)

    def timeout_s(self) -> float:
        left = self.waits.left_s(self.now_ns())
        status = self.status_rate.remaining_ns() / 1e9
        return max(0.0, min(POLL_S, status, POLL_S if left is None else left))

    def run(self) -> int:
        """Serve frames until :attr:`stop_requested`; the exit code (0)."""
        self.state = NodeState.READY
        self.send_status()
        self.status_rate.mark(self.status_rate.next_ns)
        while not self.stop_requested:
            d = self.receive(self.timeout_s())
            if d is not None:
                self.on_frame(d)
            self.poll()
            if self.status_rate.due():
                self.status_rate.mark()
                self.send_status()
        return 0
