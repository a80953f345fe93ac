"""Design all controllers for a vehicle and write the versioned calibration files.

``fourwics design [--params FILE] [--out DIR]`` runs this; the shipped files in
``firmware_py/calibration/`` are its output for the ``paper`` parameter set.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import queue
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from design.central_preview import PreviewChainSettings, design_central_preview
from design.full_vehicle import CentralWeights, design_centralized, vehicle_closed_loop_radius
from design.preview import (
    CoupledLoop,
    LocalLoop,
    PreviewDesign,
    PreviewWeights,
    coupled_spectral_radius,
    design_preview,
    fit_taps,
    fitted_cost,
)
from design.quarter_car import LocalWeights, QuarterCar, design_hinf, design_lqg
from design.reference import ReferenceWeights, lateral_reference, lateral_reference_sigma
from design.riccati import RESIDUAL_LIMIT
from design.sampled import ControllerMatrices, FloatArray
from firmware_py.calibration import (
    CALIBRATION_DIR,
    DEFAULT_APPLY_DELAY_S,
    FORMAT,
    SCHEMA_VERSION,
)
from firmware_py.signals import WHEELS
from plant_sim.params import VehicleParams, fingerprint

# 2: preview feed-forward, step E, running bounds; 2.1: every Riccati equation solved by
# the residual-verified doubling solver, discrete H-infinity synthesis; 2.2: D_apply
# (apply_delay_s) and the input delay the models hold (design_input_delay_s); 2.3: every
# design for the delay it runs with (design_input_delay_s = apply_delay_s), for the
# sensors' noise, against the one cost (the feed-forward and the locals too), with its
# coupled closed loop checked
CALIBRATION_VERSION = "2.3.0"
TAP_MASS_STEP = 0.1  # relative body-mass step of the taps' mass slope
DESIGN_TIMEOUT_S = 600.0
# the largest spectral radius a shipped design's coupled closed loop may have (with its
# input delay and, for 4WICS, the step (c) compensation and step E): a margin below 1
COUPLED_RADIUS_LIMIT = 0.995


def with_mass(p: VehicleParams, m_c_kg: float) -> VehicleParams:
    """The vehicle with the sprung-mass estimate ``m_c_kg`` (inertias scaled with it)."""
    r = m_c_kg / p.m_c_kg
    return dataclasses.replace(p, m_c_kg=m_c_kg, I_x_kgm2=p.I_x_kgm2 * r,
                               I_y_kgm2=p.I_y_kgm2 * r, I_z_kgm2=p.I_z_kgm2 * r)


@dataclass(frozen=True)
class DesignSettings:
    """Everything the design depends on besides the vehicle (SI units)."""

    control_period_s: float = 0.02
    # D_apply: a command of cycle k takes effect at t_k + apply_delay_s (a whole number of
    # 1 ms plant ticks); every design models it (design_input_delay_s = apply_delay_s)
    apply_delay_s: float = DEFAULT_APPLY_DELAY_S
    design_speed_m_s: float = 60.0 / 3.6
    force_max_N: float = 3000.0
    force_rate_max_N_s: float = 200000.0
    front_strategy: str = "hinf"  # the paper: robust control at the front
    rear_strategy: str = "lqg"  # and LQG at the rear
    local: LocalWeights = field(default_factory=LocalWeights)
    local_front: LocalWeights | None = None  # front corners' weights (None: ``local``)
    # the one cost (and the full-vehicle noise model): the centralized designs' and the
    # 4WICS feed-forward's objective; the locals' cost is its quarter-car form
    central: CentralWeights = field(default_factory=CentralWeights)
    reference: ReferenceWeights = field(default_factory=ReferenceWeights)
    # step (c): the compensation's gain, or None: the one of ``comp_gains`` whose coupled car
    # (taps re-fitted for it) has the lowest one cost on the design road
    comp_gain: float | None = None
    comp_gains: tuple[float, ...] = (0.0, 0.1)
    comp_leak: float = 0.8
    comp_max_N: float = 500.0
    preview: PreviewWeights = field(default_factory=PreviewWeights)
    preview_lookahead_m: float = 0.0  # preview sensor range ahead of the front axle (paper: 0)
    bound_time_constant_s: float = 1.0  # running sigma of the 3-sigma bounds
    bound_floor_fraction: float = 0.1  # floor of each bound, as a fraction of its design sigma
    step_e_max_m_s2: float = 1.0  # bound of the step-E correction, per body channel (SI)
    preview_history: int = 128
    # the coupling force through the body that the decoupled quarter cars neglect (N): the
    # front H-infinity's disturbance and the rear LQG's Kalman process noise (std, held
    # per period); without it the rear filter trusts its quarter car and the delay-aware
    # rear LQG destabilises the coupled car
    coupling_force_N: float = 50.0
    # ship d(tap)/d(m_c) for the online rounds (two extra tap fits, about 10 s of design)
    tap_mass_slope: bool = True


def _lti(c: ControllerMatrices) -> dict[str, Any]:
    return {"A": c.A.tolist(), "B": c.B.tolist(), "C": c.C.tolist(), "D": c.D.tolist(),
            "dt_s": c.dt_s}


def riccati_check(residuals: dict[str, float]) -> dict[str, Any]:
    """The calibration's ``design_check``: every Riccati equation's relative residual
    (:func:`design.riccati.dare_residual`) and the worst, against the limit."""
    return {"riccati_solver": "structure-preserving doubling (design.riccati), scaled",
            "riccati_worst_relative_residual": max(residuals.values()),
            "riccati_residual_limit": RESIDUAL_LIMIT,
            "riccati_relative_residuals": dict(residuals)}


def coupled_check(kind: str, rho: float, s: DesignSettings, what: str) -> dict[str, Any]:
    """The coupled closed loop's entries of ``design_check``; RuntimeError when its
    spectral radius exceeds :data:`COUPLED_RADIUS_LIMIT` (the design is refused)."""
    if not rho <= COUPLED_RADIUS_LIMIT:
        raise RuntimeError(f"{kind}: the coupled closed loop ({what}) has spectral radius "
                           f"{rho:.4f}, above the limit {COUPLED_RADIUS_LIMIT:g} (input delay "
                           f"{s.apply_delay_s * 1e3:g} ms); change the weights")
    return {"coupled_closed_loop_spectral_radius": rho,
            "coupled_closed_loop": what,
            "coupled_radius_limit": COUPLED_RADIUS_LIMIT,
            "input_delay_s": s.apply_delay_s}


def _weighted_split(G: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted least-norm right inverse ``W G^T (G W G^T)^-1`` (forces proportional to mass)."""
    W = np.diag(weights)
    return W @ G.T @ np.linalg.inv(G @ W @ G.T)


