"""The thin runner every node process is built on: bus, codec, status, stop.

:class:`NodeIO` owns the bus side of one process: it opens the bus with receive
filters for the node's RX messages (kernel-side on socketcan, in Python on
udp_multicast) and decodes every frame with the project codec, never raising into
the loop (malformed frames are counted and logged, a few at a time; message health is
the ECU application's, :mod:`firmware_py.ecu`); it encodes with
one :class:`~firmware_py.comm.codec.Encoder` per DBC node it hosts (their TX
allowlists) and sends, stamping ``Message.timestamp`` with the wall clock (what
udp_multicast carries to the logger as the send time).

:class:`NodeBase` adds the process life cycle: SIGTERM/SIGINT set a stop flag (the
loops poll it at least every ``POLL_S``), ``OUT/<name>.ready`` once the bus is open,
``Status_<NODE>`` every 500 ms, and ``OUT/<name>.stats.json`` (CPU time, counts) at exit.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from types import FrameType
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
from firmware_py.comm.keys import load_keys
from firmware_py.comm.secoc import Freshness, KeyRing
from hil.analysis.stats import p50_p99_max
from hil.can.topology import open_process_bus
from hil.runtime.affinity import parse_affinity
from hil.runtime.config import DBC_NODES, RunConfig
from hil.runtime.realtime import RealtimeReport, apply_realtime, freeze_gc

log = logging.getLogger("fourwics.node")

# Status_<NODE> cycle: the DBC's GenMsgCycleTime (500 ms)
STATUS_PERIOD_NS = get_database().spec("Status_CENTER").cycle_time_ns
# in lockstep: a status frame every this many control cycles (500 ms of 20 ms cycles)
LOCKSTEP_STATUS_CYCLES = STATUS_PERIOD_NS // get_database().spec("BodyPreview").cycle_time_ns
POLL_S = 0.05  # longest blocking receive, so a stop request is seen within 50 ms
_LOG_FIRST = 5  # log this many bad frames of each kind, then every _LOG_EVERY-th
_LOG_EVERY = 100


def status_message(dbc_node: str) -> str:
    """The status message a DBC node sends (``Status_CENTER``, ``Status_WHEEL_FR``...)."""
    return f"Status_{dbc_node}"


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


class NodeIO:
    """Bus and codec of one node process (message health is the ECU's job).

    ``rx_messages``: the DBC messages the node listens to (bus filter; others are counted
    as foreign and dropped). ``keys``: the SecOC keys of the node's DBC nodes (MACs
    filled and checked; the encoders and the decoder share one freshness manager);
    None: no MAC (the logger).
    """

    def __init__(self, node: str, bus: can.BusABC, rx_messages: Iterable[str],
                 keys: KeyRing | None = None) -> None:
        if node not in DBC_NODES:
            raise ValueError(f"unknown node {node!r}; nodes: {', '.join(DBC_NODES)}")
        self.node = node
        self.bus = bus
        fresh = Freshness()
        self.decoder = Decoder(keys=keys, nodes=DBC_NODES[node], freshness=fresh)
        self.monitored = frozenset(rx_messages)
        self._owner: dict[str, Encoder] = {}
        self.last_sent: tuple[int, bytes] | None = None  # the last frame sent (id, data)
        db = get_database()
        for dbc_node in DBC_NODES[node]:
            enc = Encoder(dbc_node, keys=keys, freshness=fresh)
            for name in db.tx_allowlist(dbc_node):
                self._owner[name] = enc
        self._own_ids = frozenset(db.spec(n).frame_id for n in self._owner)
        self._rx_ids = frozenset(db.spec(n).frame_id for n in self.monitored)
        self.rx = RxCounts()
        self.tx = TxCounts()
        self._bad_logged: dict[str, int] = {}

    @classmethod
    def open(cls, node: str, spec: str, rx_messages: Iterable[str], *,
             filtered: bool = True, topology: str = "single",
             keys: KeyRing | None = None) -> NodeIO:
        """Open bus ``spec`` filtered to ``rx_messages`` (``filtered=False``: everything);
        ``topology`` split: the node's buses of :mod:`hil.can.topology`."""
        names = sorted(set(rx_messages))
        filters = get_database().filters_for(names) if filtered and names else None
        bus = open_process_bus(spec, node, topology, filters)
        return cls(node, bus, names, keys)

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
        if msg.arbitration_id in self._own_ids and msg.arbitration_id not in self._rx_ids:
            self.rx.own += 1  # e.g. the passive plant, which filters nothing
            return None
        try:
            d = self.decoder.decode(msg.arbitration_id, msg.data)
        except Exception as exc:  # the codec never raises; belt and braces for the loop
            self.rx.bad_dlc += 1
            self._note_bad("undecodable", msg, str(exc))
            return None
        if d.status is DecodeStatus.UNKNOWN_ID or d.name not in self.monitored:
            self.rx.foreign += 1
            self._note_bad("foreign", msg)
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
        fd = len(data) > 8  # CAN FD frames, with bit rate switch
        try:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                      timestamp=time.time(), is_fd=fd, bitrate_switch=fd))
        except (can.CanError, OSError) as exc:
            self.tx.bus_errors += 1
            if self.tx.bus_errors <= _LOG_FIRST:
                log.warning("%s: send %s failed: %s", self.node, message, exc)
            return None
        self.tx.frames += 1
        return counter

    def send_status(self, dbc_node: str, state: NodeState, compute_us: float,
                    deadline_misses: int, faults: int) -> None:
        """One ``Status_<dbc_node>`` frame (values clamped to their fields)."""
        self.send(status_message(dbc_node), {
            "State": int(state),
            "ComputeTimeUs": min(max(round(compute_us), 0), 65535),
            "DeadlineMisses": min(max(int(deadline_misses), 0), 65535),
            "Faults": int(faults) & 0xFF,
        })

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        except Exception as exc:  # closing must not mask the node's own result
            log.warning("%s: bus shutdown: %s", self.node, exc)


