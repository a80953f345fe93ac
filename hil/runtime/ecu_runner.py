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
* :class:`EcuRunner`: one ECU application behind a :class:`FrameIO`, on logical
  execution time (:mod:`firmware_py.comm.let`): every frame of a control-rate message
  is stepped at its cycle's instant ``t_k`` (:class:`CycleSync` maps it to its cycle);
  the runner only maps wall time to events. Realtime: a frame that arrived (its receive
  stamp) at or after its give-up instant is dropped as a counted miss with its
  lateness, and the ECU is stepped with no frames at the give-up instant of the cycle it
  waits for. Lockstep: nothing is late; a waiting cycle is given up after
  ``lockstep_wait_s`` of wall time. Replay: the misses come from the run's record.
  Deadline misses (realtime): trigger gaps over 1.5 periods. ``Status_<NODE>``: the
  ECU's state and faults with the last compute time and the misses, on an absolute
  500 ms wall schedule (:class:`StatusSchedule`), in lockstep every 500 ms of ECU time
  instead (after that cycle's frames).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import can

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S
from firmware_py.comm.auth import sync_message, trip_sources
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
from firmware_py.comm.let import LetTable, let_table
from firmware_py.comm.nvstate import StateFile
from firmware_py.comm.secoc import Freshness, KeyRing
from firmware_py.ecu import Ecu
from fourwics_contract import CYCLE_MOD

log = logging.getLogger("fourwics.node")

POLL_S = 0.05  # longest blocking receive, so a stop request is seen within 50 ms
CLASSIC_MAX_BYTES = 8  # longer frames are CAN FD
# Status_<NODE> cycle: the DBC's GenMsgCycleTime (500 ms)
STATUS_PERIOD_NS = get_database().spec("Status_CENTER").cycle_time_ns
DEADLINE_GAP_PERIODS = 1.5  # realtime: a trigger gap longer than this is a deadline miss
_LOG_FIRST = 5  # log this many bad frames of each kind, then every _LOG_EVERY-th
_LOG_EVERY = 100
_U16_MAX = 65535
MAX_MISS_RECORDS = 100_000  # misses kept with cycle and lateness (more are counted only)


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
                 rx_messages: Iterable[str], keys: KeyRing | None = None,
                 state_path: str | Path | None = None) -> None:
        self.node = name
        self.bus = bus
        dbc_nodes = tuple(dbc_nodes)
        fresh = Freshness()
        # the node's non-volatile SecOC state (trips, highest accepted freshness values);
        # None: volatile (tools, replay)
        self.state_file = StateFile(state_path, fresh, name)
        # the freshness sources hosted here begin their next trip, stored before use
        self.sources = tuple(s for s in trip_sources(get_database()) if s in dbc_nodes)
        for source in self.sources:
            fresh.start_trip(source)
        self.state_file.sync()
        # a run starts at control cycle 0: a frame of cycle 0 that overtakes the node's
        # first sensor frame (another bus, a busy sender) is verified, not rejected; a
        # node started later learns the count from its first authentic sensor frame
        fresh.observe(0)
        self.freshness = fresh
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
        """One frame of a monitored message (or None when none came within
        ``timeout_s``), decoded and accounted; never raises.

        Returns frames of monitored messages whatever their status (check
        ``Decoded.ok``); foreign frames are counted and swallowed (the wait goes on for
        what is left of ``timeout_s``: None means the bus had nothing more).
        """
        end_ns = time.monotonic_ns() + int(max(timeout_s, 0.0) * 1e9)
        while True:
            got = self._recv_one(max(end_ns - time.monotonic_ns(), 0) / 1e9)
            if got is not True:
                return None if got is False else got

    def _recv_one(self, timeout_s: float) -> tuple[Decoded, can.Message] | bool | None:
        """One frame: decoded, None (nothing came), or True (swallowed: receive again)."""
        try:
            msg = self.bus.recv(timeout_s)
        except (can.CanError, OSError, ValueError, TypeError) as exc:
            # a malformed datagram on udp_multicast surfaces as an unpack error here
            self.rx.bus_errors += 1
            if self.rx.bus_errors <= _LOG_FIRST:
                log.warning("%s: receive error: %s", self.node, exc)
            return True
        if msg is None:
            return None
        self.rx.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.rx.foreign += 1
            self._note_bad("foreign", msg)
            return True
        if msg.arbitration_id not in self._rx_ids:  # by ID, before any decoding
            if msg.arbitration_id in self._own_ids:
                self.rx.own += 1  # e.g. the passive plant, which filters nothing
            else:
                self.rx.foreign += 1
                self._note_bad("foreign", msg)
            return True
        try:
            d = self.decoder.decode(msg.arbitration_id, msg.data)
        except Exception as exc:  # the codec never raises; belt and braces for the loop
            self.rx.bad_dlc += 1
            self._note_bad("undecodable", msg, str(exc))
            return True
        if self.freshness.persist_due:
            self.state_file.sync()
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
        frame = self.encode(message, signals)
        if frame is None or not self.send_frame(*frame):
            return None
        return counter

    def encode(self, message: str, signals: dict[str, SignalValue]) -> tuple[int, bytes] | None:
        """``(id, data)`` of ``message`` (saturating), its AliveCounter taken; None
        (counted, logged) when it cannot be encoded. Sent later by :meth:`send_frame`."""
        enc = self._owner.get(message)
        if enc is None:
            raise ValueError(f"{self.node} may not send {message} (not in its TX allowlist)")
        try:
            frame = enc.encode(message, signals, strict=False)
            if self.freshness.persist_due:  # before the frame that needs it goes out
                self.state_file.sync()
            return frame
        except CodecError as exc:  # NaN, a missing signal, no freshness value: not sent
            self.tx.encode_errors += 1
            if self.tx.encode_errors <= _LOG_FIRST:
                log.error("%s: cannot encode %s: %s", self.node, message, exc)
            return None

    def send_frame(self, frame_id: int, data: bytes) -> bool:
        """Send an encoded frame now (False, counted and logged, when the bus refuses)."""
        self.last_sent = (frame_id, data)
        try:
            self.bus.send(can_message(frame_id, data))
        except (can.CanError, OSError) as exc:
            self.tx.bus_errors += 1
            if self.tx.bus_errors <= _LOG_FIRST:
                log.warning("%s: send 0x%X failed: %s", self.node, frame_id, exc)
            return False
        self.tx.frames += 1
        return True

    def send_status(self, dbc_node: str, state: NodeState, compute_ns: int,
                    deadline_misses: int, faults: int,
                    extra: Mapping[str, SignalValue] | None = None) -> None:
        """One ``Status_<dbc_node>`` frame (:func:`status_signals`; ``extra``: the
        signals of that node's Status beyond them)."""
        self.send(status_message(dbc_node),
                  {**status_signals(state, compute_ns, deadline_misses, faults),
                   **(extra or {})})

    def send_sync(self) -> None:
        """The ``TripSync_<NODE>`` of every freshness source hosted here."""
        for source in self.sources:
            self.send(sync_message(source), {"TripCounter": self.freshness.trips[source]})

    def shutdown(self) -> None:
        try:
            self.state_file.close()
        except OSError as exc:
            log.warning("%s: cannot write the SecOC state: %s", self.node, exc)
        try:
            self.bus.shutdown()
        except Exception as exc:  # closing must not mask the node's own result
            log.warning("%s: bus shutdown: %s", self.node, exc)