def center_calibration(p: VehicleParams, s: DesignSettings, loops: list[LocalLoop]
                       ) -> tuple[dict[str, Any], PreviewDesign]:
    """Center calibration: feed-forward and step E designed on the coupled car with the
    four local loops (:func:`design.preview.design_preview`)."""
    Ad, Bd, Cd, Dd = lateral_reference(p, s.reference, s.design_speed_m_s, s.control_period_s)
    pd = design_preview(p, loops, s.preview, s.design_speed_m_s, s.control_period_s,
                        s.preview_lookahead_m, s.preview_history, cost=s.central,
                        delay_s=s.apply_delay_s)
    masses = np.array(p.decoupled_masses_kg)
    x = np.array(p.corner_x_m)
    y = np.array(p.corner_y_m)
    X = np.array(p.corner_long_m)
    Gy = np.vstack([np.ones(4), X])
    split_y = _weighted_split(Gy, masses) @ np.diag([p.m_c_kg, p.I_z_kgm2])
    Tz = np.vstack([np.ones(4), x, y]).T
    Ty = np.vstack([np.ones(4), X]).T
    sy = lateral_reference_sigma(p, s.reference, s.design_speed_m_s, s.control_period_s,
                                 s.preview.design_duration_s, s.preview.design_seed)
    sigma0 = [*pd.body_sigma, *sy]
    cal = {
        "lateral_reference": {"A": Ad.tolist(), "B": Bd.tolist(), "C": Cd.tolist(),
                              "D": Dd.tolist(), "dt_s": s.control_period_s},
        "preview": {"front_tau_s": pd.front_tau_s, "rear_tau_s": pd.rear_tau_s, **pd.taps,
                    "lookahead_m": s.preview_lookahead_m},
        "step_e": {"gain": pd.step_e_gain, "leak": pd.step_e_leak,
                   "max_m_s2": s.step_e_max_m_s2},
        "bounds": {"sigma0": sigma0, "floor": [s.bound_floor_fraction * v for v in sigma0],
                   "time_constant_s": s.bound_time_constant_s},
        "masses_kg": masses.tolist(),
        "corner_x_m": x.tolist(),
        "corner_y_m": y.tolist(),
        "corner_long_m": X.tolist(),
        "l_f_m": p.l_f_m, "l_r_m": p.l_r_m, "l_1_m": p.l_1_m, "l_2_m": p.l_2_m,
        "force_split_y": split_y.tolist(),
        "reverse_z": np.linalg.pinv(Tz).tolist(),
        "reverse_y": np.linalg.pinv(Ty).tolist(),
        "preview_history": s.preview_history,
        "design_check": {
            "design_road": f"ISO C at {s.design_speed_m_s * 3.6:.0f} km/h, seed "
                           f"{s.preview.design_seed}, {s.preview.design_duration_s:g} s",
            "rms_ratio_feedforward_vs_zero_targets": pd.design_cost_ratio,
            "rms_ratio_with_step_e_vs_zero_targets": pd.design_cost_ratio_step_e,
            "one_cost_per_s": pd.design_cost,
            "step_e_closed_loop_spectral_radius": pd.step_e_spectral_radius,
            "step_e_gains_tried": pd.step_e_tried,
            "feedforward_target_rms_m_s2": pd.target_rms_m_s2,
        },
    }
    return cal, pd


