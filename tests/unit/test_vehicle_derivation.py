"""The vehicle model against hand derivations: statics, static deflections, natural frequencies.

Every expected value here is derived in the test from the parameters and the paper's
geometry (Eqs. 1-5, 11-14), not from the matrices in ``plant_sim.vehicle``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_sim.params import GRAVITY_M_S2, PAPER, VehicleParams
from plant_sim.vehicle import VehicleModel, linear_vertical_model, static_equilibrium

G = GRAVITY_M_S2


def symmetric_variant(**extra: object) -> VehicleParams:
    """Equal front/rear and left/right corners, driver at the CG with a tiny mass."""
    base = {
        "l_f_m": 1.4, "l_r_m": 1.4, "l_1_m": 0.76, "l_2_m": 0.76, "l_3_m": 0.0, "l_4_m": 0.0,
        "m_u_kg": (40.0,) * 4, "k_m_N_m": (19960.0,) * 4, "k_u_N_m": (175500.0,) * 4,
        "c_m_Ns_m": (1290.0,) * 4, "m_p_kg": 1e-3,
    }
    base.update(extra)
    return dataclasses.replace(PAPER, name="symmetric", **base)  # type: ignore[arg-type]


def hand_statics(p: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Static body (heave, pitch, roll) and tire loads of a rigid body on four corners.

    Each corner is a suspension spring k_m in series with a tire spring k_u; the wheel's
    own weight W_u goes straight into the tire. A suspension force S_i (up on the body)
    compresses the suspension by S_i / k_m and the tire by (S_i + W_u) / k_u, so the body
    corner moves by delta_i = -(S_i / k_m + (S_i + W_u) / k_u), i.e.
    S_i = -k_e (delta_i + W_u / k_u) with k_e = k_m k_u / (k_m + k_u).
    The body is rigid: delta_i = z - l_f theta (front) or + l_r theta (rear), + l_1 phi
    (right) or - l_2 phi (left); theta nose-down, phi right side up (Eqs. 11-14).
    Equilibrium of body + driver (driver weight W_p at l_4 ahead of and l_3 left of the CG):
      force:  sum S_i = W_c + W_p
      pitch (nose-up moments):  l_f (S_FR + S_FL) - l_r (S_RR + S_RL) - l_4 W_p = 0
      roll (right-up moments):  l_1 (S_FR + S_RR) - l_2 (S_FL + S_RL) + l_3 W_p = 0
    """
    Wc, Wp = p.m_c_kg * G, p.m_p_kg * G
    Wu = np.array(p.m_u_kg) * G
    km, ku = np.array(p.k_m_N_m), np.array(p.k_u_N_m)
    ke = km * ku / (km + ku)
    # delta_i = geo[i] @ (z, theta, phi), wheel order FR, FL, RR, RL
    geo = np.array([[1.0, -p.l_f_m, p.l_1_m], [1.0, -p.l_f_m, -p.l_2_m],
                    [1.0, p.l_r_m, p.l_1_m], [1.0, p.l_r_m, -p.l_2_m]])
    # S = -ke (geo u + Wu/ku); the rows below are (force, pitch, roll) of S
    eq = np.array([[1.0, 1.0, 1.0, 1.0],
                   [p.l_f_m, p.l_f_m, -p.l_r_m, -p.l_r_m],
                   [p.l_1_m, -p.l_2_m, p.l_1_m, -p.l_2_m]])
    rhs = np.array([Wc + Wp, p.l_4_m * Wp, -p.l_3_m * Wp])
    # eq @ S = rhs  ->  -eq @ diag(ke) @ geo u = rhs + eq @ (ke Wu / ku)
    u = np.linalg.solve(-eq @ np.diag(ke) @ geo, rhs + eq @ (ke * Wu / ku))
    S = -ke * (geo @ u + Wu / ku)
    return u, S + Wu


