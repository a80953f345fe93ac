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
from firmware_py.local_core import LawCore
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


class LocalLayer:
    """One wheel's local layer; ``state`` is its :class:`~firmware_py.local_core.LawCore`
    (the portable law the MicroPython build runs too: ``x``, ``compensation_N``,
    ``last_target``)."""

    def __init__(self, cal: LocalCalibration) -> None:
        self.cal = cal
        self.dt_s = cal.controller.dt_s
        ctrl = cal.controller
        self.state = LawCore(tuple(a + b for a, b in zip(ctrl.A, ctrl.B, strict=True)),
                             ctrl.C[0] + ctrl.D[0], ctrl.n_states,
                             cal.comp_gain * cal.sprung_mass_kg, cal.comp_leak, cal.comp_max_N)

    def reset(self) -> None:
        self.state.reset()

    def update(self, inp: LocalInputs, now_ns: int) -> LocalOutputs:
        """One round; ``now_ns`` is unused by the math (rounds are periodic) but kept for the
        common firmware signature."""
        w = inp.wheel
        acc = w.sprung_acc_m_s2
        force, error = self.state.update(inp.target_z_m_s2, acc, w.unsprung_acc_m_s2,
                                         w.susp_defl_m, w.susp_defl_rate_m_s)
        # (d) actual motion for the center's reverse process
        return LocalOutputs(force, LocalReport(acc, w.sprung_acc_y_m_s2, error))