def _header(p: VehicleParams, s: DesignSettings, kind: str) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "kind": kind,
        "calibration_version": f"{kind}-{p.name}-{CALIBRATION_VERSION}",
        "vehicle_name": p.name,
        "vehicle_fingerprint": fingerprint(p),
        "control_period_s": s.control_period_s,
        "apply_delay_s": s.apply_delay_s,
        "design_input_delay_s": s.apply_delay_s,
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


def design_locals(p: VehicleParams, s: DesignSettings
                  ) -> tuple[dict[str, Any], list[ControllerMatrices], dict[str, float]]:
    """The four local layers: calibration entries, controllers, Riccati residuals."""
    local: dict[str, Any] = {}
    ctrls: list[ControllerMatrices] = []
    residuals: dict[str, float] = {}
    for i, wheel in enumerate(WHEELS):
        qc = QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                        p.k_u_N_m[i])
        strategy = s.front_strategy if i < 2 else s.rear_strategy
        entry: dict[str, Any] = {"strategy": strategy}
        lw = s.local_front if (i < 2 and s.local_front is not None) else s.local
        if strategy == "hinf":
            ctrl, gamma = design_hinf(qc, lw, s.control_period_s, s.coupling_force_N,
                                      delay_s=s.apply_delay_s)
            entry["gamma"] = gamma
        elif strategy == "lqg":
            ctrl = design_lqg(qc, lw, s.control_period_s, s.apply_delay_s, s.coupling_force_N)
        else:
            raise ValueError(f"unknown local strategy {strategy!r}")
        entry.update(controller=_lti(ctrl),
                     closed_loop_spectral_radius=ctrl.closed_loop_spectral_radius,
                     sprung_mass_kg=qc.m_s_kg)
        local[wheel] = entry
        ctrls.append(ctrl)
        residuals.update({f"{wheel}.{name}": r for name, r in ctrl.residuals})
    return local, ctrls, residuals


def local_loops(p: VehicleParams, s: DesignSettings, ctrls: list[ControllerMatrices],
                comp_gain: float | None = None) -> list[LocalLoop]:
    """The four local layers as the coupled-car design simulates them, with the step (c)
    gain ``comp_gain`` (default: the settings', 0 when it is still to be chosen)."""
    gain = comp_gain if comp_gain is not None else (s.comp_gain or 0.0)
    return [LocalLoop(c, p.decoupled_masses_kg[i], gain, s.comp_leak)
            for i, c in enumerate(ctrls)]