def test_paper_static_loads_balance_weight_and_moments() -> None:
    q_s, loads = static_equilibrium(PAPER)
    p = PAPER
    total = (p.m_c_kg + p.m_p_kg + sum(p.m_u_kg)) * G
    assert loads.sum() == pytest.approx(total, rel=1e-12)
    S = loads - np.array(p.m_u_kg) * G  # suspension forces on the body
    Wp = p.m_p_kg * G
    pitch = p.l_f_m * (S[0] + S[1]) - p.l_r_m * (S[2] + S[3]) - p.l_4_m * Wp
    roll = p.l_1_m * (S[0] + S[2]) - p.l_2_m * (S[1] + S[3]) + p.l_3_m * Wp
    assert abs(pitch) < 1e-9 * total * p.wheelbase_m
    assert abs(roll) < 1e-9 * total * p.track_m
    # front axle carries more (CG nearer the front) and the left side the driver
    assert loads[0] + loads[1] > loads[2] + loads[3]
    assert loads[1] > loads[0] and loads[3] > loads[2]
    assert np.all(loads > 0.0)


def test_paper_static_solution_matches_rigid_body_derivation() -> None:
    q_s, loads = static_equilibrium(PAPER)
    u, hand_loads = hand_statics(PAPER)
    np.testing.assert_allclose(loads, hand_loads, rtol=1e-9)
    np.testing.assert_allclose(q_s[:3], u, rtol=1e-9, atol=1e-14)
    # wheels sink by their tire compression; the driver by the seat spring on top
    ku = np.array(PAPER.k_u_N_m)
    np.testing.assert_allclose(q_s[3:7], -hand_loads / ku, rtol=1e-9)
    seat = u[0] - PAPER.l_4_m * u[1] - PAPER.l_3_m * u[2]  # driver ahead-left: Eqs. 3-4
    assert q_s[7] == pytest.approx(seat - PAPER.m_p_kg * G / PAPER.k_p_N_m, rel=1e-9)


def test_symmetric_static_deflections_are_series_springs() -> None:
    p = symmetric_variant(m_p_kg=75.0)
    q_s, loads = static_equilibrium(p)
    corner_weight = (p.m_c_kg + p.m_p_kg) * G / 4.0
    tire = (corner_weight + p.m_u_kg[0] * G) / p.k_u_N_m[0]
    body = tire + corner_weight / p.k_m_N_m[0]
    assert q_s[0] == pytest.approx(-body, rel=1e-10)
    assert abs(q_s[1]) < 1e-12 and abs(q_s[2]) < 1e-12
    np.testing.assert_allclose(q_s[3:7], -tire, rtol=1e-10)
    assert q_s[7] == pytest.approx(-body - p.m_p_kg * G / p.k_p_N_m, rel=1e-10)
    np.testing.assert_allclose(loads, corner_weight + p.m_u_kg[0] * G, rtol=1e-10)


def test_wheel_hop_frequencies_match_quarter_wheel_estimate() -> None:
    """Wheel hop: the wheel between suspension and tire springs, body nearly fixed."""
    f = linear_vertical_model(PAPER).natural_frequencies_hz
    for i in range(4):
        est = math.sqrt((PAPER.k_m_N_m[i] + PAPER.k_u_N_m[i]) / PAPER.m_u_kg[i]) / (2 * math.pi)
        assert 10.5 < est < 12.5  # the paper's 11-12 Hz band
        assert np.min(np.abs(f - est)) / est < 0.03, (est, f)
    # four wheel-hop modes, the rest (body, seat) well below
    assert np.sum((f > 10.0) & (f < 13.0)) == 4
    assert np.all(f[:4] < 5.0)


