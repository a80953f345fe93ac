"""Centralized node: the full-vehicle LQG (:class:`CentralizedController`) behind the runner.

Trigger: once all four ``WheelSensor_x`` and ``BodyImu1``/``BodyImu2`` of a cycle are
in (a frame of a message already collected starts a new cycle, counting the incomplete
one); sends ``CentralCmd_x`` (SensorCounter = the answered WheelSensor_x counter).
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from firmware_py.comm.codec import Decoded, Mode, NodeState
from firmware_py.controllers.centralized import CentralInputs, CentralizedController
from firmware_py.signals import WHEELS, BodySensors, WheelSensors
from hil.nodes.common import load_setup
from hil.runtime.config import RunConfig
from hil.runtime.node import EventNode

SENSORS = tuple(f"WheelSensor_{w}" for w in WHEELS)
CYCLE_SET = frozenset((*SENSORS, "BodyImu1", "BodyImu2"))


class CentralNode(EventNode):
    name = "centralized"

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        setup = load_setup(cfg, "centralized")
        cal = setup.calibration
        assert cal is not None and cal.centralized is not None
        super().__init__(cfg, setup.period_ns, out_dir)
        self.ctrl = CentralizedController(cal.centralized, cal.limits)
        self.pending: dict[str, Decoded] = {}
        self.incomplete_cycles = 0

    def on_frame(self, d: Decoded, msg: can.Message) -> None:
        if d.name not in CYCLE_SET or not d.ok:
            return
        if d.name in self.pending:
            self.incomplete_cycles += 1
            self.pending.clear()
        self.pending[d.name] = d
        if len(self.pending) == len(CYCLE_SET):
            self._run()

    def _run(self) -> None:
        p = self.pending
        self.begin_cycle()
        now = self.now_ns()
        wheels = []
        for name in SENSORS:
            s = p[name].signals
            wheels.append(WheelSensors(float(s["SprungAcc"]), float(s["UnsprungAcc"]),
                                       float(s["SuspDefl"]), float(s["SuspDeflRate"]),
                                       float(s["SprungAccY"])))
        b1, b2 = p["BodyImu1"].signals, p["BodyImu2"].signals
        body = BodySensors(float(b1["AccZ"]), float(b1["AccY"]), float(b1["DriverAccZ"]),
                           float(b2["PitchAcc"]), float(b2["RollAcc"]), float(b2["YawAcc"]))
        t0 = time.perf_counter_ns()
        forces = self.ctrl.update(CentralInputs((wheels[0], wheels[1], wheels[2], wheels[3]),
                                                body), now)
        self.compute_ns.append(time.perf_counter_ns() - t0)
        for i, w in enumerate(WHEELS):
            self.io.send(f"CentralCmd_{w}", {"ForceCmd": forces[i],
                                            "SensorCounter": p[SENSORS[i]].counter or 0,
                                            "Mode": int(Mode.ACTIVE)})
        self.pending = {}
        self.state = NodeState.RUNNING
        self.end_cycle()

    def stats(self) -> dict[str, object]:
        out = super().stats()
        out["incomplete_cycles"] = self.incomplete_cycles
        return out
