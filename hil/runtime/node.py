"""The process life cycle every node is built on: bus, status, stop, statistics.

:class:`NodeIO` is the :class:`~hil.runtime.ecu_runner.FrameIO` of a node-table process,
opened with receive filters for its RX messages (kernel-side on socketcan, in Python on
udp_multicast) on the run's topology. :class:`NodeBase` adds the process life cycle:
SIGTERM/SIGINT set a stop flag (the loops poll it at least every
:data:`~hil.runtime.ecu_runner.POLL_S`), ``OUT/<name>.ready`` once the bus is open,
``Status_<NODE>`` every 500 ms (:class:`~hil.runtime.ecu_runner.StatusSchedule`), and
``OUT/<name>.stats.json`` (CPU time, counts) at exit.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from collections.abc import Iterable
from pathlib import Path
from types import FrameType
from typing import Any

import can

from firmware_py.comm.codec import NodeState, get_database
from firmware_py.comm.keys import node_pairs
from firmware_py.comm.secoc import KeyRing
from hil.analysis.stats import p50_p99_max
from hil.can.topology import open_process_bus
from hil.runtime.affinity import parse_affinity
from hil.runtime.config import DBC_NODES, RunConfig
from hil.runtime.ecu_runner import FrameIO, StatusSchedule
from hil.runtime.realtime import RealtimeReport, apply_realtime, freeze_gc

log = logging.getLogger("fourwics.node")


class NodeIO(FrameIO):
    """The :class:`~hil.runtime.ecu_runner.FrameIO` of node process ``node`` (a node-table
    name): its DBC nodes' encoders, ``rx_messages`` monitored, ``keys`` its SecOC keys."""

    def __init__(self, node: str, bus: can.BusABC, rx_messages: Iterable[str],
                 keys: KeyRing | None = None, state_path: str | Path | None = None) -> None:
        if node not in DBC_NODES:
            raise ValueError(f"unknown node {node!r}; nodes: {', '.join(DBC_NODES)}")
        super().__init__(node, bus, DBC_NODES[node], rx_messages, keys, state_path)

    @classmethod
    def open(cls, node: str, spec: str, rx_messages: Iterable[str], *,
             filtered: bool = True, topology: str = "single",
             keys: KeyRing | None = None, state_path: str | Path | None = None) -> NodeIO:
        """Open bus ``spec`` filtered to ``rx_messages`` (``filtered=False``: everything);
        ``topology`` split: the node's buses of :mod:`hil.can.topology`."""
        names = sorted(set(rx_messages))
        filters = get_database().filters_for(names) if filtered and names else None
        bus = open_process_bus(spec, node, topology, filters)
        return cls(node, bus, names, keys, state_path)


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
        self.status_schedule = StatusSchedule()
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

    def status_extra(self, dbc_node: str) -> dict[str, int]:
        """Signals of ``Status_<dbc_node>`` beyond the common ones (none here)."""
        return {}

    # -- helpers -----------------------------------------------------------------------
    def send_status(self) -> None:
        last = self.compute_ns[-1] if self.compute_ns else 0
        # before the first cycle no input is expected yet: READY reports no faults
        ready = self.state == NodeState.READY
        for dbc_node in DBC_NODES[self.name]:
            self.io.send_status(dbc_node, self.state, last, self.deadline_misses,
                                0 if ready else self.status_faults(dbc_node),
                                self.status_extra(dbc_node))

    def status_wall_due(self) -> bool:
        """Status every 500 ms of wall time (realtime, and lockstep while idle)."""
        return self.status_schedule.due()

    def status_wall_timeout_s(self) -> float:
        return self.status_schedule.timeout_s()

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
            **(self.io.counts() if hasattr(self, "io") else {"rx": {}, "tx": {}}),
            **self.extra_stats,
        }

    def open(self, spec: str | None = None) -> None:
        # the node's SecOC keys (a missing or wrong key refuses the start, one line)
        nodes = DBC_NODES[self.name]
        # a node that holds no pair (the logger) decodes without keys
        keys = self.cfg.key_ring(nodes) if node_pairs(nodes) else None
        self.io = NodeIO.open(self.name, spec or self.cfg.bus, self.rx_messages(),
                              filtered=self.filtered, topology=self.cfg.topology, keys=keys,
                              state_path=self.cfg.state_path(self.name))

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
