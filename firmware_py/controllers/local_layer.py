"""4WICS local control layer of one wheel (paper Sect. 3, steps a-d), pure.

(a) take the center's pre-estimated sprung acceleration of this quarter vehicle;
(b) compute the vertical control force with the quarter car's controller (LQG at the
    rear, H-infinity at the front: a discrete state-space block from
    ``[sprung acc, unsprung acc, deflection, deflection rate, target]``);
(c) compensate last round's error: the difference between last round's target and the
    sprung acceleration it produced feeds a leaky accumulator of force
    ``comp = leak * comp + gain * m_s * error`` (bounded), added to the command;
(d) report the actual motion (measured corner accelerations and the tracking error).
The result is the force *request*: the local ECU's safety gate
(:class:`~firmware_py.comm.safety.LocalSafetyGate`) is the one limiter of magnitude and
rate (calibration limits), after its HOLD/DECAY/PASSIVE envelope.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import isfinite
from operator import mul

from firmware_py.calibration import LocalCalibration
from firmware_py.linalg import Vector
from firmware_py.signals import LocalReport, WheelSensors


@dataclass(frozen=True, slots=True)
class LocalInputs:
    target_z_m_s2: float
    target_y_m_s2: float
    wheel: WheelSensors


@dataclass(slots=True)  # a fresh object per round (not frozen: 5x cheaper to build)
class LocalOutputs:
    force_N: float  # request, before the safety gate's limits
    report: LocalReport


@dataclass
class LocalState:
    x: Vector = ()
    compensation_N: float = 0.0
    last_target_m_s2: float | None = None


class LocalLayer:
    """One wheel's local layer over explicit :class:`LocalState`."""

    def __init__(self, cal: LocalCalibration) -> None:
        self.cal = cal
        self.dt_s = cal.controller.dt_s
        ctrl = cal.controller
        self._AB = tuple(a + b for a, b in zip(ctrl.A, ctrl.B, strict=True))
        self._CD0 = ctrl.C[0] + ctrl.D[0]
        self._comp_k = cal.comp_gain * cal.sprung_mass_kg
        self.state = LocalState()
        self.reset()

    def reset(self) -> None:
        self.state = LocalState(x=self.cal.controller.zero_state())

    def update(self, inp: LocalInputs, now_ns: int) -> LocalOutputs:
        """One round; ``now_ns`` is unused by the math (rounds are periodic) but kept for the
        common firmware signature."""
        s = self.state
        c = self.cal
        w = inp.wheel
        target = inp.target_z_m_s2
        acc = w.sprung_acc_m_s2
        z = (*s.x, acc, w.unsprung_acc_m_s2, w.susp_defl_m, w.susp_defl_rate_m_s, target)
        if not isfinite(acc + z[-4] + z[-3] + z[-2] + target):
            raise ValueError("local layer input is not finite")
        # (c) error of the last round: its target against the acceleration it produced
        last = s.last_target_m_s2
        error = 0.0 if last is None else last - acc
        comp = c.comp_leak * s.compensation_N + self._comp_k * error
        lim = c.comp_max_N
        comp = lim if comp > lim else (-lim if comp < -lim else comp)
        s.compensation_N = comp
        # (b) quarter-car controller: one product over [x, v] per output (no shape checks:
        # the calibration loader checked them)
        s.x = tuple([sum(map(mul, row, z)) for row in self._AB])
        force = sum(map(mul, self._CD0, z)) + comp
        s.last_target_m_s2 = target
        # (d) actual motion for the center's reverse process
        return LocalOutputs(force, LocalReport(acc, w.sprung_acc_y_m_s2, error))