def step_c_gain(p: VehicleParams, s: DesignSettings, ctrls: list[ControllerMatrices]
                ) -> tuple[float, dict[str, float]]:
    """The step (c) gain: the settings' ``comp_gain``, or the one of ``comp_gains`` with
    the lowest one cost per second on the design road (the taps re-fitted for each, the
    coupled loop within :data:`COUPLED_RADIUS_LIMIT`); and the cost of each gain tried."""
    if s.comp_gain is not None:
        return s.comp_gain, {}
    tried: dict[str, float] = {}
    best, best_cost = None, np.inf
    for g in s.comp_gains:
        loops = local_loops(p, s, ctrls, g)
        coupled = CoupledLoop(p, loops, s.control_period_s, s.preview.plant_dt_s,
                              s.local.road_leak_1_s, s.apply_delay_s)
        if coupled_spectral_radius(coupled, 0.0, s.preview.step_e_leak) > COUPLED_RADIUS_LIMIT:
            continue
        c = fitted_cost(p, loops, s.preview, s.design_speed_m_s, s.control_period_s,
                        s.preview_lookahead_m, s.preview_history, cost=s.central,
                        delay_s=s.apply_delay_s)
        tried[f"{g:g}"] = c
        if c < best_cost:
            best, best_cost = g, c
    if best is None:
        raise RuntimeError("no step (c) gain keeps the coupled closed loop within the limit")
    return best, tried


def tap_mass_slope(p: VehicleParams, s: DesignSettings) -> dict[str, list[float]]:
    """d(tap)/d(m_c) per kg: the taps re-fitted with the locals redesigned at ``m_c (1 -/+
    TAP_MASS_STEP)``, central difference. An online redesign round updates the taps with
    it (:func:`design.rounds.center_round`): a refit is a 30 s simulation of the coupled
    car with one column per tap, about 1e9 flops."""
    fits = []
    for sign in (-1.0, 1.0):
        pm = with_mass(p, p.m_c_kg * (1.0 + sign * TAP_MASS_STEP))
        _, ctrls, _ = design_locals(pm, s)
        fits.append(fit_taps(pm, local_loops(pm, s, ctrls), s.preview, s.design_speed_m_s,
                             s.control_period_s, s.preview_lookahead_m, s.preview_history,
                             cost=s.central, delay_s=s.apply_delay_s))
    dm = 2.0 * TAP_MASS_STEP * p.m_c_kg
    return {k: [(b - a) / dm for a, b in zip(fits[0][k], fits[1][k], strict=True)]
            for k in fits[0]}


