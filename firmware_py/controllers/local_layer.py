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

from firmware_py.calibration import LocalCalibration
from firmware_py.linalg import Vector, is_finite
from firmware_py.signals import LocalReport, WheelSensors


@dataclass(frozen=True, slots=True)
class LocalInputs:
    target_z_m_s2: float
    target_y_m_s2: float
    wheel: WheelSensors


@dataclass(frozen=True, slots=True)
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
        self.state = LocalState()
        self.reset()

    def reset(self) -> None:
        self.state = LocalState(x=self.cal.controller.zero_state())

    def update(self, inp: LocalInputs, now_ns: int) -> LocalOutputs:
        """One round; ``now_ns`` is unused by the math (rounds are periodic) but kept for the
        common firmware signature."""
        s = self.state
        c = self.cal
        meas = inp.wheel.as_vector()
        if not is_finite(meas + (inp.target_z_m_s2,)):
            raise ValueError("local layer input is not finite")
        # (c) error of the last round: its target against the acceleration it produced
        error = 0.0 if s.last_target_m_s2 is None else s.last_target_m_s2 - meas[0]
        comp = c.comp_leak * s.compensation_N + c.comp_gain * c.sprung_mass_kg * error
        s.compensation_N = min(max(comp, -c.comp_max_N), c.comp_max_N)
        # (b) quarter-car controller
        s.x, u = c.controller.step(s.x, meas + (inp.target_z_m_s2,))
        force = u[0] + s.compensation_N
        s.last_target_m_s2 = inp.target_z_m_s2
        # (d) actual motion for the center's reverse process
        report = LocalReport(meas[0], inp.wheel.sprung_acc_y_m_s2, error)
        return LocalOutputs(force, report)
