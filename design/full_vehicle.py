"""Traditional centralized active control: one LQG on the full vertical vehicle model.

Design model: the plant's vertical dynamics (:func:`plant_sim.vehicle.linear_vertical_model`,
16 states) plus the four road heights as leaky integrals of white noise (ISO 8608
filtered-noise form). Measurements are what a car carries: the four wheel ECUs'
sprung and unsprung accelerations, suspension deflections and rates, and the body
IMU's heave, pitch and roll accelerations and the seat acceleration (20 signals).
Cost (integrated between samples): driver, heave, pitch and roll accelerations,
suspension travel, tire deflection and actuator forces: the one cost every design is
stated against (:class:`CentralWeights`). A command takes effect ``delay_s`` (D_apply)
after its sample (:func:`design.sampled.delayed_sampling`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from design.sampled import (
    ControllerMatrices,
    DiscreteLQGProblem,
    FloatArray,
    closed_loop_radius,
    delayed_sampling,
    lqg_problem_of,
    sampled_noise,
    stable_lqg,
)
from plant_sim.params import VehicleParams
from plant_sim.sensors import SENSOR_NOISE
from plant_sim.vehicle import (
    IDX_PHI,
    IDX_THETA,
    IDX_ZC,
    IDX_ZP,
    IDX_ZU,
    N_DOF,
    linear_vertical_model,
)

N_ROAD = 4
N_MEAS = 20


@dataclass(frozen=True)
class CentralWeights:
    """Cost weights and noise levels of the centralized design (SI units)."""

    q_driver: float = 3.0  # per (m/s^2)^2
    q_heave: float = 3.0
    q_pitch: float = 3.0  # per (rad/s^2)^2
    q_roll: float = 3.0
    q_travel: float = 2.0e3  # per m^2, each corner
    q_tire: float = 2.0e4  # per m^2, each tire
    r_force: float = 1.0e-8  # per N^2 per s, each actuator
    road_intensity_m2_s: float = 8.4e-4
    road_leak_1_s: float = 1.15
    # the sensors' noise (standard deviations per sample): the car's sensors
    acc_noise_m_s2: float = SENSOR_NOISE.sprung_acc_m_s2
    unsprung_acc_noise_m_s2: float = SENSOR_NOISE.unsprung_acc_m_s2
    defl_noise_m: float = SENSOR_NOISE.susp_defl_m
    rate_noise_m_s: float = SENSOR_NOISE.susp_defl_rate_m_s
    body_acc_noise_m_s2: float = SENSOR_NOISE.body_acc_m_s2
    body_rot_acc_noise_rad_s2: float = SENSOR_NOISE.body_rot_acc_rad_s2
    # the Kalman filter's prescribed degree of stability (fading memory): no sensor sees
    # the absolute body and road heights, so a plain filter's estimate of them settles
    # with a 4.7 s mode (radius 0.9957); 0.99 bounds every error mode by 0.99^k
    filter_decay: float = 0.99

    def meas_noise_var(self) -> list[float]:
        """Variances of the 20 measurements (:func:`measurement_model`'s order)."""
        wheel = [self.acc_noise_m_s2**2, self.unsprung_acc_noise_m_s2**2,
                 self.defl_noise_m**2, self.rate_noise_m_s**2]
        body = [self.body_acc_noise_m_s2**2, self.body_rot_acc_noise_rad_s2**2,
                self.body_rot_acc_noise_rad_s2**2, self.body_acc_noise_m_s2**2]
        return wheel * 4 + body


def continuous_model(p: VehicleParams, leak_1_s: float
                     ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """``x' = A x + B u + G w`` with ``x = [q, q', z_e]``; returns ``(A, B, G, Aq, Bq)``.

    ``Aq, Bq`` give the accelerations ``q'' = Aq x + Bq u``.
    """
    m = linear_vertical_model(p)
    n = 2 * N_DOF + N_ROAD
    A = np.zeros((n, n))
    A[: 2 * N_DOF, : 2 * N_DOF] = m.A
    Minv = np.linalg.inv(m.M)
    A[N_DOF: 2 * N_DOF, 2 * N_DOF:] = Minv @ m.S_wheel @ np.diag(p.k_u_N_m)
    A[2 * N_DOF:, 2 * N_DOF:] = -leak_1_s * np.eye(N_ROAD)
    B = np.zeros((n, 4))
    B[N_DOF: 2 * N_DOF] = Minv @ m.S_susp
    G = np.zeros((n, N_ROAD))
    G[2 * N_DOF:] = np.eye(N_ROAD)
    return A, B, G, A[N_DOF: 2 * N_DOF], B[N_DOF: 2 * N_DOF]


def measurement_model(p: VehicleParams, leak_1_s: float) -> tuple[FloatArray, FloatArray]:
    """``y = Cy x + Dy u``: per wheel [sprung acc, unsprung acc, defl, defl rate] x 4, then
    body [heave acc, pitch acc, roll acc, driver acc]."""
    m = linear_vertical_model(p)
    _, _, _, Aq, Bq = continuous_model(p, leak_1_s)
    n = Aq.shape[1]
    Cy = np.zeros((N_MEAS, n))
    Dy = np.zeros((N_MEAS, 4))
    for i in range(4):
        r = 4 * i
        Cy[r], Dy[r] = m.corner_rows[i] @ Aq, m.corner_rows[i] @ Bq
        Cy[r + 1], Dy[r + 1] = Aq[IDX_ZU[i]], Bq[IDX_ZU[i]]
        Cy[r + 2, :N_DOF] = m.travel_rows[i]
        Cy[r + 3, N_DOF: 2 * N_DOF] = m.travel_rows[i]
    for j, idx in enumerate((IDX_ZC, IDX_THETA, IDX_PHI, IDX_ZP)):
        Cy[16 + j], Dy[16 + j] = Aq[idx], Bq[idx]
    return Cy, Dy


def performance_outputs(p: VehicleParams, w: CentralWeights, Aq: FloatArray, Bq: FloatArray
                        ) -> tuple[FloatArray, FloatArray]:
    """``z = Cz x + Dz u`` whose square is the cost: driver, heave, pitch, roll accelerations,
    each corner's travel and tire deflection, weighted."""
    m = linear_vertical_model(p)
    n = Aq.shape[1]
    rows_x = []
    rows_u = []
    for q, idx in ((w.q_driver, IDX_ZP), (w.q_heave, IDX_ZC), (w.q_pitch, IDX_THETA),
                   (w.q_roll, IDX_PHI)):
        rows_x.append(math.sqrt(q) * Aq[idx])
        rows_u.append(math.sqrt(q) * Bq[idx])
    for i in range(4):
        travel = np.zeros(n)
        travel[:N_DOF] = m.travel_rows[i]
        rows_x.append(math.sqrt(w.q_travel) * travel)
        rows_u.append(np.zeros(4))
        tire = np.zeros(n)
        tire[IDX_ZU[i]] = 1.0
        tire[2 * N_DOF + i] = -1.0
        rows_x.append(math.sqrt(w.q_tire) * tire)
        rows_u.append(np.zeros(4))
    return np.array(rows_x), np.array(rows_u)


def lqg_problem(p: VehicleParams, w: CentralWeights, dt_s: float, delay_s: float = 0.0
                ) -> DiscreteLQGProblem:
    """The sampled full vehicle with its commands acting ``delay_s`` after the sample."""
    A, B, G, Aq, Bq = continuous_model(p, w.road_leak_1_s)
    n = A.shape[0]
    Cz, Dz = performance_outputs(p, w, Aq, Bq)
    ds = delayed_sampling(A, B, Cz, Dz, dt_s, delay_s, w.r_force)
    Qn = sampled_noise(A, G, w.road_intensity_m2_s * np.eye(N_ROAD), dt_s) + 1e-14 * np.eye(n)
    Cy, Dy = measurement_model(p, w.road_leak_1_s)
    return lqg_problem_of(ds, Qn, Cy, Dy, np.diag(w.meas_noise_var()), w.filter_decay)


def design_centralized(p: VehicleParams, w: CentralWeights, dt_s: float, delay_s: float = 0.0
                       ) -> ControllerMatrices:
    """Discrete full-vehicle LQG from the 20 measurements to the four actuator forces."""
    return stable_lqg(lqg_problem(p, w, dt_s, delay_s), dt_s, "centralized LQG")


def vehicle_closed_loop_radius(p: VehicleParams, w: CentralWeights, ctrl: ControllerMatrices,
                               dt_s: float, delay_s: float = 0.0) -> float:
    """Spectral radius of the full vehicle's 16 states under a controller of the 20
    measurements (its further inputs, a preview, at zero), commands acting ``delay_s``
    after the sample. The road states are left out: exogenous, the loop does not move them
    (their leak would bound the radius from below)."""
    prob = lqg_problem(p, w, dt_s, delay_s)
    n = 2 * N_DOF
    y_part = ControllerMatrices(ctrl.A, ctrl.B[:, :N_MEAS], ctrl.C, ctrl.D[:, :N_MEAS], dt_s,
                                0.0)
    return closed_loop_radius(prob.Ad[:n, :n], prob.Bd[:n], prob.Cy[:, :n], prob.Dy, y_part,
                              prob.Bprev[:n])


def decentralized_closed_loop_radius(p: VehicleParams, local_ctrls: list[ControllerMatrices],
                                     dt_s: float, leak_1_s: float = 1.15,
                                     delay_s: float = 0.0) -> float:
    """Spectral radius of the full vehicle under four independent local controllers.

    Each local controller was designed on its own quarter car; this checks the loop they
    close together on the coupled full-vehicle model (targets, being feed-forward, are
    zero here; no step (c) compensation: :func:`design.preview.coupled_spectral_radius`
    is the design's check with it). Each controller reads its wheel's four sensors and
    commands its actuator, which takes effect ``delay_s`` after the sample.
    """
    w = CentralWeights(road_leak_1_s=leak_1_s)
    prob = lqg_problem(p, w, dt_s, delay_s)
    Ad, Bd, Bp, Cy, Dy = prob.Ad, prob.Bd, prob.Bprev, prob.Cy, prob.Dy
    n = Ad.shape[0]
    nc = [c.A.shape[0] for c in local_ctrls]
    N = n + 4 + sum(nc)
    # u_i = Cc_i xc_i + Dc_i (Cy_i x + Dy_i u_prev): rows of the command as a function of the state
    U = np.zeros((4, N))
    offs = n + 4
    blocks = []
    for i, c in enumerate(local_ctrls):
        rows = slice(4 * i, 4 * i + 4)
        Dm = c.D[:, :4]
        U[i, :n] = (Dm @ Cy[rows])[0]
        U[i, n:n + 4] = (Dm @ Dy[rows])[0]
        U[i, offs:offs + nc[i]] = c.C[0]
        blocks.append((rows, offs, c))
        offs += nc[i]
    Acl = np.zeros((N, N))
    Acl[:n, :n] = Ad
    Acl[:n, n:n + 4] = Bp
    Acl[:n] += Bd @ U
    Acl[n:n + 4] = U
    for rows, off, c in blocks:
        Bm = c.B[:, :4]
        k = c.A.shape[0]
        Acl[off:off + k, :n] = Bm @ Cy[rows]
        Acl[off:off + k, n:n + 4] = Bm @ Dy[rows]
        Acl[off:off + k, off:off + k] += c.A
    return float(max(abs(np.linalg.eigvals(Acl))))
