"""The one plant loop: the vehicle at 1 ms ticks over a sampled road, driven from outside.

Used by the offline runner and by the plant node in both clocks. The road is sampled on
the half-step grid (odd samples held over a step, even samples at the control instants
are the preview). At control instant ``k`` (tick ``k * steps_per_cycle``) the sensors
are the state after the last integrated step (:meth:`PlantLoop.sensors`). Forces are
set per wheel and act from the tick the loop is next advanced from
(:meth:`PlantLoop.advance_to`); the loop records every integrated block for the result.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import NDArray

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import get_database
from firmware_py.signals import BodySensors, RoadPreview, VehicleMeasurements, WheelSensors
from plant_sim.params import VehicleParams
from plant_sim.roads import Road
from plant_sim.vehicle import StepOutputs, VehicleModel

FloatArray = NDArray[np.float64]
# simulated seconds of a run when none is given, per scenario (others: 60 s)
DEFAULT_DURATION_S = {"bump": 3.0, "c-road": 60.0}
SERIES_FIELDS = ("heave", "pitch", "roll", "lateral", "yaw", "driver", "travel_m",
                 "tire_deflection_m", "force_N", "tire_load_N", "corner_sprung_acc")


def default_duration_s(scenario: str) -> float:
    """Simulated seconds of a run of ``scenario`` when none is given (s)."""
    return DEFAULT_DURATION_S.get(scenario, 60.0)


def control_period_ns(cal: Calibration | None) -> int:
    """The control period: the calibration's; without one (passive) the sensor frames'
    DBC cycle time."""
    if cal is not None:
        return cal.control_period_ns
    return get_database().spec("WheelSensor_FR").cycle_time_ns


def preview_lookahead_m(cal: Calibration | None) -> float:
    """How far ahead of the front axle the preview sensor looks (m): a calibration designed
    for a look-ahead sensor gets one in the simulation too (0: the paper's sensor)."""
    return cal.center.preview.lookahead_m if cal is not None and cal.center else 0.0


class RoadInputs:
    """The road as the plant and the preview sensor see it over a run of ``n`` steps.

    ``z_m``, ``zdot_m_s``, ``ydot_m_s``: (n, 4) mid-step heights, rates and lateral
    excitation rates; ``preview``: (n_cycles, 4) z FR, z FL, y FR, y FL at the control
    instants. ``preview_ahead_s`` (look-ahead range / speed, default 0: the sensor at the
    front axle, as in the paper) makes the preview sensor see the front road that much ahead.
    """

    def __init__(self, road: Road, plant_dt_s: float, n_cycles: int,
                 steps_per_cycle: int, preview_ahead_s: float = 0.0) -> None:
        n = n_cycles * steps_per_cycle
        half = road.sample(0.5 * plant_dt_s, 2 * n + 1)
        at_ctrl = slice(0, 2 * n, 2 * steps_per_cycle)
        self.z_m: FloatArray = half.z_m[1::2]
        self.zdot_m_s: FloatArray = half.zdot_m_s[1::2]
        self.ydot_m_s: FloatArray = half.ydot_m_s[1::2]
        z_pv = half.z_m[at_ctrl, :2]
        if preview_ahead_s > 0.0:
            z_pv = road.heights(half.t_s[at_ctrl] + preview_ahead_s)[:, :2]
        self.preview: FloatArray = np.hstack([z_pv, half.y_m[at_ctrl, :2]])


def measurements_at(out: StepOutputs, k: int, preview: FloatArray) -> VehicleMeasurements:
    """Sensor values after step ``k`` of a block, as the ECUs sample them."""
    wheels = tuple(
        WheelSensors(float(out.corner_sprung_acc[k, i]), float(out.unsprung_acc[k, i]),
                     float(out.travel_m[k, i]), float(out.travel_rate_m_s[k, i]),
                     float(out.corner_lateral[k, i]))
        for i in range(4)
    )
    body = BodySensors(float(out.heave[k]), float(out.lateral[k]), float(out.driver[k]),
                       float(out.pitch[k]), float(out.roll[k]), float(out.yaw[k]))
    pv = RoadPreview(float(preview[0]), float(preview[1]), float(preview[2]), float(preview[3]))
    return VehicleMeasurements((wheels[0], wheels[1], wheels[2], wheels[3]), body, pv)


class PlantLoop:
    """``n_cycles`` control periods of ``steps_per_cycle`` ticks of ``dt_s`` over ``road``;
    ``preview_lookahead_m`` (m, default 0) how far ahead of the front axle the preview
    sensor looks.

    A vehicle whose state becomes non-finite raises ValueError with the simulated time.
    """

    def __init__(self, params: VehicleParams, road: Road, n_cycles: int,
                 steps_per_cycle: int, dt_s: float = 0.001,
                 preview_lookahead_m: float = 0.0) -> None:
        if not (math.isfinite(preview_lookahead_m) and preview_lookahead_m >= 0.0):
            raise ValueError(f"preview look-ahead must be >= 0 m, got {preview_lookahead_m}")
        with np.errstate(all="ignore"), warnings.catch_warnings():
            # absurd parameters make the matrix functions warn before the check below
            warnings.simplefilter("ignore")
            vehicle = VehicleModel(params, speed_m_s=road.speed_m_s, dt_s=dt_s)
        if not (np.all(np.isfinite(vehicle.Ad)) and np.all(np.isfinite(vehicle.static_q))):
            raise ValueError(f"vehicle parameters {params.name!r} give a non-finite plant "
                             "model (masses, inertias or rates out of range)")
        self.vehicle = vehicle
        self.dt_s = dt_s
        self.n_cycles = n_cycles
        self.steps_per_cycle = steps_per_cycle
        self.n_steps = n_cycles * steps_per_cycle
        self.road = RoadInputs(road, dt_s, n_cycles, steps_per_cycle,
                               preview_lookahead_m / road.speed_m_s)
        self.forces = np.zeros(4)  # N, act from the next integrated tick on
        self.tick = 0  # ticks integrated; simulated time = tick * dt_s
        self.blocks: list[StepOutputs] = []
        # the sensors before the first step: the state at rest
        self.last = vehicle.advance(np.zeros(4), np.zeros((1, 4)), np.zeros((1, 4)),
                                    np.zeros((1, 4)))
        vehicle.reset()

    def warm_up(self) -> None:
        """Pre-compute every nonlinear mode (real time: no first-use stall at a 1 ms tick)."""
        self.vehicle.warm_modes()

    def sensors(self, k: int) -> VehicleMeasurements:
        """What the wheel ECUs, the body IMU and the preview sensor sample at instant ``k``."""
        return measurements_at(self.last, -1, self.road.preview[k])

    def set_force(self, wheel: int, force_n: float) -> None:
        self.forces[wheel] = force_n

    def set_forces(self, forces: tuple[float, float, float, float] | FloatArray) -> None:
        self.forces = np.array(forces, dtype=float)

    def advance_to(self, tick: int) -> StepOutputs | None:
        """Integrate ticks ``self.tick..tick-1`` with the current forces (None if none)."""
        s, e = self.tick, min(tick, self.n_steps)
        if e <= s:
            return None
        r = self.road
        out = self.vehicle.advance(self.forces.copy(), r.z_m[s:e], r.zdot_m_s[s:e],
                                   r.ydot_m_s[s:e])
        v = self.vehicle
        if not (np.all(np.isfinite(v.x)) and math.isfinite(v.lat[0] + v.lat[1])):
            raise ValueError(f"simulation diverged at t = {e * self.dt_s:.3f} s "
                             f"(non-finite vehicle state); check the vehicle parameters")
        self.tick = e
        self.last = out
        self.blocks.append(out)
        return out

    def series(self) -> dict[str, FloatArray]:
        """The plant-rate series of :data:`SERIES_FIELDS` over everything integrated."""
        if not self.blocks:
            return {f: np.zeros((0,)) for f in SERIES_FIELDS}
        return {f: np.concatenate([getattr(o, f) for o in self.blocks]) for f in SERIES_FIELDS}

    def t_s(self) -> FloatArray:
        """End time (s) of every integrated step."""
        return np.asarray((np.arange(self.tick) + 1) * self.dt_s, dtype=np.float64)
