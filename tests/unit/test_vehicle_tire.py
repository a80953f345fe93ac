"""Magic Formula lateral tire: the vehicle model's lateral tire force against the formula.

The formula is written out here as the test oracle (the model evaluates it inline, per
wheel, for speed): its symmetry, slope at zero, peak and analytic slope are checked, then
the model's first lateral step against it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from plant_sim.params import PAPER
from plant_sim.vehicle import VehicleModel


def magic_formula(slip_rad: float, B: float, C: float, D: float, E: float) -> float:
    """Normalised lateral force (the oracle) ``Fy / Fz = D sin(C atan(B a - E (B a - atan(B a))))``.

    ``slip_rad`` is the slip angle ``a`` in rad; multiply by the vertical load (N) for
    the force. The result has the sign of the slip; the caller applies the force
    against the slip.
    """
    ba = B * slip_rad
    return D * math.sin(C * math.atan(ba - E * (ba - math.atan(ba))))


def magic_formula_with_slope(
    slip_rad: float, B: float, C: float, D: float, E: float
) -> tuple[float, float]:
    """``(Fy / Fz, d(Fy / Fz) / da)`` at slip angle ``a`` (rad); the slope is in 1/rad."""
    ba = B * slip_rad
    phi = ba - E * (ba - math.atan(ba))
    u = C * math.atan(phi)
    dphi = B * (1.0 - E + E / (1.0 + ba * ba))
    return D * math.sin(u), D * math.cos(u) * C / (1.0 + phi * phi) * dphi


def cornering_stiffness_per_load(B: float, C: float, D: float) -> float:
    """Slope ``d(Fy/Fz)/da`` at zero slip (1/rad): ``B C D``."""
    return B * C * D


T = PAPER.tire
COEFFS = (T.B, T.C, T.D, T.E)


@given(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False))
def test_odd_symmetry(a: float) -> None:
    assert magic_formula(-a, *COEFFS) == pytest.approx(-magic_formula(a, *COEFFS), abs=1e-15)
    assert abs(magic_formula(a, *COEFFS)) <= T.D + 1e-15


def test_slope_at_zero_is_bcd() -> None:
    h = 1e-7
    slope = (magic_formula(h, *COEFFS) - magic_formula(-h, *COEFFS)) / (2 * h)
    assert slope == pytest.approx(T.B * T.C * T.D, rel=1e-6)
    assert cornering_stiffness_per_load(T.B, T.C, T.D) == pytest.approx(19.0)
    assert magic_formula_with_slope(0.0, *COEFFS)[1] == pytest.approx(19.0, rel=1e-12)


def test_peak_is_d_at_the_derived_slip() -> None:
    """sin(C atan(x)) = 1 where C atan(x) = pi/2: x = B a - E (B a - atan(B a)) = tan(pi/2C)."""
    target = math.tan(math.pi / (2 * T.C))
    a_peak = brentq(lambda a: T.B * a - T.E * (T.B * a - math.atan(T.B * a)) - target, 1e-6, 5.0)
    assert magic_formula(a_peak, *COEFFS) == pytest.approx(T.D, rel=1e-12)
    grid = np.linspace(0.0, 1.0, 20001)
    values = np.array([magic_formula(a, *COEFFS) for a in grid])
    assert grid[np.argmax(values)] == pytest.approx(a_peak, abs=1e-3)
    assert values.max() == pytest.approx(T.D, rel=1e-9)
    # beyond the peak the force falls but stays positive over the useful range
    assert 0.0 < magic_formula(0.5, *COEFFS) < T.D


@pytest.mark.parametrize("a", [-0.3, -0.05, 0.0, 0.01, 0.1, 0.2, 0.6])
def test_analytic_slope_matches_finite_difference(a: float) -> None:
    value, slope = magic_formula_with_slope(a, *COEFFS)
    assert value == pytest.approx(magic_formula(a, *COEFFS), abs=1e-15)
    h = 1e-6
    fd = (magic_formula(a + h, *COEFFS) - magic_formula(a - h, *COEFFS)) / (2 * h)
    assert slope == pytest.approx(fd, rel=1e-5, abs=1e-6)


SPEED = 30.0 / 3.6  # m/s


def test_first_lateral_step_matches_tire_force_and_grows_with_load() -> None:
    """From rest, a lateral road rate y' under every wheel gives slip -y'/v and
    a_y = sum(MF(y'/v) Fz) / m_c: proportional to the vertical loads."""
    ydot = 0.05  # m/s
    results = []
    for m_p in (75.0, 300.0):  # a heavier driver loads the tires, m_c unchanged
        p = dataclasses.replace(PAPER, m_p_kg=m_p)
        vm = VehicleModel(p, speed_m_s=SPEED, dt_s=0.0001)
        zeros = np.zeros((1, 4))
        out = vm.advance(np.zeros(4), zeros, zeros, np.full((1, 4), ydot))
        t = p.tire
        expected = sum(vm.static_load_N) * magic_formula(ydot / SPEED, t.B, t.C, t.D, t.E)
        expected /= p.m_c_kg
        assert out.lateral[0] == pytest.approx(expected, rel=0.02)
        results.append(out.lateral[0])
    assert results[1] > results[0] * 1.05
