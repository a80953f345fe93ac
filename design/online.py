"""Online redesign (paper Sect. 4.3): the problems the portable rounds solve, and what the
rounds leave out.

The paper times rounds in which every layer computes its model and its control law for a
new sprung-mass estimate, and credits 4WICS's saving to the smaller models. The rounds
themselves are :mod:`design.rounds` (portable Python on :mod:`firmware_py.riccati`, the
same solver for both architectures, runnable in MicroPython). This module makes their
mass-independent inputs as plain data (``*_problem``, JSON-able), the mass sweep, and
:func:`stale_taps_ablation`: what keeping the design's preview taps costs when the mass
changes (the taps are a least-squares fit on a simulated design road, far more
arithmetic than every Riccati equation of a round together).
"""

from __future__ import annotations

import gc
import math
from typing import Any

import numpy as np

from design.calibrate import DesignSettings, with_mass
from design.quarter_car import GAMMA_MARGIN, GAMMA_PER_DECADE, LocalWeights, QuarterCar
from design.sampled import ControllerMatrices
from plant_sim.params import GRAVITY_M_S2, VehicleParams
from plant_sim.vehicle import (
    IDX_PHI,
    IDX_THETA,
    IDX_ZC,
    IDX_ZP,
    IDX_ZU,
    N_DOF,
    linear_vertical_model,
)


def mass_estimates(p: VehicleParams, rounds: int, spread: float = 0.2) -> list[float]:
    """The sprung-mass estimate of each round: a slow sweep of +/- ``spread`` around m_c."""
    return [p.m_c_kg * (1.0 + spread * math.sin(2.0 * math.pi * k / max(rounds, 1)))
            for k in range(rounds)]


def quarter_cars(p: VehicleParams) -> list[QuarterCar]:
    return [QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                       p.k_u_N_m[i]) for i in range(4)]


def local_weights(s: DesignSettings, wheel: int) -> LocalWeights:
    return s.local_front if (wheel < 2 and s.local_front is not None) else s.local


def local_problem(p: VehicleParams, s: DesignSettings, wheel: int) -> dict[str, Any]:
    """Corner ``wheel``'s mass-independent data for :func:`design.rounds.local_round`."""
    w = local_weights(s, wheel)
    strategy = s.front_strategy if wheel < 2 else s.rear_strategy
    return {"strategy": strategy, "dt_s": s.control_period_s, "m_u_kg": p.m_u_kg[wheel],
            "k_m_N_m": p.k_m_N_m[wheel], "c_m_Ns_m": p.c_m_Ns_m[wheel],
            "k_u_N_m": p.k_u_N_m[wheel], "leak_1_s": w.road_leak_1_s,
            "ref_markov": w.ref_markov, "q_acc": w.q_acc, "q_travel": w.q_travel,
            "q_tire": w.q_tire, "r_force": w.r_force,
            "road_intensity_m2_s": w.road_intensity_m2_s, "ref_noise_m_s2": w.ref_noise_m_s2,
            "meas_noise_var": w.meas_noise_var(), "delay_s": s.apply_delay_s,
            "coupling_force_N": s.coupling_force_N, "gamma_margin": GAMMA_MARGIN,
            "gamma_per_decade": GAMMA_PER_DECADE}


def center_problem(p: VehicleParams, s: DesignSettings,
                   preview: dict[str, Any] | None = None) -> dict[str, Any]:
    """The center's mass-independent data for :func:`design.rounds.center_round`;
    ``preview`` is a calibration's ``center.preview`` (taps and their mass slope)."""
    m = linear_vertical_model(p)
    denom = p.wheelbase_m * p.track_m
    fractions = [p.l_r_m * p.l_2_m / denom, p.l_r_m * p.l_1_m / denom,
                 p.l_f_m * p.l_2_m / denom, p.l_f_m * p.l_1_m / denom]
    weights = [-GRAVITY_M_S2, 0.0, 0.0, *(-GRAVITY_M_S2 * mu for mu in p.m_u_kg),
               -GRAVITY_M_S2 * p.m_p_kg]
    return {"m_c_kg": p.m_c_kg, "I_z_kgm2": p.I_z_kgm2, "mass_fractions": fractions,
            "corner_long_m": list(p.corner_long_m), "K": m.K.tolist(),
            "weights_per_mass": weights, "k_u_N_m": list(p.k_u_N_m), "idx_zu": list(IDX_ZU),
            "bcd": p.tire.B * p.tire.C * p.tire.D, "speed_m_s": s.design_speed_m_s,
            "dt_s": s.control_period_s, "preview": preview}


def centralized_problem(p: VehicleParams, s: DesignSettings) -> dict[str, Any]:
    """The full vehicle's mass-independent data for :func:`design.rounds.centralized_round`."""
    m = linear_vertical_model(p)
    w = s.central
    return {"n_dof": N_DOF, "m_c_kg": p.m_c_kg, "I_x_kgm2": p.I_x_kgm2, "I_y_kgm2": p.I_y_kgm2,
            "other_masses_kg": [*p.m_u_kg, p.m_p_kg], "K": m.K.tolist(), "C": m.C.tolist(),
            "S_wheel": m.S_wheel.tolist(), "S_susp": m.S_susp.tolist(),
            "k_u_N_m": list(p.k_u_N_m), "leak_1_s": w.road_leak_1_s,
            "corner_rows": m.corner_rows.tolist(), "travel_rows": m.travel_rows.tolist(),
            "idx_zu": list(IDX_ZU), "idx_body": [IDX_ZC, IDX_THETA, IDX_PHI, IDX_ZP],
            "idx_cost": [IDX_ZP, IDX_ZC, IDX_THETA, IDX_PHI],
            "q_body": [w.q_driver, w.q_heave, w.q_pitch, w.q_roll], "q_travel": w.q_travel,
            "q_tire": w.q_tire, "r_force": w.r_force,
            "road_intensity_m2_s": w.road_intensity_m2_s,
            "meas_noise_var": w.meas_noise_var(), "filter_decay": w.filter_decay,
            "dt_s": s.control_period_s, "delay_s": s.apply_delay_s}


