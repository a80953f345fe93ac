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

import control
import numpy as np

from design.sampled import (
    ControllerMatrices,
    DiscreteLQGProblem,
    FloatArray,
    closed_loop_radius,
    sampled_cost,
    sampled_noise,
    stable_lqg,
    zoh,
)

N_MEAS = 4  # sprung acc, unsprung acc, deflection, deflection rate
IDX_R = 5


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


def _d2w(A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, T: float
         ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Inverse Tustin map ``z = (1 + sT/2)/(1 - sT/2)`` of a discrete system to the w-plane."""
    n = A.shape[0]
    inv = np.linalg.inv(np.eye(n) + A)
    Aw = (2.0 / T) * inv @ (A - np.eye(n))
    Bw = (2.0 / T) * inv @ B
    Cw = 2.0 * C @ inv
    Dw = D - C @ inv @ B
    return Aw, Bw, Cw, Dw


def _suboptimal_hinf(P: control.StateSpace, nmeas: int, ncon: int, margin: float
                     ) -> tuple[control.StateSpace, float]:
    """H-infinity controller at ``margin`` times the optimal gamma.

    The optimum comes from ``control.hinfsyn``; where its gamma iteration fails
    numerically (it starts from 1e100), a bisection over suboptimal syntheses
    (SLICOT SB10AD, job 4) finds it instead.
    """
    from slycot import sb10ad

    n, m, p = P.A.shape[0], P.B.shape[1], P.C.shape[0]

    def synth(gamma: float) -> control.StateSpace | None:
        try:
            out = sb10ad(n, m, p, ncon, nmeas, gamma, P.A, P.B, P.C, P.D, job=4)
        except Exception:  # slycot signals "no admissible controller" by raising
            return None
        return control.ss(out[1], out[2], out[3], out[4])

    try:
        _, _, gamma_opt, _ = control.hinfsyn(P, nmeas, ncon)
    except Exception:
        hi = 1.0
        while synth(hi) is None:
            hi *= 10.0
            if hi > 1e12:
                raise RuntimeError("no H-infinity controller exists for this plant") from None
        lo = 0.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if synth(mid) is not None else (mid, hi)
        gamma_opt = hi
    gamma = margin * float(gamma_opt)
    K = synth(gamma)
    if K is None:
        raise RuntimeError(f"H-infinity synthesis failed at gamma {gamma:.4g}")
    return K, gamma


def design_hinf(qc: QuarterCar, w: LocalWeights, dt_s: float,
                coupling_force_N: float = 50.0, gamma_margin: float = 1.5
                ) -> tuple[ControllerMatrices, float]:
    """Discrete H-infinity output-feedback controller of one corner (used at the front).

    The generalized plant is the sampled quarter car (ZOH, exact) with performance
    outputs ``[sqrt(q_acc)(a_s - r), sqrt(q_travel) d, sqrt(q_tire)(z_u - z_r),
    sqrt(r_force) u]`` and disturbances ``[road noise, reference noise, sensor noises]``;
    an extra disturbance channel, a force of size ``coupling_force_N`` on the sprung
    mass, stands for the coupling through the body that the decoupling neglects, so the
    design is robust to it. It is mapped to the w-plane by the inverse Tustin transform
    (which preserves the H-infinity norm), solved with ``control.hinfsyn`` and mapped back.
    The controller is suboptimal by ``gamma_margin`` (better conditioned than the
    optimum). Returns the controller and its gamma.
    """
    prob = lqg_problem(qc, w, dt_s)
    n = prob.Ad.shape[0]
    # augment with the held command (measurement feedthrough)
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n] = prob.Ad
    Bu = np.vstack([prob.Bd, [[1.0]]])
    Lq = np.linalg.cholesky(prob.Qn + 1e-12 * np.eye(n))
    Bw_proc = np.vstack([Lq, np.zeros((1, n))])
    # coupling force from the rest of the body (what the decoupling neglects), N
    A_c, _, _ = continuous_model(qc, w.road_leak_1_s)
    body_force = np.zeros((6, 1))
    body_force[1, 0] = 1.0 / qc.m_s_kg
    _, Bd_force = zoh(A_c, body_force, dt_s)
    Bw_mass = np.vstack([Bd_force * coupling_force_N, [[0.0]]])
    Cy = np.hstack([prob.Cy, prob.Dy])
    Ln = np.sqrt(np.diag(prob.Rn))
    ny = Cy.shape[0]
    # performance outputs from the continuous-cost square root
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] = prob.Q
    Nfull = np.vstack([prob.N, [[0.0]]])
    H = np.block([[Q, Nfull], [Nfull.T, prob.R]])
    evals, evecs = np.linalg.eigh(0.5 * (H + H.T))
    keep = evals > 1e-12 * evals.max()
    Z = (evecs[:, keep] * np.sqrt(evals[keep])).T  # H = Z^T Z
    Z = Z / np.abs(Z).max()  # uniform scaling (gamma scales with it) for conditioning
    Cz = Z[:, : n + 1]
    Dzu = Z[:, n + 1:]
    nz = Cz.shape[0]
    nwp = Bw_proc.shape[1] + 1
    Bw = np.hstack([Bw_proc, Bw_mass, np.zeros((n + 1, ny))])
    Dyw = np.hstack([np.zeros((ny, nwp)), np.diag(Ln)])
    Dzw = np.zeros((nz, nwp + ny))
    w_scale = 1.0 / max(np.abs(Bw).max(), np.abs(Dyw).max())  # uniform: gamma scales with it
    Bw, Dyw = Bw * w_scale, Dyw * w_scale
    Bfull = np.hstack([Bw, Bu])
    Cfull = np.vstack([Cz, Cy])
    Dfull = np.block([[Dzw, Dzu], [Dyw, np.zeros((ny, 1))]])
    Aw, Bw_, Cw, Dw = _d2w(Ad, Bfull, Cfull, Dfull, dt_s)
    P = control.ss(Aw, Bw_, Cw, Dw)
    K, gamma = _suboptimal_hinf(P, ny, 1, gamma_margin)
    Kd = control.sample_system(K, dt_s, method="tustin")
    ctrl = ControllerMatrices(np.asarray(Kd.A), np.asarray(Kd.B), np.asarray(Kd.C),
                              np.asarray(Kd.D), dt_s, 0.0)
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, ctrl)
    if rho >= 1.0:
        raise RuntimeError(f"local H-infinity closed loop unstable (spectral radius {rho:.4f})")
    return ControllerMatrices(ctrl.A, ctrl.B, ctrl.C, ctrl.D, dt_s, rho), float(gamma)
