"""Center-layer reference model: the pre-estimated body accelerations (step A).

The paper realises the hierarchy "by a model reference adaptive control mechanism":
the center layer turns the road excitations into the five accelerations the body
should have. Our reference is an ideal body: the real body's masses and inertias on
corner springs of the passive series stiffness ``k_m k_u / (k_m + k_u)`` to the road,
with sky-hook dampers (to the inertial frame) sized for a damping ratio ``zeta`` in
heave, plus a linear single-track lateral/yaw model excited by the lateral road
excitation through the tires' cornering stiffness at the design speed.

Inputs ``v = [z_e1..z_e4 (m), dy_e1/dt..dy_e4/dt (m/s)]``; outputs the reference
``[z_c'', theta_c'', phi_c'', y_c'', psi_c'']``. Discretised with a first-order hold
(the road is smooth between samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from design.sampled import FloatArray
from plant_sim.params import VehicleParams
from plant_sim.vehicle import static_equilibrium


@dataclass(frozen=True)
class ReferenceWeights:
    """Shape of the reference body (dimensionless)."""

    zeta: float = 1.0  # sky-hook damping ratio in heave
    stiffness_scale: float = 1.0  # reference corner stiffness / passive series stiffness


def reference_model(p: VehicleParams, rw: ReferenceWeights, speed_m_s: float
                    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Continuous ``(A, B, C, D)`` of the reference body."""
    k_ref = np.array([rw.stiffness_scale * km * ku / (km + ku)
                      for km, ku in zip(p.k_m_N_m, p.k_u_N_m, strict=True)])
    c_sky = rw.zeta * 2.0 * math.sqrt(k_ref.sum() * p.m_c_kg) * np.ones(4) / 4.0
    Tz = np.array([[1.0, p.corner_x_m[i], p.corner_y_m[i]] for i in range(4)])  # (4, 3)
    M = np.diag([p.m_c_kg, p.I_y_kgm2, p.I_x_kgm2])
    Minv = np.linalg.inv(M)
    Kb = Tz.T @ np.diag(k_ref) @ Tz
    Cb = Tz.T @ np.diag(c_sky) @ Tz
    _, loads = static_equilibrium(p)
    c_alpha = p.tire.B * p.tire.C * p.tire.D * loads  # N/rad per wheel
    X = np.array(p.corner_long_m)
    v = speed_m_s
    # lateral: m (v_y' + v r) = sum Fy, Iz r' = sum X Fy, Fy = -c_a (v_y + X r - ydot_e)/v
    A_lat = np.array([
        [-c_alpha.sum() / (p.m_c_kg * v), -v - (c_alpha * X).sum() / (p.m_c_kg * v)],
        [-(c_alpha * X).sum() / (p.I_z_kgm2 * v), -(c_alpha * X * X).sum() / (p.I_z_kgm2 * v)],
    ])
    B_lat = np.vstack([c_alpha / (p.m_c_kg * v), c_alpha * X / (p.I_z_kgm2 * v)])
    A = np.zeros((8, 8))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 0:3] = -Minv @ Kb
    A[3:6, 3:6] = -Minv @ Cb
    A[6:8, 6:8] = A_lat
    B = np.zeros((8, 8))
    B[3:6, 0:4] = Minv @ Tz.T @ np.diag(k_ref)
    B[6:8, 4:8] = B_lat
    C = np.zeros((5, 8))
    D = np.zeros((5, 8))
    C[0:3] = A[3:6]
    D[0:3] = B[3:6]
    # lateral acceleration a_y = v_y' + v r ; yaw acceleration r'
    C[3, 6:8] = A_lat[0] + np.array([0.0, v])
    D[3, 4:8] = B_lat[0]
    C[4, 6:8] = A_lat[1]
    D[4, 4:8] = B_lat[1]
    return A, B, C, D


def discrete_reference(p: VehicleParams, rw: ReferenceWeights, speed_m_s: float, dt_s: float
                       ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The reference sampled with a first-order hold (``control.sample_system``)."""
    A, B, C, D = reference_model(p, rw, speed_m_s)
    sysd = control.sample_system(control.ss(A, B, C, D), dt_s, method="foh")
    return (np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(sysd.C), np.asarray(sysd.D))


def lateral_reference(p: VehicleParams, rw: ReferenceWeights, speed_m_s: float, dt_s: float
                      ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The lateral/yaw part of the reference (inputs ``dy_e/dt``, outputs ``[y'', psi'']``),
    sampled with a first-order hold. The vertical part is decoupled from it."""
    A, B, C, D = reference_model(p, rw, speed_m_s)
    sysd = control.sample_system(control.ss(A[6:8, 6:8], B[6:8, 4:8], C[3:5, 6:8], D[3:5, 4:8]),
                                 dt_s, method="foh")
    return (np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(sysd.C), np.asarray(sysd.D))


def lateral_reference_sigma(p: VehicleParams, rw: ReferenceWeights, speed_m_s: float,
                            dt_s: float, duration_s: float, seed: int) -> tuple[float, float]:
    """Standard deviation of ``[y'', psi'']`` of the lateral reference on an ISO C road."""
    from plant_sim.roads import make_road

    Ad, Bd, Cd, Dd = lateral_reference(p, rw, speed_m_s, dt_s)
    road = make_road("c-road", speed_kmh=speed_m_s * 3.6, duration_s=duration_s, seed=seed,
                     params=p)
    n = int(round(duration_s / dt_s))
    y = road.sample(dt_s, n).y_m
    ydot = np.vstack([np.zeros((1, 4)), np.diff(y, axis=0) / dt_s])
    x = np.zeros(Ad.shape[0])
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = Cd @ x + Dd @ ydot[k]
        x = Ad @ x + Bd @ ydot[k]
    s = out.std(axis=0)
    return float(s[0]), float(s[1])
