"""Time integration: 1 ms against 0.1 ms on bump roads, bump stops, lift-off, lateral response.

The roads are built here: a 1-cos bump of height ``amp`` and duration ``dur`` (s) under
each wheel, the rear wheels delayed by wheelbase / speed, sampled at mid-step as the model
asks; optionally a 1-cos lateral track displacement ``y_e`` with its rate.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from plant_sim.params import PAPER, VehicleParams
from plant_sim.vehicle import StepOutputs, VehicleModel

SPEED = 30.0 / 3.6  # the paper's bump speed, m/s


@dataclass(frozen=True)
class Bump:
    right_m: float = 0.0  # height under FR, RR
    left_m: float = 0.0  # height under FL, RL
    dur_s: float = 0.4
    start_s: float = 0.1
    lat_right_m: float = 0.0  # lateral track displacement amplitude
    lat_left_m: float = 0.0


def one_minus_cos(t: np.ndarray, amp: float, dur: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.clip(t / dur, 0.0, 1.0)
    inside = (t > 0.0) & (t < dur)
    return (amp * 0.5 * (1.0 - np.cos(2 * np.pi * s)),
            np.where(inside, amp * np.pi / dur * np.sin(2 * np.pi * s), 0.0))


def road(b: Bump, p: VehicleParams, dt: float, n: int) -> tuple[np.ndarray, ...]:
    t = (np.arange(n) + 0.5) * dt  # mid-step
    z, zd, yd = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    for i in range(4):
        delay = b.start_s + (p.wheelbase_m / SPEED if i >= 2 else 0.0)
        right = i % 2 == 0
        z[:, i], zd[:, i] = one_minus_cos(t - delay, b.right_m if right else b.left_m, b.dur_s)
        _, yd[:, i] = one_minus_cos(t - delay, b.lat_right_m if right else b.lat_left_m,
                                    b.dur_s)
    return z, zd, yd


def simulate(p: VehicleParams, b: Bump, dt: float, seconds: float,
             force: np.ndarray | None = None) -> tuple[StepOutputs, VehicleModel]:
    n = int(round(seconds / dt))
    block = int(round(0.02 / dt))  # 20 ms blocks, as the control loop will call it
    z, zd, yd = road(b, p, dt, n)
    vm = VehicleModel(p, speed_m_s=SPEED, dt_s=dt)
    f = np.zeros(4) if force is None else force
    outs = [vm.advance(f, z[k:k + block], zd[k:k + block], yd[k:k + block])
            for k in range(0, n, block)]
    return StepOutputs(*(np.concatenate([getattr(o, name) for o in outs])
                         for name in StepOutputs.__dataclass_fields__)), vm


def max_rel_error(coarse: np.ndarray, fine: np.ndarray, dt_c: float, dt_f: float,
                  mid: bool = False) -> float:
    """Max |coarse - fine| over the peak of fine, fine resampled at the coarse times."""
    shift = 0.5 if mid else 1.0  # vertical outputs at step end, lateral at mid-step
    tc = (np.arange(coarse.size) + shift) * dt_c
    tf = (np.arange(fine.size) + shift) * dt_f
    ref = np.interp(tc, tf, fine)
    return float(np.max(np.abs(coarse - ref)) / np.max(np.abs(fine)))


SIGNALS = ("heave", "pitch", "roll", "driver")


def converge(p: VehicleParams, b: Bump, seconds: float) -> tuple[dict[str, float], VehicleModel]:
    c, vm_c = simulate(p, b, 0.001, seconds)
    f, vm_f = simulate(p, b, 0.0001, seconds)
    errors = {s: max_rel_error(getattr(c, s), getattr(f, s), 0.001, 0.0001) for s in SIGNALS}
    for s in ("lateral", "yaw"):
        if np.any(getattr(f, s)):
            errors[s] = max_rel_error(getattr(c, s), getattr(f, s), 0.001, 0.0001, mid=True)
    # both resolutions see the same events (counted in steps of their own dt)
    for kind in ("bump_stop_steps", "lift_off_steps"):
        t_c = np.array(getattr(vm_c.events, kind)) * 0.001
        t_f = np.array(getattr(vm_f.events, kind)) * 0.0001
        np.testing.assert_allclose(t_c, t_f, atol=0.01 + 0.05 * t_f.max())
    return errors, vm_c


def test_linear_bump_converges() -> None:
    errors, vm = converge(PAPER, Bump(right_m=0.03, left_m=0.02), 2.0)
    assert sum(vm.events.bump_stop_steps) == 0 and sum(vm.events.lift_off_steps) == 0
    for s in SIGNALS:
        assert errors[s] < 2e-3, errors


def test_paper_bump_with_lift_off_converges() -> None:
    """The paper's 0.095 m, 0.4 s bump at 30 km/h lifts the rear tires (passive car)."""
    errors, vm = converge(PAPER, Bump(right_m=0.095, left_m=0.095), 2.0)
    assert sum(vm.events.lift_off_steps) > 0
    for s in SIGNALS:
        assert errors[s] < 1e-2, errors


