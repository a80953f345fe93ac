"""The wheel ECUs on the car's actuators: what the plant cycle's wheel ECU step runs.

Four :class:`~firmware_py.ecu.wheel.WheelEcu` (wheel order
:data:`fourwics_contract.WHEELS`): a command frame goes to its wheel's ``step``; the
wheel's sensed events (bump stop, lift-off) come from the plant; a step without frames
re-checks staleness (a command gone stale drops its wheel to zero force); the forces
are what the actuators apply.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import ForceLimits
from firmware_py.ecu import WheelEcu
from fourwics_contract import WHEELS
from hil.rig.sensors import wheel_events


class WheelBank:
    """The four wheel ECUs of controller configuration ``controller`` (passive: no
    command, zero force), gating commands against the calibration's actuator ``limits``
    (None only for passive) at control period ``period_ns``."""

    def __init__(self, controller: str, limits: ForceLimits | None = None,
                 period_ns: int | None = None) -> None:
        self.wheels = [WheelEcu(w, controller, limits, period_ns) for w in WHEELS]
        self.sensor_index = {w.sensor_msg: i for i, w in enumerate(self.wheels)}
        self.cmd_msgs = tuple(w.cmd_msg for w in self.wheels if w.cmd_msg is not None)

    def sense(self, bump_stop: Sequence[bool], lift_off: Sequence[bool],
              wheel: int | None = None) -> None:
        """The actuators' sensed events (all wheels, or only ``wheel``)."""
        for i in range(len(self.wheels)) if wheel is None else (wheel,):
            self.wheels[i].event_faults = wheel_events(bump_stop[i], lift_off[i])

    def gate(self, now_ns: int) -> list[int]:
        """Re-check every command's staleness at ``now_ns``; the wheels that dropped to
        zero force."""
        dropped = []
        for i, wheel in enumerate(self.wheels):
            before = wheel.force_N
            wheel.step([], now_ns)
            if before != 0.0 and wheel.force_N == 0.0:
                dropped.append(i)
        return dropped

    def forces(self) -> tuple[float, float, float, float]:
        """The force each actuator applies (N)."""
        w = self.wheels
        return (w[0].force_N, w[1].force_N, w[2].force_N, w[3].force_N)
