"""Traditional centralized active control: one full-vehicle LQG for all four forces, pure."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.calibration import ForceLimits
from firmware_py.limits import limit_force
from firmware_py.linalg import Vector, is_finite
from firmware_py.lti import DiscreteLTI
from firmware_py.signals import BodySensors, WheelSensors


@dataclass(frozen=True, slots=True)
class CentralInputs:
    wheels: tuple[WheelSensors, WheelSensors, WheelSensors, WheelSensors]
    body: BodySensors


@dataclass
class CentralState:
    x: Vector = ()
    last_force_N: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def measurement_vector(wheels: tuple[WheelSensors, ...], b: BodySensors, who: str
                       ) -> tuple[float, ...]:
    """The full-vehicle measurement vector of one round: every wheel's sensors, then body
    heave, pitch, roll and driver acceleration (the design's output order); ValueError
    names ``who`` when a value is not finite."""
    v: tuple[float, ...] = ()
    for w in wheels:
        v += w.as_vector()
    v += (b.acc_z_m_s2, b.pitch_acc_rad_s2, b.roll_acc_rad_s2, b.driver_acc_z_m_s2)
    if not is_finite(v):
        raise ValueError(f"{who} input is not finite")
    return v


class CentralizedController:
    """Measurement vector: per wheel [sprung acc, unsprung acc, defl, rate], then body
    [heave acc, pitch acc, roll acc, driver acc] (the design module's order)."""

    def __init__(self, controller: DiscreteLTI, limits: ForceLimits) -> None:
        self.controller = controller
        self.limits = limits
        self.state = CentralState()
        self.reset()

    def reset(self) -> None:
        self.state = CentralState(x=self.controller.zero_state())

    def update(self, inp: CentralInputs, now_ns: int) -> tuple[float, float, float, float]:
        v = measurement_vector(inp.wheels, inp.body, "centralized controller")
        s = self.state
        s.x, u = self.controller.step(s.x, v)
        lim = self.limits
        step = lim.force_rate_max_N_s * self.controller.dt_s
        out = tuple(limit_force(u[i], s.last_force_N[i], lim.force_max_N, step)[0]
                    for i in range(4))
        s.last_force_N = (out[0], out[1], out[2], out[3])
        return s.last_force_N