def nearest_cycle(index: int, ref: int) -> int:
    """The cycle with CycleIndex ``index`` nearest to cycle ``ref`` (within -8..+7)."""
    half = CYCLE_MOD // 2
    return ref + (index - ref + half) % CYCLE_MOD - half


def latest_cycle(index: int, ref: int) -> int:
    """The latest cycle with CycleIndex ``index`` at or before cycle ``ref``."""
    return ref - (ref - index) % CYCLE_MOD


class CycleSync:
    """The control cycle of each received frame and the instant of cycle 0.

    A frame's cycle is its ``CycleCount`` when it carries one, else the cycle with its
    ``CycleIndex`` where its arrival falls: realtime, the latest at or before
    ``(arrival - t0 - release) / T`` rounded (a frame is never sent before its release);
    lockstep, the one nearest the latest cycle seen. The first frame of a run is taken as
    cycle ``CycleIndex`` (a node starts before the road, or under 16 cycles into it: a
    later start only shifts its time by whole turns of the index). Realtime, ``t0_ns``
    (in the arrivals' clock) is the lower envelope of ``arrival - k T - release`` over
    every frame: none arrives before its release, so the least delayed one bounds it best.
    """

    def __init__(self, period_ns: int, release_ns: Mapping[str, int], realtime: bool) -> None:
        self.period_ns = period_ns
        self.release_ns = release_ns
        self.realtime = realtime
        self.t0_ns: int | None = None
        self.latest = -1

    def cycle(self, name: str, index: int, count: int | None, arrival_ns: int) -> int:
        """The cycle of a frame of ``name`` with ``index`` (and ``count``) arriving at
        ``arrival_ns``; realtime, the estimate of ``t0_ns`` follows it."""
        period = self.period_ns
        rel = self.release_ns.get(name, 0)
        if count is not None:
            k = count
        elif self.latest < 0:
            k = index
        elif self.realtime:
            assert self.t0_ns is not None
            k = latest_cycle(index, (arrival_ns - self.t0_ns - rel + period // 2) // period)
        else:
            k = nearest_cycle(index, self.latest)
        if self.realtime:
            est = arrival_ns - k * period - rel
            if self.t0_ns is None or est < self.t0_ns:
                self.t0_ns = est
        if k > self.latest:
            self.latest = k
        return k


class MissRecord:
    """The LET misses of one ECU: ``(cycle, message)`` given up or dropped as late, with
    the lateness (ns after the give-up instant; None: never arrived). Bounded: after
    ``MAX_MISS_RECORDS`` only counted."""

    def __init__(self) -> None:
        self.items: dict[tuple[int, str], int | None] = {}
        self.late_frames = 0
        self.given_up = 0
        self.dropped_records = 0

    def _room(self, key: tuple[int, str]) -> bool:
        if key in self.items or len(self.items) < MAX_MISS_RECORDS:
            return True
        self.dropped_records += 1
        return False

    def late(self, cycle: int, message: str, lateness_ns: int) -> None:
        self.late_frames += 1
        key = (cycle, message)
        if self._room(key) and self.items.get(key) is None:
            self.items[key] = lateness_ns

    def missing(self, cycle: int, message: str) -> None:
        self.given_up += 1
        key = (cycle, message)
        if self._room(key):
            self.items.setdefault(key, None)

    def as_list(self) -> list[dict[str, Any]]:
        """``[{"cycle", "frame", "lateness_ms"}]`` by cycle, then message."""
        return [{"cycle": k, "frame": m, "lateness_ms": None if v is None else v / 1e6}
                for (k, m), v in sorted(self.items.items())]

    def as_dict(self) -> dict[str, Any]:
        return {"count": len(self.items) + self.dropped_records, "late_frames": self.late_frames,
                "inputs_given_up": self.given_up, "not_recorded": self.dropped_records,
                "misses": self.as_list()}


class WaitRelease:
    """Lockstep: a cycle the ECU waits to complete is given up after ``lockstep_wait_s``
    of wall time (ECU time does not move while it waits)."""

    def __init__(self, ecu: Ecu, lockstep_wait_s: float) -> None:
        self.ecu = ecu
        self.lockstep_wait_s = lockstep_wait_s
        self._wall_ns: int | None = None

    def note(self) -> None:
        """After every step: start (or stop) the wall timer."""
        if not self.ecu.waiting:
            self._wall_ns = None
        elif self._wall_ns is None:
            self._wall_ns = time.monotonic_ns()

    def left_s(self) -> float | None:
        """Seconds until the waiting cycle is given up (None: nothing waits)."""
        if not self.ecu.waiting or self._wall_ns is None:
            return None
        return self.lockstep_wait_s - (time.monotonic_ns() - self._wall_ns) / 1e9


class EcuRunner:
    """ECU application ``ecu`` behind ``io``, control period ``period_ns``.

    ``io`` may be None and attached later (a node opens its bus after it is built).
    ``let``: the run's LET table (give-up instants of the ECU's inputs, releases for
    the cycle sync; default: the ECU's period, the default D_apply, time-triggered).
    ``lockstep``: ECU time from the frames' cycles only, a waiting cycle given up after
    ``lockstep_wait_s`` of wall time. ``replay``: the frames come from a log (their log
    times as arrivals) and ``drops`` are the ``(cycle, message)`` frames the ECU did not
    get in time in the run (None: judged from the log times). ``compute_ns``: a list
    that gets every step's compute time (ns; None keeps only the last).
    """

    io: FrameIO

    def __init__(self, ecu: Ecu, io: FrameIO | None, period_ns: int, *, lockstep: bool,
                 lockstep_wait_s: float = 0.1, let: LetTable | None = None,
                 compute_ns: list[int] | None = None, replay: bool = False,
                 drops: Collection[tuple[int, str]] | None = None) -> None:
        self.ecu = ecu
        if io is not None:
            self.io = io
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.replay = replay
        self.drops = None if drops is None else frozenset(drops)
        self.let = let or let_table(period_ns, round(DEFAULT_APPLY_DELAY_S * 1e9))
        node = ecu.dbc_node
        self.give_up_ns = {m: g for m in ecu.rx_messages
                           if (g := self.let.give_up_ns(node, m)) is not None}
        self.sync = CycleSync(period_ns, self.let.release, realtime=not lockstep)
        self.misses = MissRecord()
        self.waits = WaitRelease(ecu, lockstep_wait_s)
        self.trigger = getattr(ecu, "trigger", "")
        self.status_cycles = lockstep_status_cycles(period_ns)
        self.status = StatusSchedule()
        self.compute_ns = compute_ns
        self.state = NodeState.INIT
        self.last_compute_ns = 0
        self.deadline_misses = 0
        self._last_trigger_ns: int | None = None
        self._status_due = False
        self._clock_ns = 0  # replay: the log time of the frame being fed

    # -- time --------------------------------------------------------------------------
    def wall_ns(self) -> int:
        """The arrivals' clock now: epoch ns (the kernel stamps received frames with it);
        in replay the log time of the current frame."""
        return self._clock_ns if self.replay else time.time_ns()

    def now_ns(self) -> int:
        """ECU time (ns): lockstep the latest cycle's instant; realtime and replay the
        wall clock since the instant of cycle 0 (-1 before the first frame of a cycle:
        nothing before the road belongs to a cycle)."""
        if self.lockstep:
            return max(self.sync.latest, 0) * self.period_ns
        t0 = self.sync.t0_ns
        return -1 if t0 is None else self.wall_ns() - t0

    def begin_cycle(self, k: int, arrival_ns: int) -> None:
        """A trigger frame of cycle ``k``: realtime, a gap over 1.5 periods is a miss."""
        if self.lockstep:
            self.status.postpone()
            if k % self.status_cycles == 0:
                self._status_due = True
        elif self._last_trigger_ns is not None and (
                arrival_ns - self._last_trigger_ns > DEADLINE_GAP_PERIODS * self.period_ns):
            self.deadline_misses += 1
        self._last_trigger_ns = arrival_ns

    # -- status ------------------------------------------------------------------------
    def send_status(self) -> None:
        # before the first cycle no input is expected yet: READY reports no faults
        faults = 0 if self.state == NodeState.READY else self.ecu.faults(self.now_ns())
        self.io.send_status(self.ecu.dbc_node, self.state, self.last_compute_ns,
                            self.deadline_misses, faults, self.ecu.status_extra())

    # -- one event ---------------------------------------------------------------------
    def _step(self, rx: list[Decoded], now_ns: int) -> None:
        t0 = time.perf_counter_ns()
        tx = self.ecu.step(rx, now_ns)
        if self.ecu.misses:
            for k, m in self.ecu.take_misses():
                self.misses.missing(k, m)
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
        if self.lockstep:
            self.waits.note()

    def give_up_due(self, now_ns: int) -> None:
        """Step the ECU at the give-up instant of the cycle it waits for, when that is at
        or before ``now_ns`` (ECU time)."""
        deadline = self.ecu.deadline_ns()
        if deadline is not None and deadline <= now_ns:
            self._step([], deadline)

    def on_frame(self, d: Decoded, stamp_s: float | None = None) -> None:
        """One received frame (``stamp_s``: its receive time, epoch s; None: now): drop
        it if it is late, else step the ECU at its cycle's instant; send the answers."""
        arrival = self.wall_ns() if stamp_s is None or self.replay else round(stamp_s * 1e9)
        g = self.give_up_ns.get(d.name)
        index = d.signals.get("CycleIndex") if d.ok and g is not None else None
        if index is None:
            self._step([d], self.now_ns())
            return
        count = d.signals.get("CycleCount")
        k = self.sync.cycle(d.name, int(index), None if count is None else int(count), arrival)
        t_k = k * self.period_ns
        if self.drops is not None:  # replay with the run's record
            if (k, d.name) in self.drops:
                self.misses.late(k, d.name, 0)
                return
        elif g is not None and not self.lockstep:
            assert self.sync.t0_ns is not None
            lateness = arrival - self.sync.t0_ns - (t_k + g)
            if not self.replay:  # the give-up instants before this frame came
                self.give_up_due(arrival - self.sync.t0_ns)
            if lateness >= 0:
                self.misses.late(k, d.name, lateness)
                return
        if d.name == self.trigger:
            self.begin_cycle(k, arrival)
        self._step([d], t_k)

    def feed(self, d: Decoded, log_ns: int) -> None:
        """Replay: one logged frame received at log time ``log_ns``."""
        self._clock_ns = log_ns
        self.on_frame(d)

    def finish(self) -> None:
        """The run is over: give a cycle still waiting up (replay's end of the log)."""
        deadline = self.ecu.deadline_ns()
        if deadline is not None:
            self._step([], deadline)

    def poll(self) -> None:
        """After a receive timeout: the give-up instant of a waiting cycle (realtime: by
        the wall clock; lockstep: after the wall-time wait)."""
        if self.lockstep:
            left = self.waits.left_s()
            if left is not None and left <= 0:
                self.finish()
        elif self.sync.t0_ns is not None:
            self.give_up_due(self.now_ns())

    def timeout_s(self) -> float:
        """Longest blocking receive before :meth:`poll` or the status must run."""
        status = self.status.timeout_s()
        if self.lockstep:
            left = self.waits.left_s()
        else:
            deadline = self.ecu.deadline_ns()
            left = (None if deadline is None or self.sync.t0_ns is None
                    else (deadline - self.now_ns()) / 1e9)
        return max(0.0, min(POLL_S, status, POLL_S if left is None else left))

    def run(self, stop: Callable[[], bool]) -> int:
        """Serve frames until ``stop()``; the exit code (0)."""
        self.state = NodeState.READY
        self.send_status()
        self.status.due()
        while not stop():
            r = self.io.recv(self.timeout_s())
            if r is not None:
                self.on_frame(r[0], r[1].timestamp)
            else:
                self.poll()
            if self.status.due():
                self.send_status()
        return 0

    def let_stats(self) -> dict[str, Any]:
        """The LET record of the run (``stats.json`` key ``let``)."""
        return {"node": self.ecu.dbc_node, "period_ns": self.period_ns,
                "apply_delay_ns": self.let.apply_delay_ns, "schedule": self.let.schedule,
                "give_up_ms": {m: g / 1e6 for m, g in sorted(self.give_up_ns.items())},
                "t0_ns": self.sync.t0_ns, **self.misses.as_dict()}