def design_4wics(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    local, ctrls, residuals = design_locals(p, s)
    gain, gains_tried = step_c_gain(p, s, ctrls)
    s = dataclasses.replace(s, comp_gain=gain)
    cal = _header(p, s, "4wics")
    for entry in local.values():
        entry.update(comp_gain=gain, comp_leak=s.comp_leak, comp_max_N=s.comp_max_N)
    loops = local_loops(p, s, ctrls)
    coupled = CoupledLoop(p, loops, s.control_period_s, s.preview.plant_dt_s,
                          s.local.road_leak_1_s, s.apply_delay_s)
    rho = coupled_spectral_radius(coupled, 0.0, s.preview.step_e_leak)
    if rho >= 1.0:
        raise RuntimeError(f"the four local layers destabilise the full vehicle "
                           f"(spectral radius {rho:.4f}); change the local weights")
    cal["local"] = local
    cal["full_vehicle_closed_loop_spectral_radius"] = rho
    center, pd = center_calibration(p, s, loops)
    if pd.step_e_spectral_radius >= 1.0:
        raise RuntimeError(f"the step-E loop destabilises the coupled car (spectral radius "
                           f"{pd.step_e_spectral_radius:.4f})")
    if s.tap_mass_slope:
        center["preview"]["taps_mass_kg"] = p.m_c_kg
        center["preview"]["taps_per_kg"] = tap_mass_slope(p, s)
    center["design_check"]["step_c_gains_tried"] = gains_tried
    cal["center"] = center
    cal["design_check"] = {**riccati_check(residuals), **coupled_check(
        "4wics", max(rho, pd.step_e_spectral_radius), s,
        "full vehicle, 1 ms, four locals with step (c) compensation and step E")}
    return cal


def design_central(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    cal = _header(p, s, "centralized")
    ctrl = design_centralized(p, s.central, s.control_period_s, s.apply_delay_s)
    cal["centralized"] = _lti(ctrl)
    cal["closed_loop_spectral_radius"] = ctrl.closed_loop_spectral_radius
    rho = vehicle_closed_loop_radius(p, s.central, ctrl, s.control_period_s, s.apply_delay_s)
    cal["design_check"] = {**riccati_check(dict(ctrl.residuals)), **coupled_check(
        "centralized", rho, s, "full vehicle without the road states")}
    return cal


def design_central_with_preview(p: VehicleParams, s: DesignSettings,
                                c: PreviewChainSettings | None = None) -> dict[str, Any]:
    """The ``centralized-preview`` calibration: the centralized LQG's cost and measurements
    plus the road 4WICS's center gets (:mod:`design.central_preview`)."""
    c = c or PreviewChainSettings()
    cal = _header(p, s, "centralized-preview")
    cal["design_preview_chain"] = asdict(c)
    d = design_central_preview(p, s.central, s.control_period_s, s.design_speed_m_s,
                               s.preview_lookahead_m, c, s.apply_delay_s)
    cal["centralized_preview"] = {
        "controller": _lti(d.ctrl), "n_front": d.n_front, "n_rear": d.n_rear,
        "lookahead_m": s.preview_lookahead_m, "wheelbase_m": p.wheelbase_m,
        "preview_history": s.preview_history, "preview_gains_N_m": d.preview_gains.tolist()}
    cal["closed_loop_spectral_radius"] = d.ctrl.closed_loop_spectral_radius
    cal["lq_closed_loop_spectral_radius"] = d.lq_spectral_radius
    cal["design_check"] = {**riccati_check(dict(d.ctrl.residuals)), **coupled_check(
        "centralized-preview", d.ctrl.closed_loop_spectral_radius, s,
        "full vehicle without the road states, preview inputs zero")}
    return cal


BLAS_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _design_all(p: VehicleParams, s: DesignSettings, results: Any) -> None:
    """Child of :func:`design_calibrations`: every design, or the error's text."""
    try:
        results.put(("ok", (design_4wics(p, s), design_central(p, s),
                            design_central_with_preview(p, s))))
    except RuntimeError as exc:
        results.put(("error", str(exc)))


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Processes spawned inside inherit one-thread BLAS settings (the environment is
    restored after)."""
    old = {k: os.environ.get(k) for k in BLAS_THREAD_ENV}
    os.environ.update({k: "1" for k in BLAS_THREAD_ENV})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def design_calibrations(p: VehicleParams, s: DesignSettings
                        ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(4wics, centralized, centralized-preview)`` calibrations, designed in a fresh
    process whose BLAS runs one thread.

    Why a process: multithreaded BLAS splits sums by the machine's core count, and the
    preview taps (a least-squares fit with a condition number of about 1e4) move by about
    1e-11 relative with the summation order, which is more than a reproduction to 1e-9
    allows. One thread makes the result the same on machines with any number of cores
    (OpenBLAS reads the setting when it loads, so it cannot be changed in this process
    once numpy is imported).
    """
    ctx: Any = mp.get_context("spawn")
    with single_thread_blas():
        q = ctx.Queue()
        proc = ctx.Process(target=_design_all, args=(p, s, q), daemon=True)
        proc.start()
        deadline = time.monotonic() + DESIGN_TIMEOUT_S
        while True:
            try:
                status, result = q.get(timeout=1.0)
                break
            except queue.Empty:
                if not proc.is_alive() and q.empty():  # it died without an answer
                    raise RuntimeError(f"the design process ended without a result (exit "
                                       f"code {proc.exitcode})") from None
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the design process gave no result in "
                                       f"{DESIGN_TIMEOUT_S:g} s") from None
        proc.join(DESIGN_TIMEOUT_S)
    if status != "ok":
        raise RuntimeError(result)
    return result


def write_calibrations(p: VehicleParams, out_dir: Path = CALIBRATION_DIR,
                       s: DesignSettings | None = None) -> list[Path]:
    """Design every controller kind (:func:`design_calibrations`) and write ``4wics.json``,
    ``centralized.json`` and ``centralized-preview.json``."""
    s = s or DesignSettings()
    cals = design_calibrations(p, s)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, cal in zip(("4wics", "centralized", "centralized-preview"), cals, strict=True):
        path = out_dir / f"{kind}.json"
        path.write_text(json.dumps(cal, indent=1) + "\n")
        paths.append(path)
    return paths
