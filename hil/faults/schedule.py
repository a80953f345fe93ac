"""Process faults of a run (kill/restart, spoof, babble, CPU hog) as a run schedule.

:class:`FaultSchedule` implements :class:`hil.harness.orchestrator.RunSchedule`: the
orchestrator calls :meth:`tick` with the run time and a
:class:`~hil.harness.orchestrator.RunControl`, which kills, restarts and spawns processes.
``kill:node=X,start=T,dur=D`` kills X at T and restarts it at T + D (no ``dur``: it
stays dead); rogue processes run from ``start`` for ``dur``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from firmware_py.comm.codec import name_of
from hil.faults.injector import set_road_start
from hil.faults.spec import FaultSpec
from hil.harness.orchestrator import RunControl

ROGUE_LEAD_S = 6.0  # rogues start this early (Python start-up: seconds on loaded cores) and
# wait for their time


# a rogue is a process of its own: python-can would load asammdf (the `logs` extra, ~2 s
# of start-up) on `import can`; a rogue never reads MF4 (as hil.cli does for its nodes)
ROGUE_MAIN = ("import sys; sys.modules.setdefault('asammdf', None); "
              "from hil.faults.rogue import main; sys.exit(main())")


def rogue_argv(spec: FaultSpec, bus: str, begin_at: float | None = None) -> list[str]:
    """Command line of the rogue process of a spoof, babble or cpuhog spec; ``begin_at``:
    wall time (``time.time()``) at which it starts acting."""
    base = [sys.executable, "-c", ROGUE_MAIN, spec.kind, "--bus", bus]
    if begin_at is not None:
        base += ["--begin-at", f"{begin_at:.3f}"]
        if spec.dur_s is not None:
            base += ["--duration", f"{spec.dur_s:g}"]
    if spec.kind == "spoof":
        return [*base, "--ids", "+".join(name_of(i) for i in spec.ids),
                "--hz", f"{spec.rate_hz if spec.rate_hz != 100.0 else 50.0:g}",
                "--force", f"{spec.force_N:g}"]
    if spec.kind == "babble":
        return [*base, "--id", hex(spec.frame_id),
                "--hz", f"{spec.rate_hz if spec.rate_hz != 100.0 else 2000.0:g}"]
    return base


class FaultSchedule:
    """Start and end the process faults of ``specs`` at their run times; ``node_bus``: the
    fault bus spec of each node with frame faults (a restarted node keeps the run's time
    axis)."""

    def __init__(self, specs: Sequence[FaultSpec], bus: str,
                 node_bus: dict[str, str] | None = None,
                 lead_s: float = ROGUE_LEAD_S) -> None:
        self.specs = [s for s in specs if not s.is_frame_fault]
        self.bus = bus
        self.node_bus = dict(node_bus or {})
        self.lead_s = lead_s  # rogues spawn this long before their start (s)
        self._started: set[int] = set()
        self._spawned: set[int] = set()
        self.road_start_ns: int | None = None  # CLOCK_MONOTONIC estimate
        self._ended: set[int] = set()
        self.events: list[dict[str, Any]] = []

    def _names(self, i: int, s: FaultSpec) -> list[str]:
        if s.kind == "cpuhog":
            return [f"cpuhog{i}.{k}" for k in range(s.procs)]
        return [f"{s.kind}{i}"]

    def _start(self, i: int, s: FaultSpec, control: RunControl) -> None:
        if s.kind == "kill":
            control.kill(s.node)

    def _spawn(self, i: int, s: FaultSpec, run_s: float, control: RunControl) -> None:
        begin_at = time.time() + max(s.start_s - run_s, 0.0)
        for name in self._names(i, s):
            control.spawn(name, rogue_argv(s, self.bus, begin_at))

    def _end(self, i: int, s: FaultSpec, control: RunControl) -> None:
        if s.kind == "kill":
            if self.road_start_ns and s.node in self.node_bus:
                set_road_start(self.node_bus[s.node], self.road_start_ns)
            control.restart(s.node)
            return
        for name in self._names(i, s):
            control.stop(name)

    def tick(self, run_s: float, control: RunControl) -> None:
        if self.road_start_ns is None:
            self.road_start_ns = time.monotonic_ns() - int(run_s * 1e9)
        for i, s in enumerate(self.specs):
            if s.kind != "kill" and i not in self._spawned and run_s >= s.start_s - self.lead_s:
                self._spawned.add(i)
                self._spawn(i, s, run_s, control)
            if i not in self._started and run_s >= s.start_s:
                self._started.add(i)
                self._start(i, s, control)
            grace = 0.0 if s.kind == "kill" else 0.5  # rogues stop themselves at the end
            if i in self._started and i not in self._ended and run_s >= s.end_s + grace:
                self._ended.add(i)
                self._end(i, s, control)

    def finish(self, control: RunControl) -> None:
        for i, s in enumerate(self.specs):
            if i in self._spawned and i not in self._ended and s.kind != "kill":
                self._ended.add(i)
                self._end(i, s, control)
        self.events = list(control.events)
