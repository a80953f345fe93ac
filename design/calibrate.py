"""Design all controllers for a vehicle and write the versioned calibration files.

``fourwics design [--params FILE] [--out DIR]`` runs this; the shipped files in
``firmware_py/calibration/`` are its output for the ``paper`` parameter set.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from design.full_vehicle import (
    CentralWeights,
    decentralized_closed_loop_radius,
    design_centralized,
)
from design.quarter_car import LocalWeights, QuarterCar, design_hinf, design_lqg
from design.reference import ReferenceWeights, discrete_reference
from design.sampled import ControllerMatrices, FloatArray
from firmware_py.calibration import CALIBRATION_DIR, FORMAT, SCHEMA_VERSION
from firmware_py.signals import WHEELS
from plant_sim.params import VehicleParams, fingerprint

CALIBRATION_VERSION = "1.0.0"


@dataclass(frozen=True)
class DesignSettings:
    """Everything the design depends on besides the vehicle (SI units)."""

    control_period_s: float = 0.02
    design_speed_m_s: float = 60.0 / 3.6
    force_max_N: float = 3000.0
    force_rate_max_N_s: float = 200000.0
    front_strategy: str = "hinf"  # the paper: robust control at the front
    rear_strategy: str = "lqg"  # and LQG at the rear
    local: LocalWeights = field(default_factory=LocalWeights)
    central: CentralWeights = field(default_factory=CentralWeights)
    reference: ReferenceWeights = field(default_factory=ReferenceWeights)
    comp_gain: float = 0.1
    comp_leak: float = 0.8
    comp_max_N: float = 500.0
    bound_floor: tuple[float, ...] = (2.0, 1.0, 1.0, 1.0, 1.0)
    preview_history: int = 128
    coupling_force_N: float = 50.0


def _lti(c: ControllerMatrices) -> dict[str, Any]:
    return {"A": c.A.tolist(), "B": c.B.tolist(), "C": c.C.tolist(), "D": c.D.tolist(),
            "dt_s": c.dt_s}


def _weighted_split(G: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted least-norm right inverse ``W G^T (G W G^T)^-1`` (forces proportional to mass)."""
    W = np.diag(weights)
    return W @ G.T @ np.linalg.inv(G @ W @ G.T)


def center_calibration(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    Ad, Bd, Cd, Dd = discrete_reference(p, s.reference, s.design_speed_m_s, s.control_period_s)
    masses = np.array(p.decoupled_masses_kg)
    x = np.array(p.corner_x_m)
    y = np.array(p.corner_y_m)
    X = np.array(p.corner_long_m)
    # Eqs. 1, 3, 4 with F_p = m_p * seat acceleration (the stiff seat moves with the body):
    # G_z F = [m_c z'' + F_p, I_y theta'' - x_seat F_p, I_x phi'' - y_seat F_p]
    Gz = np.vstack([np.ones(4), x, y])
    seat = np.array([1.0, p.seat_x_m, p.seat_y_m])
    Mb = np.diag([p.m_c_kg, p.I_y_kgm2, p.I_x_kgm2]) + p.m_p_kg * np.outer(seat, seat)
    split_z = _weighted_split(Gz, masses) @ Mb
    Gy = np.vstack([np.ones(4), X])
    split_y = _weighted_split(Gy, masses) @ np.diag([p.m_c_kg, p.I_z_kgm2])
    Tz = np.vstack([np.ones(4), x, y]).T
    Ty = np.vstack([np.ones(4), X]).T
    return {
        "reference": {"A": Ad.tolist(), "B": Bd.tolist(), "C": Cd.tolist(), "D": Dd.tolist(),
                      "dt_s": s.control_period_s},
        "masses_kg": masses.tolist(),
        "corner_x_m": x.tolist(),
        "corner_y_m": y.tolist(),
        "corner_long_m": X.tolist(),
        "l_f_m": p.l_f_m, "l_r_m": p.l_r_m, "l_1_m": p.l_1_m, "l_2_m": p.l_2_m,
        "force_split_z": split_z.tolist(),
        "force_split_y": split_y.tolist(),
        "reverse_z": np.linalg.pinv(Tz).tolist(),
        "reverse_y": np.linalg.pinv(Ty).tolist(),
        "bound_floor": list(s.bound_floor),
        "preview_history": s.preview_history,
    }


def _header(p: VehicleParams, s: DesignSettings, kind: str) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "kind": kind,
        "calibration_version": f"{kind}-{p.name}-{CALIBRATION_VERSION}",
        "vehicle_name": p.name,
        "vehicle_fingerprint": fingerprint(p),
        "control_period_s": s.control_period_s,
        "design_speed_m_s": s.design_speed_m_s,
        "limits": {"force_max_N": s.force_max_N, "force_rate_max_N_s": s.force_rate_max_N_s},
        "design": _jsonable(asdict(s)),
    }


def _jsonable(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_jsonable(v) for v in d]
    return d


def design_4wics(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    cal = _header(p, s, "4wics")
    cal["center"] = center_calibration(p, s)
    local: dict[str, Any] = {}
    ctrls: list[ControllerMatrices] = []
    for i, wheel in enumerate(WHEELS):
        qc = QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                        p.k_u_N_m[i])
        strategy = s.front_strategy if i < 2 else s.rear_strategy
        entry: dict[str, Any] = {"strategy": strategy}
        if strategy == "hinf":
            ctrl, gamma = design_hinf(qc, s.local, s.control_period_s, s.coupling_force_N)
            entry["gamma"] = gamma
        elif strategy == "lqg":
            ctrl = design_lqg(qc, s.local, s.control_period_s)
        else:
            raise ValueError(f"unknown local strategy {strategy!r}")
        entry.update(controller=_lti(ctrl),
                     closed_loop_spectral_radius=ctrl.closed_loop_spectral_radius,
                     sprung_mass_kg=qc.m_s_kg, comp_gain=s.comp_gain, comp_leak=s.comp_leak,
                     comp_max_N=s.comp_max_N)
        local[wheel] = entry
        ctrls.append(ctrl)
    rho = decentralized_closed_loop_radius(p, ctrls, s.control_period_s, s.local.road_leak_1_s)
    if rho >= 1.0:
        raise RuntimeError(f"the four local layers destabilise the full vehicle "
                           f"(spectral radius {rho:.4f}); change the local weights")
    cal["local"] = local
    cal["full_vehicle_closed_loop_spectral_radius"] = rho
    return cal


def design_central(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    cal = _header(p, s, "centralized")
    ctrl = design_centralized(p, s.central, s.control_period_s)
    cal["centralized"] = _lti(ctrl)
    cal["closed_loop_spectral_radius"] = ctrl.closed_loop_spectral_radius
    return cal


def write_calibrations(p: VehicleParams, out_dir: Path = CALIBRATION_DIR,
                       s: DesignSettings | None = None) -> list[Path]:
    """Design both controller kinds and write ``4wics.json`` and ``centralized.json``."""
    s = s or DesignSettings()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, cal in (("4wics", design_4wics(p, s)), ("centralized", design_central(p, s))):
        path = out_dir / f"{kind}.json"
        path.write_text(json.dumps(cal, indent=1) + "\n")
        paths.append(path)
    return paths
