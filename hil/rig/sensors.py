"""The simulated sensor ECUs of the plant: wheel sensors, body IMU and road preview frames.

What the wheel ECUs and the body ECU send at a control instant: the plant's
:class:`~plant_sim.loop.Sample` as the ECUs' typed measurements
(:class:`~firmware_py.signals.VehicleMeasurements`) with each sensor's measurement error
(:mod:`plant_sim.sensors`: that cycle's row of the run's seeded noise table, the same in
every runner), then as DBC message name and signals (the codec encodes them); the wheel
ECUs' sensed events (bump stop, lift-off) for their WheelStatus fault bits.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.comm.codec import SignalValue, WheelFault
from firmware_py.signals import BodySensors, RoadPreview, VehicleMeasurements, WheelSensors
from fourwics_contract import CYCLE_MOD, WHEELS
from plant_sim.loop import Sample
from plant_sim.sensors import N_BODY_CHANNELS, N_CHANNELS, N_WHEEL_CHANNELS

assert (N_WHEEL_CHANNELS, N_BODY_CHANNELS) == (5, 6)  # the layout measurements() reads
_IDEAL = (0.0,) * N_CHANNELS

SensorFrame = tuple[str, str, dict[str, SignalValue]]  # (DBC sender, message, signals)


def measurements(s: Sample, noise: Sequence[float] | None = None) -> VehicleMeasurements:
    """What the controllers of the car can measure at one control sample; ``noise``: the
    sensors' errors (:data:`plant_sim.sensors.N_CHANNELS` values, SI; None: ideal)."""
    e = noise if noise is not None else _IDEAL
    w0, w1, w2, w3 = (WheelSensors(s.corner_sprung_acc_m_s2[i] + e[5 * i],
                                   s.unsprung_acc_m_s2[i] + e[5 * i + 1],
                                   s.travel_m[i] + e[5 * i + 2],
                                   s.travel_rate_m_s[i] + e[5 * i + 3],
                                   s.corner_lateral_m_s2[i] + e[5 * i + 4]) for i in range(4))
    body = BodySensors(s.heave_m_s2 + e[20], s.lateral_m_s2 + e[21], s.driver_m_s2 + e[22],
                       s.pitch_rad_s2 + e[23], s.roll_rad_s2 + e[24], s.yaw_rad_s2 + e[25])
    return VehicleMeasurements((w0, w1, w2, w3), body, RoadPreview(*s.preview_m))


def sensor_frames(meas: VehicleMeasurements, cycle: int) -> list[SensorFrame]:
    """The frames of control cycle ``cycle``: BodyPreview, WheelSensor_FR..RL, BodyImu1/2
    (``CycleCount``: the full cycle number, the freshness value of the answers)."""
    ci = cycle % CYCLE_MOD
    pv = meas.preview
    out: list[SensorFrame] = [("BODY", "BodyPreview", {
        "RoadZ_FR": pv.z_fr_m, "RoadZ_FL": pv.z_fl_m, "RoadY_FR": pv.y_fr_m,
        "RoadY_FL": pv.y_fl_m, "CycleIndex": ci, "CycleCount": cycle})]
    for i, w in enumerate(WHEELS):
        s = meas.wheels[i]
        out.append((f"WHEEL_{w}", f"WheelSensor_{w}", {
            "SprungAcc": s.sprung_acc_m_s2, "UnsprungAcc": s.unsprung_acc_m_s2,
            "SuspDefl": s.susp_defl_m, "SuspDeflRate": s.susp_defl_rate_m_s,
            "SprungAccY": s.sprung_acc_y_m_s2, "CycleIndex": ci, "CycleCount": cycle}))
    b = meas.body
    out.append(("BODY", "BodyImu1", {"AccZ": b.acc_z_m_s2, "AccY": b.acc_y_m_s2,
                                     "DriverAccZ": b.driver_acc_z_m_s2, "CycleIndex": ci}))
    out.append(("BODY", "BodyImu2", {"PitchAcc": b.pitch_acc_rad_s2,
                                     "RollAcc": b.roll_acc_rad_s2, "YawAcc": b.yaw_acc_rad_s2,
                                     "CycleIndex": ci}))
    return out


def wheel_events(bump_stop: bool, lift_off: bool) -> WheelFault:
    """A wheel's sensed bump-stop and lift-off as WheelStatus fault bits."""
    f = WheelFault(0)
    if bump_stop:
        f |= WheelFault.BUMP_STOP
    if lift_off:
        f |= WheelFault.WHEEL_LIFT_OFF
    return f
