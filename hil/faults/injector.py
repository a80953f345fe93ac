""":class:`FaultInjectorBus`: a python-can bus that sits between a node and its real bus.

Frames the node sends and receives go through a :class:`~hil.faults.engine.FaultEngine`;
frames it holds (delay) are released by a small timer thread (sends) or by ``recv``
(receives); invented frames (``unknown``) are sent by the timer thread. Receive filters
stay on the wrapped bus (kernel-side on socketcan).

Hook: :func:`hil.can.bus.open_bus` calls :func:`wrap_from_env`, which wraps the bus when the
environment names faults for this process: ``FOURWICS_FAULTS`` (JSON list of
:class:`~hil.faults.spec.FaultSpec` dicts, as written by :func:`fault_env`),
``FOURWICS_NODE`` (this process's node name), ``FOURWICS_FAULT_CLOCK``
(``realtime``/``lockstep``), ``FOURWICS_FAULT_STATS`` (a directory: the wrapper
writes ``faults_<node>.<pid>.json`` with its counts there at shutdown) and, for a node
restarted mid-run, ``FOURWICS_FAULT_T0_NS`` (the road start on CLOCK_MONOTONIC, so that
its faults keep the run's time axis).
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

from hil.faults.engine import FaultEngine
from hil.faults.spec import FaultSpec

log = logging.getLogger("fourwics.faults")

FAULTS_ENV = "FOURWICS_FAULTS"
NODE_ENV = "FOURWICS_NODE"
CLOCK_ENV = "FOURWICS_FAULT_CLOCK"
STATS_ENV = "FOURWICS_FAULT_STATS"
STATS_EVERY_S = 0.5  # the counts file is refreshed this often (s)
T0_ENV = "FOURWICS_FAULT_T0_NS"  # a restarted node: the road start (CLOCK_MONOTONIC ns)


class FaultInjectorBus(can.BusABC):
    """Wrap ``bus``; ``engine`` decides what happens to each frame. ``clock_ns``: monotonic."""

    def __init__(self, bus: can.BusABC, engine: FaultEngine, *,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 stats_path: Path | None = None, **kwargs: Any) -> None:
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


def fault_env(specs: Sequence[FaultSpec], node: str, clock: str, stats_dir: Path) -> dict[str, str]:
    """Environment for node process ``node`` so that its bus carries its share of ``specs``."""
    mine = [s.to_dict() for s in specs if s.is_frame_fault and s.node == node]
    env = {NODE_ENV: node}
    if mine:
        env.update({FAULTS_ENV: json.dumps(mine), CLOCK_ENV: clock, STATS_ENV: str(stats_dir)})
    return env


def wrap_from_env(bus: can.BusABC, environ: dict[str, str] | None = None) -> can.BusABC:
    """``bus`` wrapped in a :class:`FaultInjectorBus` when the environment asks for it."""
    env = os.environ if environ is None else environ
    text = env.get(FAULTS_ENV)
    if not text:
        return bus
    try:
        specs = [FaultSpec.from_dict(d) for d in json.loads(text)]
    except (ValueError, TypeError) as exc:
        raise ValueError(f"bad {FAULTS_ENV}: {exc}") from exc
    node = env.get(NODE_ENV, "node")
    stats_dir = env.get(STATS_ENV)
    engine = FaultEngine(specs, lockstep=env.get(CLOCK_ENV) == "lockstep")
    if env.get(T0_ENV) and not engine.clock.lockstep:
        engine.clock.t0_ns = int(env[T0_ENV])  # keep the run's time axis across a restart
    # one file per process: a restarted node must not overwrite its predecessor's counts
    path = Path(stats_dir) / f"faults_{node}.{os.getpid()}.json" if stats_dir else None
    log.warning("%s: fault injector on: %s", node, "; ".join(s.text or s.kind for s in specs))
    return FaultInjectorBus(bus, engine, stats_path=path)