def quarter_car_frequencies(ms: float, mu: float, km: float, ku: float) -> tuple[float, float]:
    """Undamped quarter car: det([[km - ms w^2, -km], [-km, km + ku - mu w^2]]) = 0, i.e.
    ms mu w^4 - (ms (km + ku) + mu km) w^2 + km ku = 0 (two roots, Hz)."""
    a, b, c = ms * mu, -(ms * (km + ku) + mu * km), km * ku
    disc = math.sqrt(b * b - 4 * a * c)
    w2 = sorted(((-b - disc) / (2 * a), (-b + disc) / (2 * a)))
    return math.sqrt(w2[0]) / (2 * math.pi), math.sqrt(w2[1]) / (2 * math.pi)


def test_symmetric_heave_frequency() -> None:
    """Heave of the symmetric variant: four series springs k_e = k_m k_u / (k_m + k_u)
    carry m_c, f = sqrt(4 k_e / m_c) / 2 pi (unsprung mass neglected), and exactly the
    quarter car with m_s = m_c / 4."""
    p = symmetric_variant()
    km, ku = p.k_m_N_m[0], p.k_u_N_m[0]
    ke = km * ku / (km + ku)
    series = math.sqrt(4 * ke / p.m_c_kg) / (2 * math.pi)
    exact, hop = quarter_car_frequencies(p.m_c_kg / 4, p.m_u_kg[0], km, ku)
    f = linear_vertical_model(p).natural_frequencies_hz
    assert np.min(np.abs(f - series)) / series < 0.03
    assert np.min(np.abs(f - exact)) / exact < 1e-6
    assert np.min(np.abs(f - hop)) / hop < 1e-6


def test_simulated_free_heave_has_the_derived_frequency() -> None:
    """The time integration (not only the matrices) oscillates at the derived frequency."""
    p = symmetric_variant(c_m_Ns_m=(0.0,) * 4, c_p_Ns_m=0.0)
    exact, _ = quarter_car_frequencies(p.m_c_kg / 4, p.m_u_kg[0], p.k_m_N_m[0], p.k_u_N_m[0])
    vm = VehicleModel(p, speed_m_s=10.0, dt_s=0.001)
    x0 = np.zeros(16)
    x0[0] = 0.005  # body up 5 mm; wheels by their series-spring share
    x0[3:7] = 0.005 * p.k_m_N_m[0] / (p.k_m_N_m[0] + p.k_u_N_m[0])
    vm.x = x0
    zeros = np.zeros((20, 4))
    heave = []
    for _ in range(500):  # 10 s
        vm.advance(np.zeros(4), zeros, zeros, zeros)
        heave.append(vm.x[0])
    z = np.array(heave)
    t = (np.arange(z.size) + 1) * 0.02
    up = np.flatnonzero((z[:-1] < 0.0) & (z[1:] >= 0.0))
    crossings = t[up] - z[up] * (t[up + 1] - t[up]) / (z[up + 1] - z[up])
    f_sim = (crossings.size - 1) / (crossings[-1] - crossings[0])
    assert f_sim == pytest.approx(exact, rel=5e-3)


def test_simulated_wheel_hop_frequency() -> None:
    """Release one front wheel: it rings near sqrt((k_m + k_u) / m_u) / 2 pi."""
    p = dataclasses.replace(PAPER, c_m_Ns_m=(0.0,) * 4, c_p_Ns_m=0.0)
    est = math.sqrt((p.k_m_N_m[0] + p.k_u_N_m[0]) / p.m_u_kg[0]) / (2 * math.pi)
    vm = VehicleModel(p, speed_m_s=10.0)
    vm.x[3] = 0.003
    zeros = np.zeros((20, 4))
    zu = np.concatenate([vm.advance(np.zeros(4), zeros, zeros, zeros).tire_deflection_m[:, 0]
                         for _ in range(500)])
    spec = np.abs(np.fft.rfft(zu * np.hanning(zu.size)))
    freqs = np.fft.rfftfreq(zu.size, 0.001)
    band = freqs > 5.0
    peak = freqs[band][np.argmax(spec[band])]
    assert peak == pytest.approx(est, rel=0.03)
