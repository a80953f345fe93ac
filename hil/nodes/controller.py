"""The one controller node: an ECU application from :mod:`firmware_py.ecu` behind the runner.

Per received frame: decode (:class:`~hil.runtime.node.NodeIO`) -> ``ecu.step([frame],
now)`` -> encode and send what it returns; ``Status_<NODE>`` carries the ECU's state and
faults with the runner's compute time and deadline misses. Which ECU, calibration and
priority a node has comes from the node table (:mod:`firmware_py.ecu.table`).

Time: realtime, the wall clock since start; lockstep, ``cycle * period`` where ``cycle``
counts the ECU's trigger frames (deterministic). A frame waiting for its partner (a
local's sensor frame for its cycle's target) is released by the ECU's own deadline in
realtime, by half the lockstep timeout of wall time in lockstep (:meth:`Ecu.flush`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can

from firmware_py.comm.codec import Decoded
from firmware_py.ecu import Ecu, Tx
from firmware_py.ecu.table import NodeSpec, build_ecu, node
from hil.deploy.runner import WaitRelease
from hil.nodes.common import NodeSetup, load_setup
from hil.runtime.config import RunConfig
from hil.runtime.node import EventNode


def make_ecu(spec: NodeSpec, cfg: RunConfig, setup: NodeSetup) -> Ecu:
    """The ECU application of table row ``spec`` for run ``cfg`` (lockstep: a local waits
    for its target until released; realtime: ``target_wait_ms``)."""
    if setup.calibration is None:
        raise ValueError(f"node {spec.name!r} needs a calibration")
    wait = None if cfg.clock == "lockstep" else round(cfg.target_wait_ms * 1e6)
    return build_ecu(spec, setup.calibration, setup.speed_m_s, wait, cfg.controller)


class ControllerNode(EventNode):
    """Node ``name`` of the table (center, local_x, centralized) for run ``cfg``."""

    def __init__(self, cfg: RunConfig, name: str, out_dir: Path | None = None) -> None:
        spec = node(name)
        if spec.ecu is None:
            raise ValueError(f"node {name!r} is not a controller node")
        setup = load_setup(cfg, spec.controllers[0])
        super().__init__(cfg, setup.period_ns, out_dir)
        self.name = name
        self.priority_offset = spec.priority_offset
        self.ecu = make_ecu(spec, cfg, setup)
        self.trigger = getattr(self.ecu, "trigger", "")
        # lockstep: a frame may wait half the plant's timeout of wall time
        self.waits = WaitRelease(self.ecu, self.lockstep, cfg.lockstep_timeout_ms / 2e3)

    def rx_messages(self) -> tuple[str, ...]:
        return self.ecu.rx_messages

    def status_faults(self, dbc_node: str) -> int:
        return self.ecu.faults(self.now_ns())

    def on_frame(self, d: Decoded, msg: can.Message) -> None:
        if d.name == self.trigger:
            self.begin_cycle()
        t0 = time.perf_counter_ns()
        tx = self.ecu.step([d], self.now_ns())
        self._sent(tx, t0)

    def _sent(self, tx: list[Tx], t0: int) -> None:
        if tx:
            self.compute_ns.append(time.perf_counter_ns() - t0)
            for name, signals in tx:
                self.io.send(name, signals)
            self.state = self.ecu.state
            self.end_cycle()
        self.waits.note()

    def poll(self) -> None:
        left = self.waits.left_s(self.now_ns())
        if left is None or left > 0:
            return
        t0 = time.perf_counter_ns()
        self._sent(self.waits.release(self.now_ns()), t0)

    def poll_timeout_s(self) -> float:
        left = self.waits.left_s(self.now_ns())
        base = super().poll_timeout_s()
        return base if left is None else max(0.0, min(left, base))

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out.update(self.ecu.counters())
        return out
