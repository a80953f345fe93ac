"""What every node derives from the run configuration: vehicle, speed, calibration, period."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from firmware_py.calibration import Calibration
from firmware_py.ecu.table import calibration_kind
from hil.rig import calibration
from hil.rig.calibration import control_period_ns
from hil.runtime.config import RunConfig
from plant_sim.loop import default_duration_s
from plant_sim.params import VehicleParams, load_params
from plant_sim.roads import Road, make_road


@dataclass(frozen=True)
class NodeSetup:
    """Vehicle parameters, road, calibration (None for passive) and control period (ns)."""

    params: VehicleParams
    road: Road
    calibration: Calibration | None
    period_ns: int

    @property
    def speed_m_s(self) -> float:
        return self.road.speed_m_s


def calibration_for(cfg: RunConfig, kind: str, params: VehicleParams) -> Calibration:
    """The configured (or shipped) calibration of ``kind``, checked against ``params``."""
    given = cfg.calibration_4wics if kind == "4wics" else cfg.calibration_centralized
    return calibration.calibration_for(kind, params, Path(given) if given else None)


def duration_s(cfg: RunConfig) -> float:
    """Run length: the configured duration (the scenario default only if unset)."""
    return cfg.duration_s if cfg.duration_s else default_duration_s(cfg.scenario)


def load_setup(cfg: RunConfig, kind: str | None = None) -> NodeSetup:
    """Everything a node needs; ``kind`` ``"4wics"``/``"centralized"`` loads that calibration,
    None the one of ``cfg.controller`` (none for passive)."""
    params = load_params(cfg.params_path)
    road = make_road(cfg.scenario, speed_kmh=cfg.speed_kmh, duration_s=duration_s(cfg),
                     seed=cfg.seed, params=params)
    want = kind if kind is not None else calibration_kind(cfg.controller)
    cal = calibration_for(cfg, want, params) if want else None
    period = control_period_ns(cal)
    return NodeSetup(params, road, cal, period)
