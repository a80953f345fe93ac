"""Local-layer design: the 2-DOF quarter car of one corner with its decoupled sprung mass.

Continuous model, states ``[z_s, z_s', z_u, z_u', z_r, r]``: sprung and unsprung
heights (m) and rates, the road height under the wheel (m, a leaky integral of white
noise: the ISO 8608 filtered-noise form, which also keeps the common heave mode
detectable), and the target sprung acceleration ``r`` (m/s^2) from the center layer,
held between samples and modelled as a slow Markov process between rounds.

Measurements (the wheel ECU's sensor frame): sprung acceleration, unsprung
acceleration, suspension deflection ``z_s - z_u`` and its rate; plus the target ``r``.

Cost (integrated between samples): ``q_acc (a_s - r)^2 + q_travel d^2 +
q_tire (z_u - z_r)^2 + r_force u^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from design.riccati import (
    HinfPlant,
    RiccatiError,
    gamma_grid,
    hinf_controller,
    hinf_optimal_gamma,
)
from design.sampled import (
    ControllerMatrices,
    DiscreteLQGProblem,
    FloatArray,
    checked,
    closed_loop_radius,
    sampled_cost,
    sampled_noise,
    stable_lqg,
    zoh,
)

N_MEAS = 4  # sprung acc, unsprung acc, deflection, deflection rate
IDX_R = 5
GAMMA_PER_DECADE = 2000  # grid of the H-infinity level search (0.115 % apart)
GAMMA_MARGIN = 1.5  # the controller's level over the optimal one


@dataclass(frozen=True)
class QuarterCar:
    """One corner: masses (kg), suspension and tire rates (N/m, N s/m)."""

    m_s_kg: float
    m_u_kg: float
    k_m_N_m: float
    c_m_Ns_m: float
    k_u_N_m: float


@dataclass(frozen=True)
class LocalWeights:
    """Cost weights and noise levels of the local design (SI units)."""

    q_acc: float = 3.0  # per (m/s^2)^2
    q_travel: float = 2.0e3  # per m^2
    q_tire: float = 6.0e4  # per m^2 (road holding: 3x the comfort-only 2e4, issue 9)
    r_force: float = 1.0e-8  # per N^2
    road_intensity_m2_s: float = 8.4e-4  # white road-velocity intensity (ISO C, 60 km/h)
    road_leak_1_s: float = 1.15  # 2 pi n00 v
    ref_markov: float = 0.95  # r_{k+1} = ref_markov r_k + noise
    ref_noise_m_s2: float = 0.3
    acc_noise_m_s2: float = 0.05
    defl_noise_m: float = 5e-4
    rate_noise_m_s: float = 0.01
    ref_meas_noise_m_s2: float = 0.01


def continuous_model(qc: QuarterCar, leak_1_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``x' = A x + B u + G w``: returns ``(A, B, G)`` with ``w`` the road velocity noise."""
    ms, mu, k, c, kt = qc.m_s_kg, qc.m_u_kg, qc.k_m_N_m, qc.c_m_Ns_m, qc.k_u_N_m
    A = np.zeros((6, 6))
    A[0, 1] = 1.0
    A[1] = [-k / ms, -c / ms, k / ms, c / ms, 0.0, 0.0]
    A[2, 3] = 1.0
    A[3] = [k / mu, c / mu, -(k + kt) / mu, -c / mu, kt / mu, 0.0]
    A[4, 4] = -leak_1_s
    B = np.array([[0.0], [1.0 / ms], [0.0], [-1.0 / mu], [0.0], [0.0]])
    G = np.array([[0.0], [0.0], [0.0], [0.0], [1.0], [0.0]])
    return A, B, G


def measurement_model(qc: QuarterCar, leak_1_s: float) -> tuple[FloatArray, FloatArray]:
    """``y = Cy x + Dy u`` for the four wheel sensors and the target."""
    A, B, _ = continuous_model(qc, leak_1_s)
    Cy = np.zeros((5, 6))
    Dy = np.zeros((5, 1))
    Cy[0], Dy[0] = A[1], B[1]
    Cy[1], Dy[1] = A[3], B[3]
    Cy[2, 0], Cy[2, 2] = 1.0, -1.0
    Cy[3, 1], Cy[3, 3] = 1.0, -1.0
    Cy[4, IDX_R] = 1.0
    return Cy, Dy


