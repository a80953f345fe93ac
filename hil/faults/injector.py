""":class:`FaultInjectorBus`: a python-can bus that sits between a node and its real bus.

Frames the node sends and receives go through a :class:`~hil.faults.engine.FaultEngine`;
frames it holds (delay) are released by a small timer thread (sends) or by ``recv``
(receives); invented frames (``unknown``) are sent by the timer thread. Receive filters
stay on the wrapped bus (kernel-side on socketcan).

A python-can interface, ``fourwics_faults`` (``can.interface`` entry point, like
``fourwics_udp``), chosen by the bus spec ``fourwics_faults:PLAN`` where ``PLAN`` is a
fault plan file (:class:`FaultPlan`, JSON): the node's real bus (the run's bus spec and
topology, opened with the node's receive filters), its share of the frame faults, the
clock (``realtime``/``lockstep``), where the wrapper writes its counts
(``faults_<node>.<pid>.json``, refreshed while it runs) and, for a node restarted
mid-run, the road start on CLOCK_MONOTONIC (its faults keep the run's time axis). The
orchestrator gives a node with faults that spec (:func:`write_plans`); nothing in the bus
code knows about faults.
"""

from __future__ import annotations

import heapq
import itertools
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can

from hil.can.topology import open_process_bus
from hil.faults.engine import FaultEngine
from hil.faults.spec import FaultSpec

log = logging.getLogger("fourwics.faults")

FAULT_INTERFACE = "fourwics_faults"  # python-can interface name (pyproject entry point)
STATS_EVERY_S = 0.5  # the counts file is refreshed this often (s)
PLAN_SUFFIX = ".faults.json"  # NODE.faults.json in the run's node folder


class FaultPlan:
    """What the wrapper of one node's bus needs (the JSON of a plan file)."""

    def __init__(self, node: str, bus: str, topology: str, clock: str,
                 faults: Sequence[FaultSpec], stats_dir: str | None = None,
                 t0_ns: int | None = None) -> None:
        self.node = node
        self.bus = bus
        self.topology = topology
        self.clock = clock
        self.faults = list(faults)
        self.stats_dir = stats_dir
        self.t0_ns = t0_ns

    def to_dict(self) -> dict[str, Any]:
        return {"node": self.node, "bus": self.bus, "topology": self.topology,
                "clock": self.clock, "faults": [s.to_dict() for s in self.faults],
                "stats_dir": self.stats_dir, "t0_ns": self.t0_ns}

    def write(self, path: Path) -> Path:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> FaultPlan:
        try:
            d = json.loads(Path(path).read_text())
            return cls(str(d["node"]), str(d["bus"]), str(d["topology"]), str(d["clock"]),
                       [FaultSpec.from_dict(s) for s in d["faults"]], d.get("stats_dir"),
                       d.get("t0_ns"))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise can.CanInitializationError(f"bad fault plan {path}: {exc}") from exc

    def engine(self) -> FaultEngine:
        engine = FaultEngine(self.faults, lockstep=self.clock == "lockstep")
        if self.t0_ns is not None and not engine.clock.lockstep:
            engine.clock.t0_ns = int(self.t0_ns)  # keep the run's time axis across a restart
        return engine

    def stats_path(self) -> Path | None:
        # one file per process: a restarted node must not overwrite its predecessor's counts
        if not self.stats_dir:
            return None
        return Path(self.stats_dir) / f"faults_{self.node}.{os.getpid()}.json"


def fault_bus_spec(plan_path: Path) -> str:
    """The bus spec of a node whose bus carries the faults of plan file ``plan_path``."""
    return f"{FAULT_INTERFACE}:{plan_path}"


