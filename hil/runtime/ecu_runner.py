"""The one ECU runner: recv -> decode -> ``ecu.step`` -> encode -> send.

Used by the HIL controller node (:mod:`hil.nodes.controller`), the deployed firmware
bundle (:mod:`hil.deploy.main`) and process replay (:mod:`hil.sim.replay`); shipped in
the bundle, so it needs only python-can and :mod:`firmware_py`.

* :class:`FrameIO`: the bus and codec of one process. A frame of a message the process
  does not receive is dropped by its ID, before decoding; every other frame is decoded
  with the project codec and accounted by outcome, never raising into the loop (malformed
  frames are counted and logged, a few at a time); frames are encoded with one
  :class:`~firmware_py.comm.codec.Encoder` per DBC node hosted (their TX allowlists),
  sent as CAN FD when longer than 8 bytes, stamped with the wall clock (what
  udp_multicast carries to the logger as the send time).
* :class:`EcuRunner`: one ECU application behind a :class:`FrameIO`. Time: realtime,
  the clock since start; lockstep, ``cycle * period`` where ``cycle`` counts the ECU's
  trigger frames (deterministic). Deadline misses (realtime): trigger gaps over 1.5
  periods. ``Status_<NODE>``: the ECU's state and faults with the last compute time and
  the misses, on an absolute 500 ms wall schedule (:class:`StatusSchedule`), in lockstep
  every 500 ms of ECU time instead (after that cycle's frames). A frame the ECU holds
  for its partner is released by :class:`WaitRelease`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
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

log = logging.getLogger("fourwics.node")

POLL_S = 0.05  # longest blocking receive, so a stop request is seen within 50 ms
CLASSIC_MAX_BYTES = 8  # longer frames are CAN FD
# Status_<NODE> cycle: the DBC's GenMsgCycleTime (500 ms)
STATUS_PERIOD_NS = get_database().spec("Status_CENTER").cycle_time_ns
DEADLINE_GAP_PERIODS = 1.5  # realtime: a trigger gap longer than this is a deadline miss
_LOG_FIRST = 5  # log this many bad frames of each kind, then every _LOG_EVERY-th
_LOG_EVERY = 100
_U16_MAX = 65535


def status_message(dbc_node: str) -> str:
    """The status message a DBC node sends (``Status_CENTER``, ``Status_WHEEL_FR``...)."""
    return f"Status_{dbc_node}"


def lockstep_status_cycles(period_ns: int) -> int:
    """In lockstep: a status frame every this many control cycles (500 ms of ECU time)."""
    return max(STATUS_PERIOD_NS // period_ns, 1)


def can_message(frame_id: int, data: bytes, timestamp: float | None = None) -> can.Message:
    """A standard-id frame to send, stamped with ``timestamp`` (default: the wall clock
    now, epoch s); CAN FD (with bit rate switch) when longer than 8 bytes."""
    fd = len(data) > CLASSIC_MAX_BYTES
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=fd,
                       bitrate_switch=fd,
                       timestamp=time.time() if timestamp is None else timestamp)


def status_signals(state: NodeState | int, compute_ns: int, deadline_misses: int,
                   faults: int) -> dict[str, SignalValue]:
    """``Status_<NODE>`` signals, each clamped to its field (compute time in us)."""
    return {"State": int(state),
            "ComputeTimeUs": min(max(round(compute_ns / 1e3), 0), _U16_MAX),
            "DeadlineMisses": min(max(int(deadline_misses), 0), _U16_MAX),
            "Faults": int(faults) & 0xFF}


class StatusSchedule:
    """The 500 ms status heartbeat on absolute wall deadlines. The first frame, or one
    after a stall of more than a period, restarts it from now (a full period on: no
    short gap, no burst)."""

    def __init__(self, period_ns: int = STATUS_PERIOD_NS,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.period_ns = period_ns
        self.clock_ns = clock_ns
        self.next_ns = 0  # wall (monotonic) time of the next status frame

    def due(self) -> bool:
        """True (and the next deadline set) when a status frame is due now."""
        now = self.clock_ns()
        if now < self.next_ns:
            return False
        nxt = self.next_ns + self.period_ns
        self.next_ns = nxt if nxt > now else now + self.period_ns
        return True

    def timeout_s(self) -> float:
        """Seconds to the next status frame (0 when due)."""
        return max((self.next_ns - self.clock_ns()) / 1e9, 0.0)

    def postpone(self) -> None:
        """Lockstep: cycles drive status; push the idle-time wall status a period on."""
        self.next_ns = self.clock_ns() + self.period_ns


@dataclass
class RxCounts:
    """What a node received, by outcome (frames the bus filter dropped are not seen)."""

    frames: int = 0
    good: int = 0
    foreign: int = 0  # error/remote/extended frames, unknown ids, ids not monitored
    own: int = 0  # this node's own frames looped back (udp_multicast, no bus filter)
    bad_dlc: int = 0
    bad_crc: int = 0
    bad_mac: int = 0
    out_of_range: int = 0
    repeated: int = 0
    skipped: int = 0
    lost: int = 0  # frames missing in skipped counter sequences
    bus_errors: int = 0


@dataclass
class TxCounts:
    frames: int = 0
    encode_errors: int = 0
    bus_errors: int = 0


_STATUS_FIELD = {
    DecodeStatus.BAD_DLC: "bad_dlc",
    DecodeStatus.BAD_CRC: "bad_crc",
    DecodeStatus.BAD_MAC: "bad_mac",
    DecodeStatus.OUT_OF_RANGE: "out_of_range",
    DecodeStatus.REPEATED: "repeated",
}


class FrameIO:
    """Bus and codec of process ``name``, which hosts DBC nodes ``dbc_nodes`` (message
    health is the ECU's job). ``rx_messages``: the DBC messages it listens to (others are
    counted as foreign and dropped). ``keys``: the SecOC pair keys of the hosted nodes
    (MACs filled and checked; the encoders and the decoder share one freshness manager);
    None: no MAC is checked and MACs are sent as zeros (tools, the logger)."""

    def __init__(self, name: str, bus: can.BusABC, dbc_nodes: Iterable[str],
                 rx_messages: Iterable[str], keys: KeyRing | None = None) -> None:
        self.node = name
        self.bus = bus
        dbc_nodes = tuple(dbc_nodes)
        fresh = Freshness()
        # a run starts at control cycle 0 (as a SecOC key session starts its freshness
        # at 0): a frame of cycle 0 that overtakes the node's first sensor frame (another
        # bus, a busy sender) is verified, not rejected; a node started later still
        # learns the count from its first genuine frame
        fresh.observe(0)
        self.decoder = Decoder(keys=keys, nodes=dbc_nodes, freshness=fresh)
        self.monitored = frozenset(rx_messages)
        self._owner: dict[str, Encoder] = {}
        self.last_sent: tuple[int, bytes] | None = None  # the last frame sent (id, data)
        db = get_database()
        for dbc_node in dbc_nodes:
            enc = Encoder(dbc_node, keys=keys, freshness=fresh)
            for msg in db.tx_allowlist(dbc_node):
                self._owner[msg] = enc
        db.warm([*self._owner, *self.monitored])  # no compilation in the first cycle
        self._own_ids = frozenset(db.spec(n).frame_id for n in self._owner)
        self._rx_ids = frozenset(db.spec(n).frame_id for n in self.monitored)
        self.rx = RxCounts()
        self.tx = TxCounts()
        self._bad_logged: dict[str, int] = {}

    def counts(self) -> dict[str, Any]:
        """``{"rx": ..., "tx": ...}`` for the run statistics."""
        return {"rx": asdict(self.rx), "tx": asdict(self.tx)}

    def _note_bad(self, kind: str, msg: can.Message, detail: str = "") -> None:
        n = self._bad_logged.get(kind, 0) + 1
        self._bad_logged[kind] = n
        if n <= _LOG_FIRST or n % _LOG_EVERY == 0:
            log.warning("%s: %s frame #%d id=0x%X dlc=%d %s", self.node, kind, n,
                        msg.arbitration_id, len(msg.data), detail)

    def recv(self, timeout_s: float) -> tuple[Decoded, can.Message] | None:
        """One frame (or None after ``timeout_s``), decoded and accounted; never raises.

        Returns frames of monitored messages whatever their status (check
        ``Decoded.ok``); foreign frames are counted and swallowed.
        """
        try:
            msg = self.bus.recv(max(timeout_s, 0.0))
        except (can.CanError, OSError, ValueError, TypeError) as exc:
            # a malformed datagram on udp_multicast surfaces as an unpack error here
            self.rx.bus_errors += 1
            if self.rx.bus_errors <= _LOG_FIRST:
                log.warning("%s: receive error: %s", self.node, exc)
            return None
        if msg is None:
            return None
        self.rx.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.rx.foreign += 1
            self._note_bad("foreign", msg)
            return None
        if msg.arbitration_id not in self._rx_ids:  # by ID, before any decoding
            if msg.arbitration_id in self._own_ids:
                self.rx.own += 1  # e.g. the passive plant, which filters nothing
            else:
                self.rx.foreign += 1
                self._note_bad("foreign", msg)
            return None
        try:
            d = self.decoder.decode(msg.arbitration_id, msg.data)
        except Exception as exc:  # the codec never raises; belt and braces for the loop
            self.rx.bad_dlc += 1
            self._note_bad("undecodable", msg, str(exc))
            return None
        if d.ok:
            self.rx.good += 1
            if d.status is DecodeStatus.SKIPPED:
                self.rx.skipped += 1
                self.rx.lost += d.lost
        else:
            field = _STATUS_FIELD.get(d.status, "bad_dlc")
            setattr(self.rx, field, getattr(self.rx, field) + 1)
            if d.status is not DecodeStatus.REPEATED:
                self._note_bad(field, msg, d.name)
        return d, msg

    def send(self, message: str, signals: dict[str, SignalValue]) -> int | None:
        """Encode (saturating out-of-range values) and send; returns the AliveCounter used.

        Returns None (counted, logged) if the frame could not be encoded or sent.
        """
        enc = self._owner.get(message)
        if enc is None:
            raise ValueError(f"{self.node} may not send {message} (not in its TX allowlist)")
        counter = enc.counters.peek(message)
        try:
            fid, data = enc.encode(message, signals, strict=False)
        except CodecError as exc:  # NaN or a missing signal: a bug upstream, keep running
            self.tx.encode_errors += 1
            if self.tx.encode_errors <= _LOG_FIRST:
                log.error("%s: cannot encode %s: %s", self.node, message, exc)
            return None
        self.last_sent = (fid, data)
        try:
            self.bus.send(can_message(fid, data))
        except (can.CanError, OSError) as exc:
            self.tx.bus_errors += 1
            if self.tx.bus_errors <= _LOG_FIRST:
                log.warning("%s: send %s failed: %s", self.node, message, exc)
            return None
        self.tx.frames += 1
        return counter

    def send_status(self, dbc_node: str, state: NodeState, compute_ns: int,
                    deadline_misses: int, faults: int) -> None:
        """One ``Status_<dbc_node>`` frame (:func:`status_signals`)."""
        self.send(status_message(dbc_node),
                  status_signals(state, compute_ns, deadline_misses, faults))

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        except Exception as exc:  # closing must not mask the node's own result
            log.warning("%s: bus shutdown: %s", self.node, exc)


class WaitRelease:
    """When a frame the ECU holds for its partner is released: realtime, at the ECU's own
    deadline; lockstep, after ``lockstep_wait_s`` of wall time (ECU time does not move
    while it waits)."""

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
    """ECU application ``ecu`` behind ``io``, control period ``period_ns``.

    ``io`` may be None and attached later (a node opens its bus after it is built).
    ``lockstep``: ECU time from trigger frames, a held frame released after
    ``lockstep_wait_s`` of wall time. ``clock``: the realtime ECU clock (default
    monotonic; replay passes the log's). ``compute_ns``: a list that gets every step's
    compute time (ns; None keeps only the last).
    """

    io: FrameIO

    def __init__(self, ecu: Ecu, io: FrameIO | None, period_ns: int, *, lockstep: bool,
                 lockstep_wait_s: float = 0.1, clock: Clock | None = None,
                 compute_ns: list[int] | None = None) -> None:
        self.ecu = ecu
        if io is not None:
            self.io = io
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.waits = WaitRelease(ecu, lockstep, lockstep_wait_s)
        self.clock = clock or MonotonicClock()
        self.trigger = getattr(ecu, "trigger", "")
        self.status_cycles = lockstep_status_cycles(period_ns)
        self.status = StatusSchedule()
        self.compute_ns = compute_ns
        self.t0_ns = self.clock.now_ns()
        self.cycle = -1
        self.state = NodeState.INIT
        self.last_compute_ns = 0
        self.deadline_misses = 0
        self._last_trigger_ns: int | None = None
        self._status_due = False

    # -- time --------------------------------------------------------------------------
    def now_ns(self) -> int:
        """ECU time (ns): lockstep ``cycle * period``, realtime the clock since start."""
        if self.lockstep:
            return max(self.cycle, 0) * self.period_ns
        return self.clock.now_ns() - self.t0_ns

    def begin_cycle(self) -> None:
        """A trigger frame: count the cycle; realtime, a gap over 1.5 periods is a miss."""
        self.cycle += 1
        wall = self.clock.now_ns()
        if self.lockstep:
            self.status.postpone()
            if self.cycle % self.status_cycles == 0:
                self._status_due = True
        elif self._last_trigger_ns is not None and (
                wall - self._last_trigger_ns > DEADLINE_GAP_PERIODS * self.period_ns):
            self.deadline_misses += 1
        self._last_trigger_ns = wall

    # -- status ------------------------------------------------------------------------
    def send_status(self) -> None:
        # before the first cycle no input is expected yet: READY reports no faults
        faults = 0 if self.state == NodeState.READY else self.ecu.faults(self.now_ns())
        self.io.send_status(self.ecu.dbc_node, self.state, self.last_compute_ns,
                            self.deadline_misses, faults)

    # -- one event ---------------------------------------------------------------------
    def _sent(self, tx: list[Tx], t0: int) -> None:
        if tx:
            self.last_compute_ns = time.perf_counter_ns() - t0
            if self.compute_ns is not None:
                self.compute_ns.append(self.last_compute_ns)
            for name, signals in tx:
                self.io.send(name, signals)
            self.state = self.ecu.state
            if self._status_due:
                self._status_due = False
                self.send_status()
        self.waits.note()

    def on_frame(self, d: Decoded) -> None:
        """One received frame: step the ECU with it, send what it answers."""
        if d.name == self.trigger:
            self.begin_cycle()
        t0 = time.perf_counter_ns()
        self._sent(self.ecu.step([d], self.now_ns()), t0)

    def poll(self) -> None:
        """After every receive (or receive timeout): release a frame that waited long
        enough."""
        left = self.waits.left_s(self.now_ns())
        if left is None or left > 0:
            return
        t0 = time.perf_counter_ns()
        self._sent(self.waits.release(self.now_ns()), t0)

    def timeout_s(self) -> float:
        """Longest blocking receive before :meth:`poll` or the status must run."""
        left = self.waits.left_s(self.now_ns())
        return max(0.0, min(POLL_S, self.status.timeout_s(), POLL_S if left is None else left))

    def run(self, stop: Callable[[], bool]) -> int:
        """Serve frames until ``stop()``; the exit code (0)."""
        self.state = NodeState.READY
        self.send_status()
        self.status.due()
        while not stop():
            r = self.io.recv(self.timeout_s())
            if r is not None:
                self.on_frame(r[0])
            self.poll()
            if self.status.due():
                self.send_status()
        return 0
