"""Passive suspension: no actuator force."""

from __future__ import annotations

from firmware_py.signals import VehicleMeasurements


class PassiveController:
    def reset(self) -> None:
        """Nothing to reset: the passive controller has no state."""

    def update(self, meas: VehicleMeasurements, now_ns: int) -> tuple[float, float, float, float]:
        return (0.0, 0.0, 0.0, 0.0)
