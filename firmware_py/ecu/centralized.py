"""Centralized ECU: the full-vehicle LQG over the four wheel sensors and the body IMU.

Trigger: the cycle set complete - ``WheelSensor_FR..RL``, ``BodyImu1`` and ``BodyImu2``
with one ``CycleIndex``. A good frame of another cycle starts that cycle, counting the
incomplete one. Sends ``CentralCmd_x`` (SensorCounter = the answered WheelSensor_x
AliveCounter, the cycle's CycleIndex, Mode ACTIVE).
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, Mode, NodeState
from firmware_py.controllers.centralized import CentralInputs, CentralizedController
from firmware_py.ecu.base import Ecu, Tx, cycle_index, wheel_sensors
from firmware_py.signals import WHEELS, BodySensors

SENSORS = tuple(f"WheelSensor_{w}" for w in WHEELS)
CYCLE_SET = frozenset((*SENSORS, "BodyImu1", "BodyImu2"))


def body_sensors(p: dict[str, Decoded]) -> BodySensors:
    """The body IMU of a cycle's ``BodyImu1``/``BodyImu2`` frames (SI units)."""
    b1, b2 = p["BodyImu1"].signals, p["BodyImu2"].signals
    return BodySensors(float(b1["AccZ"]), float(b1["AccY"]), float(b1["DriverAccZ"]),
                       float(b2["PitchAcc"]), float(b2["RollAcc"]), float(b2["YawAcc"]))


class CentralizedEcu(Ecu):
    """``cal``: a ``centralized`` calibration."""

    trigger = "WheelSensor_FR"
    cycle_set = CYCLE_SET  # the frames of one cycle the controller needs

    def __init__(self, cal: Calibration) -> None:
        if cal.kind != "centralized" or cal.centralized is None:
            raise ValueError(f"the centralized ECU needs a 'centralized' calibration, "
                             f"got {cal.kind!r}")
        super().__init__("CENTRAL")
        self.ctrl = CentralizedController(cal.centralized, cal.limits)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.ctrl.reset()
        self._cycle: int | None = None
        self._pending: dict[str, Decoded] = {}
        self.incomplete_cycles = 0

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            if not self.accept(d, now_ns) or d.name not in self.cycle_set or not d.ok:
                continue
            c = cycle_index(d)
            if c != self._cycle or d.name in self._pending:
                if self._pending:
                    self.incomplete_cycles += 1
                self._pending = {}
                self._cycle = c
            self._pending[d.name] = d
            if len(self._pending) == len(self.cycle_set):
                tx += self._run(now_ns)
        return tx

    def _forces(self, p: dict[str, Decoded], now_ns: int) -> tuple[float, float, float, float]:
        """The controller's forces for the complete cycle ``p`` (frames by name)."""
        w = [wheel_sensors(p[n].signals) for n in SENSORS]
        return self.ctrl.update(CentralInputs((w[0], w[1], w[2], w[3]), body_sensors(p)),
                                now_ns)

    def _run(self, now_ns: int) -> list[Tx]:
        p = self._pending
        forces = self._forces(p, now_ns)
        cycle = self._cycle or 0
        tx: list[Tx] = [(f"CentralCmd_{w}", {"ForceCmd": forces[i],
                                            "SensorCounter": p[SENSORS[i]].counter or 0,
                                            "Mode": int(Mode.ACTIVE), "CycleIndex": cycle})
                        for i, w in enumerate(WHEELS)]
        self._pending = {}
        self._cycle = None
        self.cycles += 1
        self.state = NodeState.RUNNING
        return tx

    def counters(self) -> dict[str, int]:
        return {"cycles": self.cycles, "incomplete_cycles": self.incomplete_cycles}
