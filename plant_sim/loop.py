"""The one plant loop: the vehicle at 1 ms ticks over a sampled road, driven from outside.

Used by the plant cycle (:mod:`plant_sim.cycle`: the offline runner, the plant node in
lockstep) and by the plant node in real time. The road is sampled on the half-step grid
(odd samples held over a step, even samples at the control instants are the preview).
At control instant ``k`` (tick ``k * steps_per_cycle``) the sensors see the state after
the last integrated step (:meth:`PlantLoop.sample`). Forces act from a tick on: set now
(:meth:`PlantLoop.set_force`: from the tick the loop is next advanced from) or scheduled
(:meth:`PlantLoop.apply`: from a later tick, the integration splits there); the loop
records every integrated block for the result (:meth:`PlantLoop.result`). Imports
nothing of the ECUs (:mod:`firmware_py`) nor the harness.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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


@dataclass(frozen=True, slots=True)
class Sample:
    """What the car's sensors see at a control instant (SI units, wheels in the order of
    :data:`fourwics_contract.WHEELS`): per wheel the body-corner vertical and lateral
    accelerations, the unsprung acceleration, suspension travel and its rate; the body's
    heave, lateral, seat, pitch, roll and yaw accelerations; the road preview (z FR, z FL,
    y FR, y FL); the bump-stop and lift-off states of the last integrated step."""

    corner_sprung_acc_m_s2: tuple[float, ...]
    unsprung_acc_m_s2: tuple[float, ...]
    travel_m: tuple[float, ...]
    travel_rate_m_s: tuple[float, ...]
    corner_lateral_m_s2: tuple[float, ...]
    heave_m_s2: float
    lateral_m_s2: float
    driver_m_s2: float
    pitch_rad_s2: float
    roll_rad_s2: float
    yaw_rad_s2: float
    preview_m: tuple[float, float, float, float]
    bump_stop: tuple[bool, ...]
    lift_off: tuple[bool, ...]


def sample_of(out: StepOutputs, k: int, preview: FloatArray) -> Sample:
    """The sensors' view of row ``k`` of a block (the ECUs sample Python floats)."""
    def row(a: FloatArray) -> tuple[float, ...]:
        return tuple(float(a[k, i]) for i in range(4))

    return Sample(row(out.corner_sprung_acc), row(out.unsprung_acc), row(out.travel_m),
                  row(out.travel_rate_m_s), row(out.corner_lateral),
                  float(out.heave[k]), float(out.lateral[k]), float(out.driver[k]),
                  float(out.pitch[k]), float(out.roll[k]), float(out.yaw[k]),
                  (float(preview[0]), float(preview[1]), float(preview[2]), float(preview[3])),
                  tuple(bool(out.bump_stop[k, i]) for i in range(4)),
                  tuple(bool(out.lift_off[k, i]) for i in range(4)))


@dataclass
class PlantResult:
    """Everything a plant integrated: plant-rate series (``fs_hz``) of
    :data:`SERIES_FIELDS`, end time of every step, the road under the wheels, the
    bump-stop and lift-off step counts per wheel and the static tire loads (N)."""

    fs_hz: float
    t_s: FloatArray
    series: dict[str, FloatArray]
    road_z_m: FloatArray
    bump_stop_steps: list[int]
    lift_off_steps: list[int]
    static_tire_load_N: FloatArray  # noqa: N815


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
        self._pending: list[tuple[int, FloatArray]] = []  # (tick, forces) scheduled
        self.tick = 0  # ticks integrated; simulated time = tick * dt_s
        self.blocks: list[StepOutputs] = []
        # the sensors before the first step: the state at rest
        self.last = vehicle.advance(np.zeros(4), np.zeros((1, 4)), np.zeros((1, 4)),
                                    np.zeros((1, 4)))
        vehicle.reset()

    def warm_up(self) -> None:
        """Pre-compute every nonlinear mode (real time: no first-use stall at a 1 ms tick)."""
        self.vehicle.warm_modes()

    def sample(self, k: int) -> Sample:
        """What the wheel sensors, the body IMU and the preview sensor see at instant ``k``
        (the state after the last integrated step)."""
        return sample_of(self.last, -1, self.road.preview[k])

    def events(self) -> tuple[tuple[bool, ...], tuple[bool, ...]]:
        """Bump-stop and lift-off state per wheel at the last integrated step."""
        last = self.last
        return (tuple(bool(last.bump_stop[-1, i]) for i in range(4)),
                tuple(bool(last.lift_off[-1, i]) for i in range(4)))

    def set_force(self, wheel: int, force_n: float) -> None:
        """Wheel ``wheel``'s force (N) from the tick the loop is next advanced from."""
        self.forces[wheel] = force_n

    def apply(self, forces: tuple[float, ...] | FloatArray, tick: int) -> None:
        """All four forces (N) from tick ``tick`` (>= the ticks integrated) on."""
        if tick <= self.tick:
            self.forces = np.array(forces, dtype=float)
        else:
            self._pending.append((tick, np.array(forces, dtype=float)))
            self._pending.sort(key=lambda p: p[0])

    def advance_to(self, tick: int) -> StepOutputs | None:
        """Integrate ticks ``self.tick..tick-1``, the scheduled forces from their ticks on
        (the last integrated block; None if nothing was integrated)."""
        out = None
        while self._pending and self._pending[0][0] <= min(tick, self.n_steps):
            at, forces = self._pending.pop(0)
            out = self._integrate(at) or out
            self.forces = forces
        return self._integrate(tick) or out

    def _integrate(self, tick: int) -> StepOutputs | None:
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

    def result(self) -> PlantResult:
        """The :class:`PlantResult` of everything integrated so far."""
        ev = self.vehicle.events
        return PlantResult(1.0 / self.dt_s, self.t_s(), self.series(),
                           self.road.z_m[:self.tick], list(ev.bump_stop_steps),
                           list(ev.lift_off_steps), self.vehicle.static_load_N.copy())