def lqg_problem(qc: QuarterCar, w: LocalWeights, dt_s: float) -> DiscreteLQGProblem:
    A, B, G = continuous_model(qc, w.road_leak_1_s)
    Ad, Bd = zoh(A, B, dt_s)
    Ad[IDX_R, IDX_R] = w.ref_markov
    Cz = np.zeros((3, 6))
    Dz = np.zeros((3, 1))
    Cz[0] = A[1] * math.sqrt(w.q_acc)
    Cz[0, IDX_R] = -math.sqrt(w.q_acc)
    Dz[0] = B[1] * math.sqrt(w.q_acc)
    Cz[1, 0], Cz[1, 2] = math.sqrt(w.q_travel), -math.sqrt(w.q_travel)
    Cz[2, 2], Cz[2, 4] = math.sqrt(w.q_tire), -math.sqrt(w.q_tire)
    Q, R, N = sampled_cost(A, B, Cz, Dz, dt_s)
    R = R + w.r_force * dt_s * np.eye(1)
    Qn = sampled_noise(A, G, np.array([[w.road_intensity_m2_s]]), dt_s)
    Qn[IDX_R, IDX_R] += w.ref_noise_m_s2**2
    Qn += 1e-14 * np.eye(6)
    Cy, Dy = measurement_model(qc, w.road_leak_1_s)
    Rn = np.diag([w.acc_noise_m_s2**2, (4 * w.acc_noise_m_s2) ** 2, w.defl_noise_m**2,
                  w.rate_noise_m_s**2, w.ref_meas_noise_m_s2**2])
    return DiscreteLQGProblem(Ad, Bd, Q, R, N, Qn, Cy, Dy, Rn)


def design_lqg(qc: QuarterCar, w: LocalWeights, dt_s: float) -> ControllerMatrices:
    """Discrete LQG of one corner (used at the rear): input ``v = [meas(4), r]``, output ``u``."""
    return stable_lqg(lqg_problem(qc, w, dt_s), dt_s, "local LQG")


def hinf_plant(qc: QuarterCar, w: LocalWeights, dt_s: float, coupling_force_N: float = 50.0
               ) -> HinfPlant:
    """The front corner's discrete generalized plant in cost form (:class:`HinfPlant`).

    States: the quarter car of :func:`lqg_problem` plus the held command (measurement
    feedthrough). Disturbances ``w`` (each of unit size): the process noise (``Qn``'s
    Cholesky factor, road and reference), a force of ``coupling_force_N`` on the sprung
    mass (the coupling through the body that the decoupling neglects) and the five sensor
    noises (``Rn``'s square roots). Performance: the sampled LQ cost of one period.
    """
    prob = lqg_problem(qc, w, dt_s)
    n = prob.Ad.shape[0]
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n] = prob.Ad
    Bu = np.vstack([prob.Bd, [[1.0]]])
    Lq = np.linalg.cholesky(prob.Qn + 1e-12 * np.eye(n))
    A_c, _, _ = continuous_model(qc, w.road_leak_1_s)
    body_force = np.zeros((6, 1))
    body_force[1, 0] = 1.0 / qc.m_s_kg
    _, Bd_force = zoh(A_c, body_force, dt_s)
    Cy = np.hstack([prob.Cy, prob.Dy])
    ny = Cy.shape[0]
    Bw = np.zeros((n + 1, n + 1 + ny))
    Bw[:n, :n] = Lq
    Bw[:n, n:n + 1] = Bd_force * coupling_force_N
    Dyw = np.hstack([np.zeros((ny, n + 1)), np.diag(np.sqrt(np.diag(prob.Rn)))])
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] = prob.Q
    N = np.vstack([prob.N, [[0.0]]])
    return HinfPlant(Ad, Bw, Bu, Q, N, prob.R, Cy, Dyw)


def design_hinf(qc: QuarterCar, w: LocalWeights, dt_s: float,
                coupling_force_N: float = 50.0, gamma_margin: float = GAMMA_MARGIN
                ) -> tuple[ControllerMatrices, float]:
    """Discrete H-infinity output-feedback controller of one corner (used at the front).

    The generalized plant is :func:`hinf_plant` (the sampled quarter car, ZOH exact, with
    the coupling force as an extra disturbance, so the design is robust to it). The
    synthesis is discrete-time, on the residual-verified solver
    (:func:`design.riccati.hinf_controller`, the central controller of the two-Riccati
    solution): the optimal level ``gamma_opt`` is searched on a 0.1 % grid
    (:func:`design.riccati.hinf_optimal_gamma`) and the controller is the central one at
    ``gamma_margin * gamma_opt`` (suboptimal: better conditioned than the optimum).
    Returns the controller and its gamma.
    """
    prob = lqg_problem(qc, w, dt_s)
    plant = hinf_plant(qc, w, dt_s, coupling_force_N)
    j_opt, _ = hinf_optimal_gamma(plant, GAMMA_PER_DECADE)
    gamma = gamma_margin * gamma_grid(j_opt, GAMMA_PER_DECADE)
    try:
        K = hinf_controller(plant, gamma)
    except RiccatiError as exc:
        raise RuntimeError(f"H-infinity synthesis failed at gamma {gamma:.4g}: {exc}") from exc
    x = checked(K.X, "H-infinity game equation")
    pp = checked(K.P, "H-infinity estimator equation")
    ctrl = ControllerMatrices(K.A, K.B, K.C, K.D, dt_s, 0.0)
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, ctrl)
    if rho >= 1.0:
        raise RuntimeError(f"local H-infinity closed loop unstable (spectral radius {rho:.4f})")
    return ControllerMatrices(ctrl.A, ctrl.B, ctrl.C, ctrl.D, dt_s, rho,
                              (("hinf_x", x.residual), ("hinf_p", pp.residual))), gamma
