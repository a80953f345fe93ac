"""Magic Formula lateral tire: symmetry, slope at zero, peak, and the analytic slope."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from plant_sim.params import PAPER
from plant_sim.tire import cornering_stiffness_per_load, magic_formula, magic_formula_with_slope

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
