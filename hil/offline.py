"""In-process co-simulation: the plant at 1 kHz, a controller at 50 Hz with zero-order hold.

At each control instant ``t_k = k T`` the controller sees the sensors as the wheel ECUs
and the body ECU would sample them (the state at ``t_k``, accelerations under the force
held during the previous period) and the road under the front wheels (the preview
sensor); its forces act on the plant from ``t_k + transport_delay`` until the next
command. Deterministic for a seed: nothing here reads a clock.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from firmware_py.calibration import Calibration, default_calibration_path, load_calibration
from firmware_py.controllers.centralized import CentralInputs, CentralizedController
from firmware_py.controllers.hierarchical import HierarchicalController
from firmware_py.controllers.passive import PassiveController
from firmware_py.signals import BodySensors, RoadPreview, VehicleMeasurements, WheelSensors
from plant_sim.params import PAPER, VehicleParams, fingerprint, with_payload
from plant_sim.roads import Road, make_road
from plant_sim.vehicle import StepOutputs, VehicleModel

FloatArray = NDArray[np.float64]
CONTROLLERS = ("passive", "centralized", "4wics", "locals-only")
# 4WICS variants: controller name -> HierarchicalController options ("locals-only" is the
# ablation with the center's targets at zero, the locals unchanged)
HIERARCHICAL_VARIANTS: dict[str, dict[str, Any]] = {
    "4wics": {}, "locals-only": {"center_targets": False}}
SCENARIOS = ("bump", "c-road")
DEFAULT_DURATION_S = {"bump": 3.0, "c-road": 60.0}


class Controller(Protocol):
    def reset(self) -> None: ...

    def update(self, meas: VehicleMeasurements, now_ns: int) -> tuple[float, float, float, float]:
        ...


class _CentralAdapter:
    """Gives the centralized controller the common ``update(measurements)`` signature."""

    def __init__(self, ctrl: CentralizedController) -> None:
        self.ctrl = ctrl

    def reset(self) -> None:
        self.ctrl.reset()

    def update(self, meas: VehicleMeasurements, now_ns: int) -> tuple[float, float, float, float]:
        return self.ctrl.update(CentralInputs(meas.wheels, meas.body), now_ns)


@dataclass(frozen=True)
class SimConfig:
    """One offline run. ``speed_kmh``/``duration_s`` default per scenario.

    ``params`` is the nominal vehicle: the controllers' calibrations must match it.
    ``payload_kg`` (kg, >= 0) is added to the plant's sprung body at the seat position
    (:func:`plant_sim.params.with_payload`), so the plant is :attr:`plant_params` while
    the controllers keep the nominal calibration (the paper's sprung-mass variation).
    """

    scenario: str = "c-road"
    controller: str = "4wics"
    speed_kmh: float | None = None
    duration_s: float | None = None
    seed: int = 0
    plant_dt_s: float = 0.001
    transport_delay_s: float = 0.0
    params: VehicleParams = PAPER
    calibration_path: Path | None = None
    payload_kg: float = 0.0

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS and not self.scenario.startswith(("csv:", "iso-")):
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from "
                             f"{', '.join(SCENARIOS)}, iso-A..iso-H or csv:PATH")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; choose from "
                             f"{', '.join(CONTROLLERS)}")
        if self.speed_kmh is not None and not (
                self.speed_kmh > 0 and math.isfinite(self.speed_kmh)):
            raise ValueError(f"speed must be > 0 km/h, got {self.speed_kmh}")
        if self.duration_s is not None and not (self.duration_s > 0
                                                and math.isfinite(self.duration_s)):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.transport_delay_s < 0:
            raise ValueError(f"transport delay must be >= 0 s, got {self.transport_delay_s}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0.0):
            raise ValueError(f"payload must be a finite mass >= 0 kg, got {self.payload_kg}")

    @property
    def plant_params(self) -> VehicleParams:
        """The simulated vehicle: :attr:`params` with the payload on the sprung body."""
        return with_payload(self.params, self.payload_kg)

    @property
    def resolved_duration_s(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        return DEFAULT_DURATION_S.get(self.scenario, 60.0)


def build_controller(name: str, params: VehicleParams, speed_m_s: float,
                     calibration_path: Path | None = None) -> tuple[Controller, Calibration | None]:
    """The named controller with its calibration, checked against ``params``."""
    if name == "passive":
        return PassiveController(), None
    kind = "4wics" if name in HIERARCHICAL_VARIANTS else "centralized"
    cal = load_calibration(calibration_path or default_calibration_path(kind),
                           expected_fingerprint=fingerprint(params))
    if cal.kind != kind:
        raise ValueError(f"controller {name} needs a {kind!r} calibration, got {cal.kind!r}")
    if name in HIERARCHICAL_VARIANTS:
        return HierarchicalController(cal, speed_m_s, **HIERARCHICAL_VARIANTS[name]), cal
    assert cal.centralized is not None
    return _CentralAdapter(CentralizedController(cal.centralized, cal.limits)), cal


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


SERIES_FIELDS = ("heave", "pitch", "roll", "lateral", "yaw", "driver", "travel_m",
                 "tire_deflection_m", "force_N", "tire_load_N", "corner_sprung_acc")


@dataclass
class SimResult:
    """Plant-rate series (``fs_hz``), per-cycle controller timing and the event counts."""

    config: SimConfig
    fs_hz: float
    t_s: FloatArray
    series: dict[str, FloatArray]
    road_z_m: FloatArray
    bump_stop_steps: list[int]
    lift_off_steps: list[int]
    cycle_compute_ns: list[int] = field(default_factory=list)
    calibration_version: str | None = None
    controller_stats: dict[str, Any] = field(default_factory=dict)  # e.g. clipped fractions


CycleHook = Callable[[int, VehicleMeasurements, tuple[float, float, float, float]], None]


@dataclass(frozen=True)
class RoadInputs:
    """The road as the plant and the preview sensor see it over a run of ``n`` steps.

    One road sample per half step: odd samples are mid-step (held over the step), even
    samples at the control instants are what the preview sensor sees.
    """

    z_m: FloatArray  # (n, 4) mid-step heights
    zdot_m_s: FloatArray  # (n, 4) their rates
    ydot_m_s: FloatArray  # (n, 4) lateral excitation rates
    preview: FloatArray  # (n_cycles, 4): z FR, z FL, y FR, y FL at the control instants


def sample_road(road: Road, plant_dt_s: float, n_cycles: int, steps_per_cycle: int,
                preview_ahead_s: float = 0.0) -> RoadInputs:
    """Sample ``road`` for ``n_cycles`` control periods of ``steps_per_cycle`` plant steps.

    ``preview_ahead_s`` (look-ahead range / speed, default 0: the sensor at the front axle)
    makes the preview sensor see the front road that much ahead.
    """
    n = n_cycles * steps_per_cycle
    half = road.sample(0.5 * plant_dt_s, 2 * n + 1)
    at_ctrl = slice(0, 2 * n, 2 * steps_per_cycle)
    z_pv = half.z_m[at_ctrl, :2]
    if preview_ahead_s > 0.0:
        z_pv = road.heights(half.t_s[at_ctrl] + preview_ahead_s)[:, :2]
    return RoadInputs(half.z_m[1::2], half.zdot_m_s[1::2], half.ydot_m_s[1::2],
                      np.hstack([z_pv, half.y_m[at_ctrl, :2]]))


def collect_series(outs: list[StepOutputs]) -> dict[str, FloatArray]:
    """The plant-rate series of :data:`SERIES_FIELDS` over consecutive step blocks."""
    return {f: np.concatenate([getattr(o, f) for o in outs]) for f in SERIES_FIELDS}


def run_offline(cfg: SimConfig, *, road: Road | None = None,
                progress: Callable[[float], None] | None = None,
                clock_ns: Callable[[], int] | None = None,
                on_cycle: CycleHook | None = None) -> SimResult:
    """Run one scenario; ``clock_ns`` (e.g. ``time.perf_counter_ns``) times each control cycle.

    ``on_cycle(k, measurements, forces)`` sees every control cycle's inputs and outputs
    (used to record real measurement data for the compute-time benchmark). A vehicle
    whose state becomes non-finite (parameters that make the model blow up) raises
    ValueError with the simulated time, instead of letting NaN reach the metrics.
    """
    duration = cfg.resolved_duration_s
    plant_params = cfg.plant_params
    road = road or make_road(cfg.scenario, speed_kmh=cfg.speed_kmh, duration_s=duration,
                             seed=cfg.seed, params=plant_params)
    speed = road.speed_m_s
    with np.errstate(all="ignore"), warnings.catch_warnings():
        # absurd parameters make the matrix functions warn before the check below
        warnings.simplefilter("ignore")
        plant = VehicleModel(plant_params, speed_m_s=speed, dt_s=cfg.plant_dt_s)
    if not (np.all(np.isfinite(plant.Ad)) and np.all(np.isfinite(plant.static_q))):
        raise ValueError(f"vehicle parameters {plant_params.name!r} give a non-finite plant "
                         "model (masses, inertias or rates out of range)")
    controller, cal = build_controller(cfg.controller, cfg.params, speed, cfg.calibration_path)
    period_s = cal.control_period_s if cal else 0.02
    steps_per_cycle = round(period_s / cfg.plant_dt_s)
    if abs(steps_per_cycle * cfg.plant_dt_s - period_s) > 1e-9:
        raise ValueError("the control period must be a whole number of plant steps")
    delay_steps = round(cfg.transport_delay_s / cfg.plant_dt_s)
    if delay_steps > steps_per_cycle:
        raise ValueError("transport delay longer than one control period is not supported")
    n_cycles = int(round(duration / period_s))
    n = n_cycles * steps_per_cycle
    t_end = (np.arange(n) + 1) * cfg.plant_dt_s
    # a calibration designed for a look-ahead preview sensor: the simulated sensor has it too
    ahead_m = cal.center.preview.lookahead_m if cal is not None and cal.center else 0.0
    ri = sample_road(road, cfg.plant_dt_s, n_cycles, steps_per_cycle, ahead_m / speed)
    z, zd, yd, preview = ri.z_m, ri.zdot_m_s, ri.ydot_m_s, ri.preview
    controller.reset()
    outs: list[StepOutputs] = []
    compute_ns: list[int] = []
    last = plant.advance(np.zeros(4), np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
    plant.reset()
    u_prev = np.zeros(4)
    period_ns = round(period_s * 1e9)
    for k in range(n_cycles):
        meas = measurements_at(last, -1, preview[k])
        if clock_ns is not None:
            t0 = clock_ns()
            forces = controller.update(meas, k * period_ns)
            compute_ns.append(clock_ns() - t0)
        else:
            forces = controller.update(meas, k * period_ns)
        if on_cycle is not None:
            on_cycle(k, meas, forces)
        u = np.array(forces)
        s = k * steps_per_cycle
        e = s + steps_per_cycle
        if delay_steps:
            outs.append(plant.advance(u_prev, z[s:s + delay_steps], zd[s:s + delay_steps],
                                      yd[s:s + delay_steps]))
            s += delay_steps
        last = plant.advance(u, z[s:e], zd[s:e], yd[s:e])
        outs.append(last)
        if not (np.all(np.isfinite(plant.x)) and math.isfinite(plant.lat[0] + plant.lat[1])):
            raise ValueError(f"simulation diverged at t = {e * cfg.plant_dt_s:.3f} s "
                             f"(non-finite vehicle state); check the vehicle parameters")
        u_prev = u
        if progress is not None and k % 50 == 0:
            progress((k + 1) * period_s)
    series = collect_series(outs)
    stats = getattr(controller, "stats", None)
    return SimResult(cfg, 1.0 / cfg.plant_dt_s, np.asarray(t_end, dtype=np.float64), series, z,
                     list(plant.events.bump_stop_steps), list(plant.events.lift_off_steps),
                     compute_ns, cal.calibration_version if cal else None,
                     stats() if callable(stats) else {})


def result_metrics(res: SimResult) -> dict[str, Any]:
    """Ride metrics of a run (the JSON form of :func:`hil.analysis.ride.ride_metrics`)."""
    from hil.analysis.ride import dynamic_tire_load_ratio, ride_metrics

    s = res.series
    named = {k: s[k] for k in ("driver", "heave", "pitch", "roll", "lateral", "yaw")}
    named.update(travel=s["travel_m"], tire_deflection=s["tire_deflection_m"], force=s["force_N"])
    kw: dict[str, Any] = {}
    if res.config.scenario == "bump":
        kw = dict(t_s=res.t_s, settle_after_s=0.5, pulse_duration_s=0.4)
    m = ride_metrics(named, res.fs_hz, **kw)
    m["bump_stop_steps"] = res.bump_stop_steps
    m["lift_off_steps"] = res.lift_off_steps
    m["min_tire_load_N"] = float(s["tire_load_N"].min())
    m["dynamic_tire_load_ratio"] = dynamic_tire_load_ratio(s["tire_load_N"],
                                                           static_tire_loads(res))
    if "center_clipped_fraction" in res.controller_stats:
        m["center_clipped_fraction"] = res.controller_stats["center_clipped_fraction"]
    return m


def static_tire_loads(res: SimResult) -> FloatArray:
    """Static tire load per wheel (N, FR FL RR RL) of the run's simulated vehicle."""
    from plant_sim.vehicle import static_equilibrium

    return static_equilibrium(res.config.plant_params)[1]