class StopFlag:
    """Set by SIGTERM/SIGINT; the node loops poll it."""

    def __init__(self) -> None:
        self.requested = False
        self.signal: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True
        self.signal = signum


class NodeBase:
    """Process life cycle shared by all nodes; subclasses implement :meth:`loop`.

    ``self.io`` is opened by :meth:`run` from :meth:`rx_messages`; ``self.now_ns()`` is
    the node time (wall since start in realtime; subclasses define lockstep time).
    """

    name = ""
    filtered = True
    # SCHED_FIFO priority relative to RunConfig.realtime_priority (None: never FIFO)
    priority_offset: int | None = 0

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.out_dir = Path(out_dir if out_dir is not None else cfg.out_dir)
        self.lockstep = cfg.clock == "lockstep"
        self.stop = StopFlag()
        self.t0_ns = time.monotonic_ns()
        self.state = NodeState.INIT
        self.compute_ns: list[int] = []  # per cycle, perf_counter_ns around update
        self.deadline_misses = 0
        self.extra_stats: dict[str, Any] = {}
        self.realtime: RealtimeReport | None = None
        self._next_status_ns = 0  # wall (monotonic) time of the next status frame
        self._loop_start: tuple[Any, int] = (None, 0)  # os.times() and monotonic ns
        self.io: NodeIO

    # -- hooks -------------------------------------------------------------------------
    def rx_messages(self) -> Iterable[str]:
        return get_database().rx_messages(DBC_NODES[self.name][0])

    def now_ns(self) -> int:
        return time.monotonic_ns() - self.t0_ns

    def loop(self) -> int:
        raise NotImplementedError

    def status_faults(self, dbc_node: str) -> int:
        return 0

    # -- helpers -----------------------------------------------------------------------
    def send_status(self) -> None:
        last = self.compute_ns[-1] / 1e3 if self.compute_ns else 0.0
        # before the first cycle no input is expected yet: READY reports no faults
        ready = self.state == NodeState.READY
        for dbc_node in DBC_NODES[self.name]:
            self.io.send_status(dbc_node, self.state, last, self.deadline_misses,
                                0 if ready else self.status_faults(dbc_node))

    def status_wall_due(self) -> bool:
        """Status every 500 ms of wall time (realtime, and lockstep while idle)."""
        now = time.monotonic_ns()
        if now < self._next_status_ns:
            return False
        # absolute schedule; the first frame, or one after a stall of more than a
        # period, restarts it from now (a full period on: no short gap, no burst)
        nxt = self._next_status_ns + STATUS_PERIOD_NS
        self._next_status_ns = nxt if nxt > now else now + STATUS_PERIOD_NS
        return True

    def status_wall_timeout_s(self) -> float:
        return max((self._next_status_ns - time.monotonic_ns()) / 1e9, 0.0)

    def postpone_wall_status(self) -> None:
        """Lockstep: cycles drive status; push the idle-time wall status back."""
        self._next_status_ns = time.monotonic_ns() + STATUS_PERIOD_NS

    def write_json(self, name: str, data: dict[str, Any]) -> Path:
        path = self.out_dir / name
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, path)
        return path

    def stats(self) -> dict[str, Any]:
        t = os.times()
        wall = (time.monotonic_ns() - self.t0_ns) / 1e9
        cpu = t.user + t.system
        t_loop, wall_loop0 = self._loop_start
        loop_wall = (time.monotonic_ns() - wall_loop0) / 1e9 if wall_loop0 else 0.0
        loop_cpu = cpu - (t_loop.user + t_loop.system) if t_loop is not None else 0.0
        return {
            "node": self.name,
            "pid": os.getpid(),
            "clock": self.cfg.clock,
            "wall_s": wall,
            "cpu_user_s": t.user,
            "cpu_system_s": t.system,
            "cpu_percent": 100.0 * cpu / wall if wall > 0 else 0.0,
            # over the main loop only (start-up imports and set-up excluded)
            "loop_wall_s": loop_wall,
            "loop_cpu_s": loop_cpu,
            "loop_cpu_percent": 100.0 * loop_cpu / loop_wall if loop_wall > 0 else 0.0,
            "cycles": len(self.compute_ns),
            "compute_us": p50_p99_max(self.compute_ns, 1e-3),
            "deadline_misses": self.deadline_misses,
            "realtime": self.realtime.as_dict() if self.realtime else None,
            "rx": asdict(self.io.rx) if hasattr(self, "io") else {},
            "tx": asdict(self.io.tx) if hasattr(self, "io") else {},
            **self.extra_stats,
        }

    def open(self, spec: str | None = None) -> None:
        # the node's SecOC keys (a missing or wrong key refuses the start, one line)
        keys = load_keys(self.cfg.keys_path, DBC_NODES[self.name])
        self.io = NodeIO.open(self.name, spec or self.cfg.bus, self.rx_messages(),
                              filtered=self.filtered, topology=self.cfg.topology, keys=keys)

    def run(self) -> int:
        """Open the bus, signal readiness, run :meth:`loop`, clean up; the exit code."""
        self.stop.install()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.open()
        if not self.lockstep:
            prio = self.cfg.realtime_priority
            if prio > 0 and self.priority_offset is not None:
                prio = max(prio + self.priority_offset, 1)
            else:
                prio = 0
            cpus = parse_affinity(self.cfg.cpu_affinity).get(self.name)
            self.realtime = apply_realtime(prio, cpus)
            freeze_gc(self.realtime)
        code = 1
        try:
            (self.out_dir / f"{self.name}.ready").write_text(f"{os.getpid()}\n")
            self._loop_start = (os.times(), time.monotonic_ns())
            code = self.loop()
        finally:
            try:
                self.write_json(f"{self.name}.stats.json", self.stats())
            except OSError as exc:
                log.warning("%s: cannot write stats: %s", self.name, exc)
            self.io.shutdown()
        return code


