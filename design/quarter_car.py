"""Local-layer design: the 2-DOF quarter car of one corner with its decoupled sprung mass.

Continuous model, states ``[z_s, z_s', z_u, z_u', z_r, r]``: sprung and unsprung
heights (m) and rates, the road height under the wheel (m, a leaky integral of white
noise: the ISO 8608 filtered-noise form, which also keeps the common heave mode
detectable), and the target sprung acceleration ``r`` (m/s^2) from the center layer,
held between samples and modelled as a slow Markov process between rounds.

Measurements (the wheel ECU's sensor frame): sprung acceleration, unsprung
acceleration, suspension deflection ``z_s - z_u`` and its rate; plus the target ``r``.

Cost (integrated between samples): ``q_acc (a_s - r)^2 + q_travel d^2 +
q_tire (z_u - z_r)^2 + r_force u^2``: the quarter-car form of the one cost every design
is stated against (:class:`design.full_vehicle.CentralWeights`, the same weights), with
the corner's sprung acceleration tracking the center's target in place of the body's.

A command takes effect ``delay_s`` (D_apply) after its sample: the period is split at
``D`` (:func:`design.sampled.delayed_sampling`), the previous command acting before,
this one after, and the cost is integrated piecewise over ``[x; u_prev; u]``.
"""

from __future__ import annotations

import dataclasses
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
    delayed_sampling,
    lqg_problem_of,
    sampled_noise,
    stable_lqg,
    zoh,
)
from plant_sim.sensors import SENSOR_NOISE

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
    q_tire: float = 2.0e4  # per m^2 (the one cost's, CentralWeights.q_tire)
    r_force: float = 1.0e-8  # per N^2 per s
    road_intensity_m2_s: float = 8.4e-4  # white road-velocity intensity (ISO C, 60 km/h)
    road_leak_1_s: float = 1.15  # 2 pi n00 v
    ref_markov: float = 0.95  # r_{k+1} = ref_markov r_k + noise
    ref_noise_m_s2: float = 0.3
    # the wheel sensors' noise (standard deviations per sample): the car's sensors
    acc_noise_m_s2: float = SENSOR_NOISE.sprung_acc_m_s2
    unsprung_acc_noise_m_s2: float = SENSOR_NOISE.unsprung_acc_m_s2
    defl_noise_m: float = SENSOR_NOISE.susp_defl_m
    rate_noise_m_s: float = SENSOR_NOISE.susp_defl_rate_m_s
    ref_meas_noise_m_s2: float = 0.01  # the target's CAN resolution

    def meas_noise_var(self) -> list[float]:
        """Variances of the five controller inputs (four wheel sensors, the target)."""
        return [self.acc_noise_m_s2**2, self.unsprung_acc_noise_m_s2**2,
                self.defl_noise_m**2, self.rate_noise_m_s**2, self.ref_meas_noise_m_s2**2]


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


def performance(qc: QuarterCar, w: LocalWeights) -> tuple[FloatArray, FloatArray]:
    """``z = Cz x + Dz u`` whose square is the quarter-car cost (the force term aside)."""
    A, B, _ = continuous_model(qc, w.road_leak_1_s)
    Cz = np.zeros((3, 6))
    Dz = np.zeros((3, 1))
    Cz[0] = A[1] * math.sqrt(w.q_acc)
    Cz[0, IDX_R] = -math.sqrt(w.q_acc)
    Dz[0] = B[1] * math.sqrt(w.q_acc)
    Cz[1, 0], Cz[1, 2] = math.sqrt(w.q_travel), -math.sqrt(w.q_travel)
    Cz[2, 2], Cz[2, 4] = math.sqrt(w.q_tire), -math.sqrt(w.q_tire)
    return Cz, Dz


def body_force_input(qc: QuarterCar, w: LocalWeights, dt_s: float) -> FloatArray:
    """The sampled response to a unit force on the sprung mass held over a period (the
    coupling through the body that the decoupling leaves out), (6, 1)."""
    A, _, _ = continuous_model(qc, w.road_leak_1_s)
    body_force = np.zeros((6, 1))
    body_force[1, 0] = 1.0 / qc.m_s_kg
    return zoh(A, body_force, dt_s)[1]