class FaultInjectorBus(can.BusABC):
    """A fault injector around a node's bus.

    Opened by python-can from a bus spec (``channel``: a :class:`FaultPlan` file; the
    plan's bus is opened with ``can_filters``), or around ``bus`` with ``engine``
    deciding what happens to each frame (``clock_ns``: monotonic; ``stats_path``: where
    the counts go).
    """

    def __init__(self, channel: Any = None, can_filters: can.typechecking.CanFilters | None = None,
                 *, bus: can.BusABC | None = None, engine: FaultEngine | None = None,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 stats_path: Path | None = None, **kwargs: Any) -> None:
        kwargs.pop("receive_own_messages", None)  # the wrapped bus's business
        if bus is None or engine is None:
            if channel is None:
                raise can.CanInitializationError(
                    f"{FAULT_INTERFACE} needs a fault plan file as its channel")
            plan = FaultPlan.load(channel)
            engine = plan.engine()
            stats_path = plan.stats_path()
            bus = open_process_bus(plan.bus, plan.node, plan.topology,
                                   [dict(f) for f in can_filters] if can_filters else None)
            log.warning("%s: fault injector on: %s", plan.node,
                        "; ".join(s.text or s.kind for s in plan.faults))
        self._inner = bus
        self.engine = engine
        self._clock = clock_ns
        self._stats_path = stats_path
        self._lock = threading.Condition()
        self._tx: list[tuple[int, int, can.Message]] = []  # (release ns, seq, frame)
        self._rx: list[tuple[int, int, can.Message]] = []
        self._seq = itertools.count()
        self._closed = False
        self.tx_errors = 0
        super().__init__(channel=f"faults:{bus.channel_info}", **kwargs)
        self.channel_info = f"fault injector over {bus.channel_info}"
        self._thread = threading.Thread(target=self._pump, name="fault-injector", daemon=True)
        self._thread.start()

    # -- sending -------------------------------------------------------------------------
    def _send_now(self, msg: can.Message) -> None:
        try:
            self._inner.send(msg)
        except (can.CanError, OSError) as exc:
            self.tx_errors += 1
            if self.tx_errors <= 5:
                log.warning("fault injector: send failed: %s", exc)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now = self._clock()
        with self._lock:
            out = self.engine.on_frame("tx", msg, now)
            later = [(r, m) for r, m in out if r > now]
            for r, m in later:
                heapq.heappush(self._tx, (r, next(self._seq), m))
            if later:
                self._lock.notify()
        for r, m in out:
            if r <= now:
                self._inner.send(m, timeout)  # errors surface to the node as without faults

    def _pump(self) -> None:
        """Timer thread: release held sends and emit generated frames when due; save the
        counts every ``STATS_EVERY_S`` (a SIGKILLed node never reaches ``shutdown``)."""
        next_save = 0
        while True:
            with self._lock:
                if self._closed:
                    return
                now = self._clock()
                if now >= next_save:
                    next_save = now + int(STATS_EVERY_S * 1e9)
                    self._save_stats()
                due: list[can.Message] = []
                while self._tx and self._tx[0][0] <= now:
                    due.append(heapq.heappop(self._tx)[2])
                due.extend(self.engine.generated(now))
                wake = [t for t in (self._tx[0][0] if self._tx else None,
                                    self.engine.next_generated_ns(now)) if t is not None]
                if not due:
                    wait_s = min(max((min(wake) - now) / 1e9, 0.0), 0.05) if wake else 0.05
                    self._lock.wait(wait_s)
                    continue
            for m in due:
                m.timestamp = time.time()  # the send time udp_multicast carries
                self._send_now(m)

    # -- receiving -----------------------------------------------------------------------
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else self._clock() + int(timeout * 1e9)
        while True:
            now = self._clock()
            with self._lock:
                if self._rx and self._rx[0][0] <= now:
                    return heapq.heappop(self._rx)[2], True
                next_rx = self._rx[0][0] if self._rx else None
            limits = [t for t in (deadline, next_rx) if t is not None]
            wait = None if not limits else max((min(limits) - now) / 1e9, 0.0)
            if deadline is not None and now >= deadline and next_rx is None:
                wait = 0.0
            msg = self._inner.recv(wait)
            if msg is None:
                if deadline is not None and self._clock() >= deadline and not (
                        self._rx and self._rx[0][0] <= self._clock()):
                    return None, True
                continue
            now = self._clock()
            with self._lock:
                for r, m in self.engine.on_frame("rx", msg, now):
                    heapq.heappush(self._rx, (r, next(self._seq), m))

    # -- plumbing ------------------------------------------------------------------------
    def _save_stats(self) -> None:
        if self._stats_path is None:
            return
        tmp = self._stats_path.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps({"faults": self.engine.report(),
                                       "tx_errors": self.tx_errors}, indent=1))
            os.replace(tmp, self._stats_path)
        except OSError as exc:
            log.warning("fault injector: cannot write %s: %s", self._stats_path, exc)

    def fileno(self) -> int:
        return self._inner.fileno()

    def shutdown(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify()
        self._thread.join(timeout=1.0)
        self._save_stats()
        try:
            self._inner.shutdown()
        finally:
            super().shutdown()


def write_plans(specs: Sequence[FaultSpec], bus: str, topology: str, clock: str,
                folder: Path) -> dict[str, str]:
    """Write ``folder/NODE.faults.json`` for every node ``specs`` put frame faults on;
    ``{node: its bus spec}`` (the counts go to ``folder`` too)."""
    out: dict[str, str] = {}
    for node in dict.fromkeys(s.node for s in specs if s.is_frame_fault):
        mine = [s for s in specs if s.is_frame_fault and s.node == node]
        plan = FaultPlan(node, bus, topology, clock, mine, str(folder))
        out[node] = fault_bus_spec(plan.write(folder / f"{node}{PLAN_SUFFIX}"))
    return out


def set_road_start(plan_spec: str, t0_ns: int) -> None:
    """Record the road start (CLOCK_MONOTONIC ns) in the plan behind bus spec
    ``plan_spec``, before its node is restarted."""
    path = Path(plan_spec.split(":", 1)[1])
    plan = FaultPlan.load(path)
    plan.t0_ns = t0_ns
    plan.write(path)
