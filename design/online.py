"""Online redesign rounds (paper Sect. 4.3): each layer re-derives its models and gains.

The paper times rounds in which every layer computes its model and its control law, and
credits 4WICS's saving to the smaller models. Here one round, for a new sprung-mass
estimate ``m_c``, is:

* **center** (:func:`center_round`): the decoupled quarter masses ``m_ci`` (Eqs. 22-25),
  the weighted least-norm force split (vertical and lateral) and the reference model of
  the body, discretised (ZOH, matrix exponential);
* **local** (:func:`local_round`): the 2-DOF quarter car with its ``m_ci``, discretised,
  and its Riccati solutions: LQG (control and filter DAREs) at the rear, H-infinity at a
  fixed gamma at the front (the two game-theoretic DAREs, the disturbance channel
  entering with ``-gamma^2``);
* **centralized** (:func:`centralized_round`): the same LQG work on the full 20-state
  model with 20 measurements.

numpy/scipy only, no python-control (its per-call overhead is not the algorithm's cost);
this is design-side code and never runs in ``firmware_py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from design.full_vehicle import CentralWeights, performance_outputs
from design.full_vehicle import continuous_model as full_model
from design.full_vehicle import measurement_model as full_measurements
from design.quarter_car import LocalWeights, QuarterCar, measurement_model
from design.quarter_car import continuous_model as quarter_model
from design.reference import ReferenceWeights, reference_model
from design.sampled import FloatArray
from plant_sim.params import VehicleParams
from plant_sim.vehicle import discretize

HINF_GAMMA = 100.0  # fixed gamma of the online H-infinity rounds (the design margin is 1.5x
# the optimum; online the paper fixes the level, so one value that is feasible over the
# mass range is used)


def with_mass(p: VehicleParams, m_c_kg: float) -> VehicleParams:
    """The vehicle with the sprung-mass estimate ``m_c_kg`` (inertias scaled with it)."""
    s = m_c_kg / p.m_c_kg
    return dataclasses.replace(p, m_c_kg=m_c_kg, I_x_kgm2=p.I_x_kgm2 * s,
                               I_y_kgm2=p.I_y_kgm2 * s, I_z_kgm2=p.I_z_kgm2 * s)


@dataclass(frozen=True)
class CenterRound:
    masses_kg: FloatArray
    split_z: FloatArray
    split_y: FloatArray
    reference_Ad: FloatArray
    reference_Bd: FloatArray


def center_round(p: VehicleParams, dt_s: float, rw: ReferenceWeights, speed_m_s: float
                 ) -> CenterRound:
    masses = np.array(p.decoupled_masses_kg)
    W = np.diag(masses)
    Gz = np.vstack([np.ones(4), p.corner_x_m, p.corner_y_m])
    Gy = np.vstack([np.ones(4), p.corner_long_m])
    split_z = W @ Gz.T @ np.linalg.inv(Gz @ W @ Gz.T) @ np.diag(
        [p.m_c_kg, p.I_y_kgm2, p.I_x_kgm2])
    split_y = W @ Gy.T @ np.linalg.inv(Gy @ W @ Gy.T) @ np.diag([p.m_c_kg, p.I_z_kgm2])
    A, B, _, _ = reference_model(p, rw, speed_m_s)
    Ad, Bd = discretize(A, B, dt_s)
    return CenterRound(masses, split_z, split_y, Ad, Bd)


def _lq_weights(A: FloatArray, B: FloatArray, Cz: FloatArray, Dz: FloatArray, dt_s: float,
                r_force: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    Q = Cz.T @ Cz * dt_s
    R = (Dz.T @ Dz + r_force * np.eye(B.shape[1])) * dt_s
    N = Cz.T @ Dz * dt_s
    return Q, R, N


def local_round(qc: QuarterCar, w: LocalWeights, dt_s: float, strategy: str
                ) -> tuple[FloatArray, FloatArray]:
    """One local's model, discretisation and Riccati solutions; returns its gains."""
    A, B, G = quarter_model(qc, w.road_leak_1_s)
    Ad, BG = discretize(A, np.hstack([B, G]), dt_s)
    Bd, Gd = BG[:, :1], BG[:, 1:]
    Ad[5, 5] = w.ref_markov
    Cz = np.zeros((3, 6))
    Dz = np.zeros((3, 1))
    qa = math.sqrt(w.q_acc)
    Cz[0] = A[1] * qa
    Cz[0, 5] = -qa
    Dz[0] = B[1] * qa
    Cz[1, 0], Cz[1, 2] = math.sqrt(w.q_travel), -math.sqrt(w.q_travel)
    Cz[2, 2], Cz[2, 4] = math.sqrt(w.q_tire), -math.sqrt(w.q_tire)
    Q, R, N = _lq_weights(A, B, Cz, Dz, dt_s, w.r_force)
    Cy, _ = measurement_model(qc, w.road_leak_1_s)
    Qn = Gd @ Gd.T * w.road_intensity_m2_s + 1e-10 * np.eye(6)
    Qn[5, 5] += w.ref_noise_m_s2**2
    Rn = np.diag([w.acc_noise_m_s2**2, (4 * w.acc_noise_m_s2) ** 2, w.defl_noise_m**2,
                  w.rate_noise_m_s**2, w.ref_meas_noise_m_s2**2])
    if strategy == "lqg":
        P = solve_discrete_are(Ad, Bd, Q, R, s=N)
        K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad + N.T)
        S = solve_discrete_are(Ad.T, Cy.T, Qn, Rn)
        L = S @ Cy.T @ np.linalg.inv(Cy @ S @ Cy.T + Rn)
        return K, L
    if strategy == "hinf":
        # game DAREs: the road/coupling disturbance enters with -gamma^2 in the weighting
        Bw = np.hstack([Gd, np.zeros((6, 1))])
        Bw[1, 1] = dt_s / qc.m_s_kg * 50.0  # a 50 N coupling force on the sprung mass
        g2 = HINF_GAMMA**2
        Bx = np.hstack([Bd, Bw])
        Rx = np.zeros((3, 3))
        Rx[0, 0] = R[0, 0]
        Rx[1:, 1:] = -g2 * np.eye(2) * dt_s
        Nx = np.hstack([N, np.zeros((6, 2))])
        X = solve_discrete_are(Ad, Bx, Q, Rx, s=Nx)
        K = np.linalg.solve(Rx + Bx.T @ X @ Bx, Bx.T @ X @ Ad + Nx.T)[:1]
        Cyz = np.vstack([Cy, Cz])
        Ry = np.zeros((Cyz.shape[0], Cyz.shape[0]))
        Ry[:5, :5] = Rn
        Ry[5:, 5:] = -g2 * np.eye(3)
        Y = solve_discrete_are(Ad.T, Cyz.T, Qn, Ry)
        L = Y @ Cy.T @ np.linalg.inv(Cy @ Y @ Cy.T + Rn)
        return K, L
    raise ValueError(f"unknown local strategy {strategy!r}")