def lqg_problem(qc: QuarterCar, w: LocalWeights, dt_s: float, delay_s: float = 0.0,
                coupling_force_N: float = 0.0) -> DiscreteLQGProblem:
    """The sampled quarter car with its command acting ``delay_s`` after the sample;
    ``coupling_force_N``: the standard deviation of a white force on the sprung mass
    (held per period) in the process noise, the coupling the decoupling neglects."""
    A, B, G = continuous_model(qc, w.road_leak_1_s)
    Cz, Dz = performance(qc, w)
    ds = delayed_sampling(A, B, Cz, Dz, dt_s, delay_s, w.r_force)
    Ad = ds.Ad.copy()
    Ad[IDX_R, IDX_R] = w.ref_markov  # the target: a slow Markov process between rounds
    ds = dataclasses.replace(ds, Ad=Ad)
    Qn = sampled_noise(A, G, np.array([[w.road_intensity_m2_s]]), dt_s)
    Qn[IDX_R, IDX_R] += w.ref_noise_m_s2**2
    Qn += 1e-14 * np.eye(6)
    if coupling_force_N > 0.0:
        Bf = body_force_input(qc, w, dt_s)
        Qn += coupling_force_N**2 * (Bf @ Bf.T)
    Cy, Dy = measurement_model(qc, w.road_leak_1_s)
    return lqg_problem_of(ds, Qn, Cy, Dy, np.diag(w.meas_noise_var()))


def design_lqg(qc: QuarterCar, w: LocalWeights, dt_s: float, delay_s: float = 0.0,
               coupling_force_N: float = 0.0) -> ControllerMatrices:
    """Discrete LQG of one corner (used at the rear): input ``v = [meas(4), r]``, output
    ``u``; its Kalman filter expects a coupling force of ``coupling_force_N`` (std, N)."""
    return stable_lqg(lqg_problem(qc, w, dt_s, delay_s, coupling_force_N), dt_s, "local LQG")


def hinf_plant(qc: QuarterCar, w: LocalWeights, dt_s: float, coupling_force_N: float = 50.0,
               delay_s: float = 0.0) -> HinfPlant:
    """The front corner's discrete generalized plant in cost form (:class:`HinfPlant`).

    States: the quarter car of :func:`lqg_problem` plus the previous command (measurement
    feedthrough, and the command acting until ``delay_s`` after the sample). Disturbances
    ``w`` (each of unit size): the process noise (``Qn``'s Cholesky factor, road and
    reference), a force of ``coupling_force_N`` on the sprung
    mass (the coupling through the body that the decoupling neglects) and the five sensor
    noises (``Rn``'s square roots). Performance: the sampled LQ cost of one period.
    """
    prob = lqg_problem(qc, w, dt_s, delay_s)
    n = prob.Ad.shape[0]
    Ad, Bu = prob.augmented()
    Lq = np.linalg.cholesky(prob.Qn + 1e-12 * np.eye(n))
    Bd_force = body_force_input(qc, w, dt_s)
    Cy = np.hstack([prob.Cy, prob.Dy])
    ny = Cy.shape[0]
    Bw = np.zeros((n + 1, n + 1 + ny))
    Bw[:n, :n] = Lq
    Bw[:n, n:n + 1] = Bd_force * coupling_force_N
    Dyw = np.hstack([np.zeros((ny, n + 1)), np.diag(np.sqrt(np.diag(prob.Rn)))])
    return HinfPlant(Ad, Bw, Bu, prob.Q, prob.N, prob.R, Cy, Dyw)


def design_hinf(qc: QuarterCar, w: LocalWeights, dt_s: float,
                coupling_force_N: float = 50.0, gamma_margin: float = GAMMA_MARGIN,
                delay_s: float = 0.0) -> tuple[ControllerMatrices, float]:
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
    prob = lqg_problem(qc, w, dt_s, delay_s)
    plant = hinf_plant(qc, w, dt_s, coupling_force_N, delay_s)
    j_opt, _ = hinf_optimal_gamma(plant, GAMMA_PER_DECADE)
    gamma = gamma_margin * gamma_grid(j_opt, GAMMA_PER_DECADE)
    try:
        K = hinf_controller(plant, gamma)
    except RiccatiError as exc:
        raise RuntimeError(f"H-infinity synthesis failed at gamma {gamma:.4g}: {exc}") from exc
    x = checked(K.X, "H-infinity game equation")
    pp = checked(K.P, "H-infinity estimator equation")
    ctrl = ControllerMatrices(K.A, K.B, K.C, K.D, dt_s, 0.0)
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, ctrl, prob.Bprev)
    if rho >= 1.0:
        raise RuntimeError(f"local H-infinity closed loop unstable (spectral radius {rho:.4f})")
    return ControllerMatrices(ctrl.A, ctrl.B, ctrl.C, ctrl.D, dt_s, rho,
                              (("hinf_x", x.residual), ("hinf_p", pp.residual))), gamma
