"""Typed inputs and outputs of the controllers (SI units, wheel order FR, FL, RR, RL)."""

from __future__ import annotations

from dataclasses import dataclass

from fourwics_contract import WHEELS

__all__ = ["WHEELS", "BodySensors", "LocalReport", "RoadPreview", "VehicleMeasurements",
           "WheelSensors"]


@dataclass(frozen=True, slots=True)
class WheelSensors:
    """One wheel ECU's sensor frame: accelerations m/s^2, deflection m (extension +), m/s."""

    sprung_acc_m_s2: float
    unsprung_acc_m_s2: float
    susp_defl_m: float
    susp_defl_rate_m_s: float
    sprung_acc_y_m_s2: float = 0.0  # lateral acceleration at the body corner

    def as_vector(self) -> tuple[float, float, float, float]:
        return (self.sprung_acc_m_s2, self.unsprung_acc_m_s2, self.susp_defl_m,
                self.susp_defl_rate_m_s)


@dataclass(frozen=True, slots=True)
class BodySensors:
    """Body IMU and seat sensor: m/s^2 and rad/s^2."""

    acc_z_m_s2: float
    acc_y_m_s2: float
    driver_acc_z_m_s2: float
    pitch_acc_rad_s2: float
    roll_acc_rad_s2: float
    yaw_acc_rad_s2: float


@dataclass(frozen=True, slots=True)
class RoadPreview:
    """Road excitation ahead of the front wheels (preview sensor): heights and lateral (m)."""

    z_fr_m: float
    z_fl_m: float
    y_fr_m: float
    y_fl_m: float


@dataclass(slots=True)  # built every round by each local: not frozen (5x cheaper to build)
class LocalReport:
    """A local layer's actual-motion report to the center (step d): m/s^2."""

    actual_acc_z_m_s2: float
    actual_acc_y_m_s2: float
    tracking_error_m_s2: float


@dataclass(frozen=True, slots=True)
class VehicleMeasurements:
    """Everything the controllers of one car can measure at one control sample."""

    wheels: tuple[WheelSensors, WheelSensors, WheelSensors, WheelSensors]
    body: BodySensors
    preview: RoadPreview
