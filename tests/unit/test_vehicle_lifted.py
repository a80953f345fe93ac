"""Lifted blocks equal step-by-step integration: the same modes at the same ticks, states
and plant-rate outputs to 1e-12 relative (rounding only), in the nominal mode and through
bump stops and lift-off.

The reference here steps one tick at a time with the mode matrices of the model
(``x+ = Ad x + Bd_susp (u + const) + Bd_wheel w``, the mode decided at each step start),
which is how the model is defined.
"""

from __future__ import annotations

import numpy as np
import pytest

from plant_sim.params import PAPER
from plant_sim.vehicle import MAX_BLOCK, N_DOF, StepOutputs, VehicleModel

REL = 1e-12
SPEED = 30.0 / 3.6


def reference(vm: VehicleModel, force: np.ndarray, z: np.ndarray, zdot: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States after each step, bump-stop and lift-off flags, one tick at a time."""
    m = vm.model
    x = vm.x.copy()
    limit, static = vm.params.travel_limit_m, vm.static_load_N
    k_u, c_u = np.array(vm.params.k_u_N_m), np.array(vm.params.c_u_Ns_m)
    zu, zud = [3, 4, 5, 6], [N_DOF + 3, N_DOF + 4, N_DOF + 5, N_DOF + 6]
    X, bump, lifted = [], [], []
    for k in range(z.shape[0]):
        travel = m.travel_rows @ x[:N_DOF]
        side = (travel > limit).astype(int) - (travel < -limit).astype(int)
        up = static + k_u * (z[k] - x[zu]) + c_u * (zdot[k] - x[zud]) < 0.0
        Ad, Bs, Bw, const = vm._mode((*side.tolist(), *up.astype(int).tolist()))
        w = np.where(up, -static, k_u * z[k] + c_u * zdot[k])
        x = Ad @ x + Bs @ (force + const) + Bw @ w
        X.append(x)
        bump.append(side != 0)
        lifted.append(up)
    return np.array(X), np.array(bump), np.array(lifted)


def bump_road(n: int, amp: float, dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A 1-cos bump of ``amp`` (m) over 0.4 s under each wheel, the rear delayed."""
    t = (np.arange(n) + 0.5) * dt
    z, zd = np.zeros((n, 4)), np.zeros((n, 4))
    for i in range(4):
        s = t - 0.1 - (PAPER.wheelbase_m / SPEED if i >= 2 else 0.0)
        phase = np.clip(s / 0.4, 0.0, 1.0)
        z[:, i] = amp * (1.0 + 0.2 * (i % 2)) * 0.5 * (1 - np.cos(2 * np.pi * phase))
        zd[:, i] = np.where((s > 0) & (s < 0.4), amp * (1.0 + 0.2 * (i % 2)) * np.pi / 0.4
                            * np.sin(2 * np.pi * phase), 0.0)
    return z, zd


def run_both(z: np.ndarray, zd: np.ndarray, forces: np.ndarray, block: int
             ) -> tuple[StepOutputs, np.ndarray, np.ndarray, np.ndarray, VehicleModel]:
    """The model in blocks of ``block`` steps and the reference, force held per block."""
    vm = VehicleModel(PAPER, speed_m_s=SPEED)
    ref = VehicleModel(PAPER, speed_m_s=SPEED)
    outs, Xs, bumps, lifts = [], [], [], []
    yd = np.zeros_like(z)
    for j, k in enumerate(range(0, z.shape[0], block)):
        f = forces[j % len(forces)]
        X, b, lo = reference(ref, f, z[k:k + block], zd[k:k + block])
        ref.x = X[-1]
        Xs.append(X)
        bumps.append(b)
        lifts.append(lo)
        outs.append(vm.advance(f, z[k:k + block], zd[k:k + block], yd[k:k + block]))
    out = StepOutputs(*(np.concatenate([getattr(o, name) for o in outs])
                        for name in StepOutputs.__dataclass_fields__))
    return out, np.concatenate(Xs), np.concatenate(bumps), np.concatenate(lifts), vm


def assert_close(got: np.ndarray, want: np.ndarray) -> None:
    scale = float(np.max(np.abs(want)))
    assert scale > 0.0
    err = float(np.max(np.abs(got - want)))
    assert err <= REL * scale, f"max error {err:.3g} = {err / scale:.3g} of the series scale"


def check_states(out: StepOutputs, X: np.ndarray, vm: VehicleModel, z: np.ndarray) -> None:
    m = vm.model
    assert_close(out.travel_m, X[:, :N_DOF] @ m.travel_rows.T)
    assert_close(out.travel_rate_m_s, X[:, N_DOF:] @ m.travel_rows.T)
    assert_close(out.tire_deflection_m, z - X[:, 3:7])
    assert_close(vm.x, X[-1])


@pytest.mark.parametrize("block", [MAX_BLOCK, 7, 1, 53])
def test_nominal_blocks_equal_stepping(block: int) -> None:
    rng = np.random.default_rng(1)
    n = 600
    z = np.cumsum(rng.normal(0.0, 5e-5, (n, 4)), axis=0)
    zd = np.gradient(z, 0.001, axis=0)
    forces = rng.normal(0.0, 200.0, (40, 4))
    out, X, bump, lifted, vm = run_both(z, zd, forces, block)
    assert not bump.any() and not lifted.any()  # stays in the nominal mode
    check_states(out, X, vm, z)


@pytest.mark.parametrize("block", [MAX_BLOCK, 7, 3])
def test_mode_changes_at_the_same_ticks_as_stepping(block: int) -> None:
    z, zd = bump_road(1500, 0.15)
    forces = np.array([[300.0, -200.0, 150.0, -100.0], [-400.0, 250.0, 0.0, 500.0]])
    out, X, bump, lifted, vm = run_both(z, zd, forces, block)
    assert bump.any() and lifted.any()  # both kinds of event, several times
    assert np.array_equal(out.bump_stop, bump) and np.array_equal(out.lift_off, lifted)
    assert vm.events.bump_stop_steps == bump.sum(axis=0).tolist()
    assert vm.events.lift_off_steps == lifted.sum(axis=0).tolist()
    changes = np.flatnonzero(np.any(np.diff(np.hstack([bump, lifted]), axis=0), axis=1))
    assert len(changes) >= 6
    assert any((c + 1) % block for c in changes)  # switches inside blocks, not only at ends
    check_states(out, X, vm, z)
    assert float(np.min(out.tire_load_N)) == 0.0 and out.tire_load_N[lifted].max() >= 0.0


def test_warm_modes_lifts_every_mode_and_changes_nothing() -> None:
    z, zd = bump_road(800, 0.15)
    yd = 0.05 * zd
    f = np.array([200.0, -100.0, 50.0, 0.0])
    cold = VehicleModel(PAPER, speed_m_s=SPEED)
    warm = VehicleModel(PAPER, speed_m_s=SPEED)
    warm.warm_modes()
    assert len(warm._lifted) == 16 + 81 - 1  # lift-off and bump-stop modes (nominal once)
    for k in range(0, 800, 20):
        a = cold.advance(f, z[k:k + 20], zd[k:k + 20], yd[k:k + 20])
        b = warm.advance(f, z[k:k + 20], zd[k:k + 20], yd[k:k + 20])
        for name in StepOutputs.__dataclass_fields__:
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(cold.x, warm.x) and cold.lat == warm.lat


def test_reset_forgets_the_mode() -> None:
    z, zd = bump_road(400, 0.09)
    vm = VehicleModel(PAPER, speed_m_s=SPEED)
    zero = np.zeros(4)
    for k in range(0, 400, 20):
        vm.advance(zero, z[k:k + 20], zd[k:k + 20], np.zeros((20, 4)))
    vm.reset()
    fresh = VehicleModel(PAPER, speed_m_s=SPEED)
    flat = np.zeros((20, 4))
    a, b = vm.advance(zero, flat, flat, flat), fresh.advance(zero, flat, flat, flat)
    assert np.array_equal(a.heave, b.heave) and np.array_equal(vm.x, fresh.x)
