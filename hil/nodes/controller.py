"""The one controller node: an ECU application from :mod:`firmware_py.ecu` behind the runner.

The node process (:class:`~hil.runtime.node.NodeBase`: bus, readiness, real-time
scheduling, statistics) around :class:`~hil.runtime.ecu_runner.EcuRunner`, the runner the
deployed bundle and ``fourwics replay`` use too: per received frame ``ecu.step([frame],
now)``, what it returns is encoded and sent; ``Status_<NODE>`` carries the ECU's state and
faults with the runner's compute time and deadline misses. Which ECU, calibration and
priority a node has comes from the node table (:mod:`firmware_py.ecu.table`). The
runner works on the run's LET table (the calibration's period and D_apply, the run's
schedule); its misses go to ``NODE.stats.json`` (``let``). In lockstep a cycle waiting
for an input is given up after half the plant's lockstep timeout of wall time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import NodeState
from firmware_py.comm.let import LetTable, let_table
from firmware_py.ecu import Ecu
from firmware_py.ecu.table import NodeSpec, build_ecu, node
from hil.nodes.common import NodeSetup, load_setup
from hil.runtime.config import RunConfig
from hil.runtime.ecu_runner import EcuRunner
from hil.runtime.node import NodeBase


def make_ecu(spec: NodeSpec, cfg: RunConfig, setup: NodeSetup) -> Ecu:
    """The ECU application of table row ``spec`` for run ``cfg``."""
    if setup.calibration is None:
        raise ValueError(f"node {spec.name!r} needs a calibration")
    return build_ecu(spec, setup.calibration, setup.speed_m_s, cfg.controller)


def run_let(cfg: RunConfig, cal: Calibration) -> LetTable:
    """The LET table of run ``cfg``: the calibration's period and D_apply, the run's
    schedule."""
    return let_table(cal.control_period_ns, cal.apply_delay_ns, cfg.schedule)


def make_runner(ecu: Ecu, cfg: RunConfig, setup: NodeSetup, **kwargs: Any) -> EcuRunner:
    """The runner of ``ecu`` in run ``cfg`` (its I/O is attached when the bus opens)."""
    assert setup.calibration is not None
    return EcuRunner(ecu, None, setup.period_ns, lockstep=cfg.clock == "lockstep",
                     lockstep_wait_s=cfg.lockstep_timeout_ms / 2e3,
                     let=run_let(cfg, setup.calibration), **kwargs)


class ControllerNode(NodeBase):
    """Node ``name`` of the table (center, local_x, centralized) for run ``cfg``."""

    def __init__(self, cfg: RunConfig, name: str, out_dir: Path | None = None) -> None:
        spec = node(name)
        if spec.ecu is None:
            raise ValueError(f"node {name!r} is not a controller node")
        setup = load_setup(cfg, spec.controllers[0])
        self.ecu = make_ecu(spec, cfg, setup)
        self.runner = make_runner(self.ecu, cfg, setup)
        super().__init__(cfg, out_dir)
        self.name = name
        self.priority_offset = spec.priority_offset
        self.runner.compute_ns = self.compute_ns  # the node's statistics

    # state and misses are the runner's (the status line of `fourwics node` shows them)
    @property
    def state(self) -> NodeState:
        return self.runner.state

    @state.setter
    def state(self, value: NodeState) -> None:
        self.runner.state = value

    @property
    def deadline_misses(self) -> int:
        return self.runner.deadline_misses

    @deadline_misses.setter
    def deadline_misses(self, value: int) -> None:
        self.runner.deadline_misses = value

    def rx_messages(self) -> tuple[str, ...]:
        return self.ecu.rx_messages

    def status_faults(self, dbc_node: str) -> int:
        return self.ecu.faults(self.runner.now_ns())

    def open(self, spec: str | None = None) -> None:
        super().open(spec)
        self.runner.io = self.io

    def loop(self) -> int:
        return self.runner.run(lambda: self.stop.requested)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out.update(self.ecu.counters())
        out["let"] = self.runner.let_stats()
        return out