def test_sharp_bump_with_bump_stops_converges() -> None:
    errors, vm = converge(PAPER, Bump(right_m=0.2, left_m=0.12, dur_s=0.1), 1.5)
    assert min(vm.events.bump_stop_steps[:2]) > 0 and min(vm.events.lift_off_steps) > 0
    for s in SIGNALS:
        assert errors[s] < 2e-2, errors


def test_lateral_response_converges_with_vertical_load_coupling() -> None:
    b = Bump(right_m=0.04, left_m=0.0, lat_right_m=0.02, lat_left_m=0.015)
    errors, _ = converge(PAPER, b, 2.0)
    assert errors["lateral"] < 5e-3 and errors["yaw"] < 5e-3, errors
    for s in SIGNALS:
        assert errors[s] < 2e-3, errors


# --- bump stop and lift-off -------------------------------------------------------------

def test_large_bump_engages_stops_and_lifts_tires() -> None:
    p = PAPER
    out, vm = simulate(p, Bump(right_m=0.2, left_m=0.2, dur_s=0.1), 0.001, 2.0)
    lim = p.travel_limit_m
    assert all(c > 0 for c in vm.events.bump_stop_steps)
    assert all(c > 0 for c in vm.events.lift_off_steps)
    # counters are the per-step flags, and the flags mark travel beyond the limit
    assert list(out.bump_stop.sum(axis=0)) == vm.events.bump_stop_steps
    assert list(out.lift_off.sum(axis=0)) == vm.events.lift_off_steps
    prev_travel = np.vstack([np.zeros(4), out.travel_m[:-1]])
    np.testing.assert_array_equal(out.bump_stop, np.abs(prev_travel) > lim)
    # tire load never negative, zero while lifted
    assert np.min(out.tire_load_N) >= 0.0
    assert np.sum(out.tire_load_N == 0.0) > 0
    # the stiff stop limits the overshoot: compare with the same car without stops
    free, _ = simulate(dataclasses.replace(p, bump_stop_k_N_m=0.0),
                       Bump(right_m=0.2, left_m=0.2, dur_s=0.1), 0.001, 2.0)
    over = np.max(np.abs(out.travel_m)) - lim
    over_free = np.max(np.abs(free.travel_m)) - lim
    assert 0.0 < over < 0.6 * over_free  # measured: 52 mm vs 116 mm without stops
    assert np.max(np.abs(out.travel_m)) < 2.0 * lim


def test_stiffer_stop_limits_travel_more() -> None:
    b = Bump(right_m=0.2, left_m=0.2, dur_s=0.1)
    soft, _ = simulate(dataclasses.replace(PAPER, bump_stop_k_N_m=1e5), b, 0.001, 1.0)
    hard, _ = simulate(dataclasses.replace(PAPER, bump_stop_k_N_m=2e6), b, 0.001, 1.0)
    assert np.max(np.abs(hard.travel_m)) < np.max(np.abs(soft.travel_m))


def test_small_road_has_no_events() -> None:
    out, vm = simulate(PAPER, Bump(right_m=0.01, left_m=0.008, lat_right_m=0.005), 0.001, 2.0)
    assert vm.events.bump_stop_steps == [0] * 4 and vm.events.lift_off_steps == [0] * 4
    assert not out.bump_stop.any() and not out.lift_off.any()
    assert np.min(out.tire_load_N) > 0.0


def test_reset_returns_to_rest_and_clears_counters() -> None:
    _, vm = simulate(PAPER, Bump(right_m=0.2, left_m=0.2, dur_s=0.1), 0.001, 0.8)
    assert sum(vm.events.lift_off_steps) > 0
    vm.reset()
    assert vm.events.bump_stop_steps == [0] * 4 and vm.events.lift_off_steps == [0] * 4
    zeros = np.zeros((5, 4))
    out = vm.advance(np.zeros(4), zeros, zeros, zeros)
    np.testing.assert_allclose(out.heave, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.tire_load_N, np.broadcast_to(vm.static_load_N, (5, 4)))


# --- lateral ---------------------------------------------------------------------------

def test_lateral_excitation_gives_a_stable_response() -> None:
    b = Bump(lat_right_m=0.02, lat_left_m=0.02)
    out, vm = simulate(PAPER, b, 0.001, 4.0)
    active = slice(100, 900)  # excitation under some wheel between 0.1 s and ~0.84 s
    assert np.max(np.abs(out.lateral[active])) > 0.1  # m/s^2
    assert np.max(np.abs(out.yaw[active])) > 0.01  # rad/s^2
    assert np.all(out.heave == 0.0)  # lateral forces do not feed back (Eqs. 1, 3, 4)
    # after the excitation the response decays (the tire lag is stable)
    assert np.max(np.abs(out.lateral[-500:])) < 1e-6 * np.max(np.abs(out.lateral))
    assert abs(vm.lat[0]) < 1e-6 and abs(vm.lat[1]) < 1e-6