def gamma_index(gamma: float, margin: float = GAMMA_MARGIN,
                per_decade: int = GAMMA_PER_DECADE) -> int:
    """The grid index of a design's optimal level (``gamma = margin * 10^(j / per_decade)``)."""
    return int(round(math.log10(gamma / margin) * per_decade))


def stale_taps_ablation(p: VehicleParams, s: DesignSettings, scales: tuple[float, ...] = (
        0.8, 1.2), seed: int = 0, duration_s: float = 30.0) -> dict[str, Any]:
    """What keeping the nominal preview taps costs when the body mass is ``scale * m_c``,
    and what the round's linear schedule (``taps_per_kg``) costs.

    For each scale: the four locals redesigned for that mass (what a round does), then the
    ride on an evaluation road (ISO C at the design speed, ``seed``, not the design seed)
    with the taps re-fitted for that mass (``fourwics design`` for that vehicle), the
    nominal taps (stale) and the scheduled taps. Returns per scale the design cost (the
    tap fit's objective: driver, heave, pitch, roll and weighted tire-load RMS ratios
    squared, summed) and every RMS ratio, for each tap set, and the relative increase of
    stale and scheduled over the refit.
    """
    from design.calibrate import design_4wics
    from design.preview import LocalLoop, evaluate_taps
    from design.rounds import center_round

    nominal = design_4wics(p, s)["center"]["preview"]
    cp = center_problem(p, s, nominal)
    out: dict[str, Any] = {"road": f"ISO C at {s.design_speed_m_s * 3.6:.0f} km/h, seed "
                                   f"{seed}, {duration_s:g} s", "scales": {}}
    for scale in scales:
        pm = with_mass(p, p.m_c_kg * scale)
        cal = design_4wics(pm, s)
        loops = []
        for i, wheel in enumerate(("FR", "FL", "RR", "RL")):
            c = cal["local"][wheel]["controller"]
            ctrl = ControllerMatrices(np.array(c["A"]), np.array(c["B"]), np.array(c["C"]),
                                      np.array(c["D"]), c["dt_s"], 0.0)
            e = cal["local"][wheel]
            loops.append(LocalLoop(ctrl, pm.decoupled_masses_kg[i], e["comp_gain"],
                                   e["comp_leak"]))
        refit = cal["center"]["preview"]
        scheduled = center_round(cp, pm.m_c_kg)["taps"]
        fresh, stale, sched = evaluate_taps(
            pm, loops, s.preview, s.design_speed_m_s, s.control_period_s,
            s.preview_lookahead_m, s.preview_history, [refit, nominal, scheduled], seed,
            duration_s, cost=s.central, delay_s=s.apply_delay_s)
        out["scales"][f"{scale:g}"] = {
            "m_c_kg": pm.m_c_kg, "refit": fresh, "stale": stale, "scheduled": sched,
            "stale_relative_increase": {k: stale[k] / fresh[k] - 1.0 for k in fresh},
            "scheduled_relative_increase": {k: sched[k] / fresh[k] - 1.0 for k in fresh}}
    return out


def numpy_rounds(p: VehicleParams, s: DesignSettings, m_cs: list[float], gamma_index_start: int,
                 clock: Any) -> list[dict[str, Any]]:
    """The same rounds with the design's numpy/scipy/python-control code (each layer timed on
    its own with ``clock()``, ns): what the paper's comparison looks like on a desktop with
    library calls whose fixed cost dominates small matrices."""
    from design.full_vehicle import design_centralized
    from design.quarter_car import design_lqg, hinf_plant
    from design.reference import lateral_reference
    from design.riccati import gamma_grid, hinf_controller, hinf_optimal_gamma

    state = [gamma_index_start, gamma_index_start]
    out = []
    for m_c in m_cs:
        pm = with_mass(p, m_c)
        row: dict[str, Any] = {}
        gc.collect()
        t0 = clock()
        masses = np.array(pm.decoupled_masses_kg)
        G = np.vstack([np.ones(4), pm.corner_long_m])
        W = np.diag(masses)
        W @ G.T @ np.linalg.inv(G @ W @ G.T) @ np.diag([pm.m_c_kg, pm.I_z_kgm2])
        lateral_reference(pm, s.reference, s.design_speed_m_s, s.control_period_s)
        row["center"] = [clock() - t0, 0]
        loc = []
        for i, qc in enumerate(quarter_cars(pm)):
            w = local_weights(s, i)
            gc.collect()
            t0 = clock()
            if i < 2:
                plant = hinf_plant(qc, w, s.control_period_s, s.coupling_force_N,
                                   s.apply_delay_s)
                state[i], tests = hinf_optimal_gamma(plant, GAMMA_PER_DECADE, state[i])
                hinf_controller(plant, GAMMA_MARGIN * gamma_grid(state[i], GAMMA_PER_DECADE))
            else:
                tests = 0
                design_lqg(qc, w, s.control_period_s, s.apply_delay_s, s.coupling_force_N)
            loc.append([clock() - t0, 0, tests])
        row["locals"] = loc
        gc.collect()
        t0 = clock()
        design_centralized(pm, s.central, s.control_period_s, s.apply_delay_s)
        row["centralized"] = [clock() - t0, 0]
        out.append(row)
    return out