def centralized_round(p: VehicleParams, w: CentralWeights, dt_s: float
                      ) -> tuple[FloatArray, FloatArray]:
    """The full vehicle's model, discretisation and LQG Riccati solutions."""
    A, B, G, Aq, Bq = full_model(p, w.road_leak_1_s)
    n = A.shape[0]
    Ad, BG = discretize(A, np.hstack([B, G]), dt_s)
    Bd, Gd = BG[:, :4], BG[:, 4:]
    Cz, Dz = performance_outputs(p, w, Aq, Bq)
    Q, R, N = _lq_weights(A, B, Cz, Dz, dt_s, w.r_force)
    P = solve_discrete_are(Ad, Bd, Q, R, s=N)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad + N.T)
    Cy, _ = full_measurements(p, w.road_leak_1_s)
    Qn = Gd @ Gd.T * w.road_intensity_m2_s + 1e-10 * np.eye(n)
    per_wheel = [w.acc_noise_m_s2**2, (4 * w.acc_noise_m_s2) ** 2, w.defl_noise_m**2,
                 w.rate_noise_m_s**2]
    Rn = np.diag(per_wheel * 4 + [w.acc_noise_m_s2**2] * 4)
    S = solve_discrete_are(Ad.T, Cy.T, Qn, Rn)
    L = S @ Cy.T @ np.linalg.inv(Cy @ S @ Cy.T + Rn)
    return K, L


def mass_estimates(p: VehicleParams, rounds: int, spread: float = 0.2) -> list[float]:
    """The sprung-mass estimate of each round: a slow sweep of +/- ``spread`` around m_c."""
    return [p.m_c_kg * (1.0 + spread * math.sin(2.0 * math.pi * k / max(rounds, 1)))
            for k in range(rounds)]


def quarter_cars(p: VehicleParams) -> list[QuarterCar]:
    return [QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                       p.k_u_N_m[i]) for i in range(4)]
