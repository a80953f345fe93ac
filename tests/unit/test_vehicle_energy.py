"""Energy and force balance of the vehicle model, from the paper's geometry (Eqs. 1-5, 11-14).

The energy and the generalized forces are rebuilt here from the parameters and the state
layout ``x = [z_c, theta, phi, z_u1..z_u4, z_p, and their rates]``; they do not use the
model's matrices.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant_sim.params import PAPER, VehicleParams
from plant_sim.vehicle import StepOutputs, VehicleModel

UNDAMPED = dataclasses.replace(PAPER, c_m_Ns_m=(0.0,) * 4, c_p_Ns_m=0.0, c_u_Ns_m=(0.0,) * 4)


def corner_heights(p: VehicleParams, q: np.ndarray) -> np.ndarray:
    """Body corner heights (Eqs. 11-14): front -l_f theta, rear +l_r theta, right +l_1 phi."""
    zc, th, ph = q[..., 0], q[..., 1], q[..., 2]
    return np.stack([zc - p.l_f_m * th + p.l_1_m * ph, zc - p.l_f_m * th - p.l_2_m * ph,
                     zc + p.l_r_m * th + p.l_1_m * ph, zc + p.l_r_m * th - p.l_2_m * ph], -1)


def seat_height(p: VehicleParams, q: np.ndarray) -> np.ndarray:
    """Seat attachment, l_4 ahead of and l_3 left of the CG (moment arms of Eqs. 3, 4)."""
    return q[..., 0] - p.l_4_m * q[..., 1] - p.l_3_m * q[..., 2]


def energy(p: VehicleParams, x: np.ndarray, road_z: np.ndarray | None = None) -> float:
    """Kinetic + spring energy about static equilibrium (gravity cancels the preloads)."""
    q, v = x[:8], x[8:]
    masses = np.array([p.m_c_kg, p.I_y_kgm2, p.I_x_kgm2, *p.m_u_kg, p.m_p_kg])
    kinetic = 0.5 * float(np.sum(masses * v * v))
    travel = corner_heights(p, q) - q[3:7]
    tire = (np.zeros(4) if road_z is None else road_z) - q[3:7]
    seat = q[7] - seat_height(p, q)
    spring = 0.5 * (np.sum(np.array(p.k_m_N_m) * travel ** 2)
                    + np.sum(np.array(p.k_u_N_m) * tire ** 2) + p.k_p_N_m * seat ** 2)
    return kinetic + float(spring)


def initial_state() -> np.ndarray:
    x = np.zeros(16)
    x[:8] = [0.006, 0.003, -0.004, 0.002, -0.003, 0.001, 0.002, 0.004]
    x[8:] = [0.02, -0.01, 0.03, 0.05, 0.0, -0.04, 0.02, 0.0]
    return x


def free_run(p: VehicleParams, seconds: float) -> tuple[list[float], VehicleModel]:
    vm = VehicleModel(p, speed_m_s=15.0)
    vm.x = initial_state()
    zeros = np.zeros((20, 4))
    energies = [energy(p, vm.x)]
    for _ in range(int(round(seconds / 0.02))):
        out = vm.advance(np.zeros(4), zeros, zeros, zeros)
        np.testing.assert_allclose(out.travel_m[-1], corner_heights(p, vm.x[:8]) - vm.x[3:7],
                                   atol=1e-15)
        energies.append(energy(p, vm.x))
    return energies, vm


def test_undamped_free_vibration_conserves_energy() -> None:
    energies, vm = free_run(UNDAMPED, 10.0)
    e = np.array(energies)
    assert e[0] > 1.0  # a real vibration (J)
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-9
    assert vm.events.bump_stop_steps == [0] * 4 and vm.events.lift_off_steps == [0] * 4


def test_damped_free_vibration_loses_energy_monotonically() -> None:
    energies, _ = free_run(PAPER, 5.0)
    e = np.array(energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < 1e-3 * e[0]


def bump_run(p: VehicleParams, force: np.ndarray) -> tuple[list[StepOutputs], VehicleModel]:
    """A sharp 0.2 m bump on the right, 0.15 m on the left: stops and lift-off engage."""
    dt, v = 0.001, 8.0
    vm = VehicleModel(p, speed_m_s=v, dt_s=dt)
    n = 2500
    t = (np.arange(n) + 0.5) * dt
    z = np.zeros((n, 4))
    zd = np.zeros((n, 4))
    for i, (amp, delay) in enumerate([(0.2, 0.0), (0.15, 0.0), (0.2, p.wheelbase_m / v),
                                      (0.15, p.wheelbase_m / v)]):
        s = np.clip((t - 0.1 - delay) / 0.1, 0.0, 1.0)
        z[:, i] = amp * 0.5 * (1 - np.cos(2 * np.pi * s))
        zd[:, i] = np.where((s > 0) & (s < 1), amp * np.pi / 0.1 * np.sin(2 * np.pi * s), 0.0)
    outs = [vm.advance(force, z[k:k + 20], zd[k:k + 20], np.zeros((20, 4)))
            for k in range(0, n, 20)]
    return outs, vm


def test_force_balance_every_step_including_stops_and_lift_off() -> None:
    """Eqs. 1, 3, 4 for the body, the driver's F_p = m_p z_p'', and each wheel."""
    p = PAPER
    force = np.array([300.0, -200.0, 150.0, -100.0])  # actuators: up on body, down on wheel
    outs, vm = bump_run(p, force)
    o = StepOutputs(*(np.concatenate([getattr(x, f) for x in outs])
                      for f in StepOutputs.__dataclass_fields__))
    assert sum(vm.events.bump_stop_steps) > 0 and sum(vm.events.lift_off_steps) > 0
    d, dd = o.travel_m, o.travel_rate_m_s
    lim = p.travel_limit_m
    stop = -p.bump_stop_k_N_m * (np.maximum(d - lim, 0.0) + np.minimum(d + lim, 0.0))
    # suspension force up on the body (deviation from static): spring, damper, actuator, stop
    S = -np.array(p.k_m_N_m) * d - np.array(p.c_m_Ns_m) * dd + o.force_N + stop
    Fp = p.m_p_kg * o.driver  # seat force up on the driver = down on the body
    scale = np.max(np.abs(S))
    heave = p.m_c_kg * o.heave - (S.sum(axis=1) - Fp)
    pitch = p.I_y_kgm2 * o.pitch - (-p.l_f_m * (S[:, 0] + S[:, 1])
                                    + p.l_r_m * (S[:, 2] + S[:, 3]) + p.l_4_m * Fp)
    roll = p.I_x_kgm2 * o.roll - (p.l_1_m * (S[:, 0] + S[:, 2])
                                  - p.l_2_m * (S[:, 1] + S[:, 3]) + p.l_3_m * Fp)
    static = vm.static_load_N  # checked against hand statics in test_vehicle_derivation
    wheels = np.array(p.m_u_kg) * o.unsprung_acc - ((o.tire_load_N - static) - S)
    assert np.max(np.abs(heave)) < 1e-9 * scale
    assert np.max(np.abs(pitch)) < 1e-9 * scale * p.wheelbase_m
    assert np.max(np.abs(roll)) < 1e-9 * scale * p.track_m
    assert np.max(np.abs(wheels)) < 1e-9 * scale
    # the tire force is the linear spring while in contact and zero when lifted
    assert np.min(o.tire_load_N) >= 0.0
    contact = o.tire_load_N > 0.0
    spring = static + np.array(p.k_u_N_m) * o.tire_deflection_m
    np.testing.assert_allclose(o.tire_load_N[contact], spring[contact], rtol=1e-9, atol=1e-6)
    assert np.all(spring[~contact] <= 1e-6)
    # corner accelerations follow the rigid-body geometry
    acc = corner_heights(p, np.stack([o.heave, o.pitch, o.roll], -1))
    np.testing.assert_allclose(o.corner_sprung_acc, acc, rtol=1e-9, atol=1e-9 * scale)