class EventNode(NodeBase):
    """A controller node triggered by frames: :meth:`on_frame` per received frame.

    Lockstep time is ``cycle * period_ns`` where ``cycle`` counts trigger frames
    (:meth:`begin_cycle`); realtime time is the wall clock since start. Realtime
    deadline misses: trigger gaps over 1.5 periods.
    """

    def __init__(self, cfg: RunConfig, period_ns: int, out_dir: Path | None = None) -> None:
        super().__init__(cfg, out_dir)
        self.period_ns = period_ns
        self.cycle = -1
        self._last_trigger_ns: int | None = None

    def now_ns(self) -> int:
        if self.lockstep:
            return max(self.cycle, 0) * self.period_ns
        return time.monotonic_ns() - self.t0_ns

    def on_frame(self, d: Decoded, msg: can.Message) -> None:
        raise NotImplementedError

    def poll(self) -> None:
        """Called after every receive (or receive timeout)."""

    def poll_timeout_s(self) -> float:
        """Longest blocking receive before :meth:`poll` must run again."""
        return POLL_S

    def begin_cycle(self) -> int:
        """Count a trigger; returns the new cycle index."""
        self.cycle += 1
        wall = time.monotonic_ns()
        if self.lockstep:
            self.postpone_wall_status()
            if self.cycle % LOCKSTEP_STATUS_CYCLES == 0:
                self._status_pending = True
        elif self._last_trigger_ns is not None and (
                wall - self._last_trigger_ns > 1.5 * self.period_ns):
            self.deadline_misses += 1
        self._last_trigger_ns = wall
        return self.cycle

    def end_cycle(self) -> None:
        """After a cycle's frames went out: the lockstep status frame, if due."""
        if getattr(self, "_status_pending", False):
            self._status_pending = False
            self.send_status()

    def loop(self) -> int:
        self.state = NodeState.READY
        self.send_status()
        self.status_wall_due()
        while not self.stop.requested:
            r = self.io.recv(min(self.poll_timeout_s(), self.status_wall_timeout_s()))
            if r is not None:
                self.on_frame(*r)
            self.poll()
            if self.status_wall_due():
                self.send_status()
        return 0
