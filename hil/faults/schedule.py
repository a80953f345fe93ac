"""Process faults of a run (kill/restart, spoof, babble, CPU hog) as a run schedule.

:class:`FaultSchedule` implements :class:`hil.orchestrator.RunSchedule`: the
orchestrator calls :meth:`tick` with the run time and a
:class:`~hil.orchestrator.RunControl`, which kills, restarts and spawns processes.
``kill:node=X,start=T,dur=D`` kills X at T and restarts it at T + D (no ``dur``: it
stays dead); rogue processes run from ``start`` for ``dur``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from firmware_py.comm.codec import name_of
from hil.faults.injector import fault_env
from hil.faults.spec import FaultSpec
from hil.orchestrator import RunControl
from hil.runtime.config import NODE_NAMES


def rogue_argv(spec: FaultSpec, bus: str) -> list[str]:
    """Command line of the rogue process of a spoof or babble spec."""
    base = [sys.executable, "-m", "hil.faults.rogue", spec.kind, "--bus", bus]
    if spec.kind == "spoof":
        return [*base, "--ids", "+".join(name_of(i) for i in spec.ids),
                "--hz", f"{spec.rate_hz if spec.rate_hz != 100.0 else 50.0:g}",
                "--force", f"{spec.force_N:g}"]
    if spec.kind == "babble":
        return [*base, "--id", hex(spec.frame_id),
                "--hz", f"{spec.rate_hz if spec.rate_hz != 100.0 else 2000.0:g}"]
    return [sys.executable, "-m", "hil.faults.rogue", "cpuhog"]


class FaultSchedule:
    """Start and end the process faults of ``specs`` at their run times."""

    def __init__(self, specs: Sequence[FaultSpec], bus: str) -> None:
        self.specs = [s for s in specs if not s.is_frame_fault]
        self.bus = bus
        self._started: set[int] = set()
        self._ended: set[int] = set()
        self.events: list[dict[str, Any]] = []

    def _names(self, i: int, s: FaultSpec) -> list[str]:
        if s.kind == "cpuhog":
            return [f"cpuhog{i}.{k}" for k in range(s.procs)]
        return [f"{s.kind}{i}"]

    def _start(self, i: int, s: FaultSpec, control: RunControl) -> None:
        if s.kind == "kill":
            control.kill(s.node)
            return
        for name in self._names(i, s):
            control.spawn(name, rogue_argv(s, self.bus))

    def _end(self, i: int, s: FaultSpec, control: RunControl) -> None:
        if s.kind == "kill":
            control.restart(s.node)
            return
        for name in self._names(i, s):
            control.stop(name)

    def tick(self, run_s: float, control: RunControl) -> None:
        for i, s in enumerate(self.specs):
            if i not in self._started and run_s >= s.start_s:
                self._started.add(i)
                self._start(i, s, control)
            if i in self._started and i not in self._ended and run_s >= s.end_s:
                self._ended.add(i)
                self._end(i, s, control)

    def finish(self, control: RunControl) -> None:
        for i, s in enumerate(self.specs):
            if i in self._started and i not in self._ended and s.kind != "kill":
                self._ended.add(i)
                self._end(i, s, control)
        self.events = list(control.events)


def node_env_for(specs: Sequence[FaultSpec], clock: str,
                 stats_dir: str) -> tuple[tuple[str, tuple[tuple[str, str], ...]], ...]:
    """``OrchestratorOptions.node_env``: each node's share of the frame faults."""
    from pathlib import Path

    out = []
    for node in NODE_NAMES:
        env = fault_env(specs, node, clock, Path(stats_dir))
        out.append((node, tuple(sorted(env.items()))))
    return tuple(out)
