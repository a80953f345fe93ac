"""Centralized ECU: the full-vehicle LQG over the four wheel sensors and the body IMU.

Trigger: the cycle set complete - ``WheelSensor_FR..RL``, ``BodyImu1`` and ``BodyImu2``
of cycle ``k`` (stepped at ``t_k``, see :mod:`firmware_py.ecu.base`). At the give-up
instant (``t_k + give_up_ns``), or when a good frame of a later cycle comes, an
incomplete set is given up: no command for cycle ``k`` (the wheels keep theirs), its
missing frames counted. Sends ``CentralCmd_x`` (SensorCounter = the answered
WheelSensor_x AliveCounter, the cycle's CycleIndex, Mode ACTIVE).
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, Mode, NodeState
from firmware_py.comm.let import let_table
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
    """``cal``: a ``centralized`` calibration; ``give_up_ns``: when (after ``t_k``) it
    gives an incomplete cycle set up (default: the LET table of the calibration)."""

    trigger = "WheelSensor_FR"
    cycle_set = CYCLE_SET  # the frames of one cycle the controller needs

    def __init__(self, cal: Calibration, give_up_ns: int | None = None) -> None:
        if cal.kind != "centralized" or cal.centralized is None:
            raise ValueError(f"the centralized ECU needs a 'centralized' calibration, "
                             f"got {cal.kind!r}")
        super().__init__("CENTRAL")
        self.ctrl = CentralizedController(cal.centralized, cal.limits)
        self._init_cycles(cal, give_up_ns)
        self.reset()

    def _init_cycles(self, cal: Calibration, give_up_ns: int | None) -> None:
        """The cycle timing: period and give-up delay (default: the calibration's LET)."""
        self.period_ns = cal.control_period_ns
        self.give_up_ns = (let_table(self.period_ns, cal.apply_delay_ns).input_give_up_ns(
            "CENTRAL") if give_up_ns is None else give_up_ns)

    def reset(self) -> None:
        super().reset()
        self.ctrl.reset()
        self._reset_cycles()

    def _reset_cycles(self) -> None:
        """No cycle set gathered, none run or given up."""
        self._open_ns = None  # t_k of the cycle set being gathered
        self._done_ns = -1
        self._pending: dict[str, Decoded] = {}
        self.incomplete_cycles = 0

    def flush(self, now_ns: int) -> list[Tx]:
        """Give the incomplete cycle set up (no command; its missing frames counted)."""
        if self._open_ns is None:
            return []
        k = self._open_ns // self.period_ns
        self.misses += [(k, m) for m in sorted(self.cycle_set - set(self._pending))]
        self.incomplete_cycles += 1
        self._done_ns = self._open_ns
        self._open_ns = None
        self._pending = {}
        return []

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            pairs = d.ok and d.name in self.cycle_set
            if pairs:
                if now_ns <= self._done_ns or (self._open_ns is not None
                                               and now_ns < self._open_ns):
                    continue  # a frame of a cycle run or given up already: too late
                if self._open_ns is not None and now_ns > self._open_ns:
                    self.flush(now_ns)
            if not self.accept(d, now_ns) or not pairs:
                continue
            self._open_ns = now_ns
            self._pending[d.name] = d
            if len(self._pending) == len(self.cycle_set):
                tx += self._run(now_ns)
        deadline = self.deadline_ns()
        if not rx and deadline is not None and now_ns >= deadline:
            tx += self.flush(now_ns)
        return tx

    def _forces(self, p: dict[str, Decoded], now_ns: int) -> tuple[float, float, float, float]:
        """The controller's forces for the complete cycle ``p`` (frames by name)."""
        w = [wheel_sensors(p[n].signals) for n in SENSORS]
        return self.ctrl.update(CentralInputs((w[0], w[1], w[2], w[3]), body_sensors(p)),
                                now_ns)

    def _run(self, now_ns: int) -> list[Tx]:
        p = self._pending
        forces = self._forces(p, now_ns)
        cycle = cycle_index(p[SENSORS[0]]) or 0
        tx: list[Tx] = [(f"CentralCmd_{w}", {"ForceCmd": forces[i],
                                            "SensorCounter": p[SENSORS[i]].counter or 0,
                                            "Mode": int(Mode.ACTIVE), "CycleIndex": cycle})
                        for i, w in enumerate(WHEELS)]
        self._pending = {}
        self._done_ns = now_ns
        self._open_ns = None
        self.cycles += 1
        self.state = NodeState.RUNNING
        return tx

    def counters(self) -> dict[str, int]:
        return {"cycles": self.cycles, "incomplete_cycles": self.incomplete_cycles}
