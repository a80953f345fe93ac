"""The paper's bump: shape, timing, rear delay, derivative."""

from __future__ import annotations

import numpy as np
import pytest

from plant_sim.params import PAPER
from plant_sim.roads import BumpConfig, BumpRoad, make_road

V = 30.0 / 3.6


def test_default_bump_matches_paper_numbers() -> None:
    road = make_road("bump", duration_s=3.0)
    assert road.speed_m_s == pytest.approx(V)
    s = road.sample(1e-4, 30000)
    delay = PAPER.wheelbase_m / V
    # Peak 0.095 m at mid-pulse (0.5 s start + 0.2 s) on both front wheels, rear later.
    assert s.z_m.max() == pytest.approx(0.095, abs=1e-9)
    i_front = np.argmax(s.z_m[:, 0])
    assert s.t_s[i_front] == pytest.approx(0.7, abs=1e-4)
    assert s.t_s[np.argmax(s.z_m[:, 2])] == pytest.approx(0.7 + delay, abs=1e-4)
    np.testing.assert_array_equal(s.z_m[:, 0], s.z_m[:, 1])  # left and right together
    # Zero before 0.5 s and after 0.9 s under the front wheels; lasts 0.4 s.
    nonzero = s.t_s[s.z_m[:, 0] > 1e-12]
    assert nonzero.min() == pytest.approx(0.5, abs=2e-4)
    assert nonzero.max() == pytest.approx(0.9, abs=2e-4)
    assert np.all(s.y_m == 0.0)


def test_one_minus_cos_formula_and_derivative() -> None:
    road = BumpRoad(BumpConfig(start_s=0.2), speed_m_s=V, duration_s=2.0)
    t = np.linspace(0.2, 0.6, 41)
    expected = 0.095 / 2 * (1 - np.cos(2 * np.pi * (t - 0.2) / 0.4))
    np.testing.assert_allclose(road.heights(t)[:, 0], expected, atol=1e-12)
    rate = road.heights_rate(t)[:, 0]
    np.testing.assert_allclose(rate, 0.095 / 2 * 2 * np.pi / 0.4 * np.sin(2 * np.pi * (t - 0.2)
                                                                           / 0.4), atol=1e-10)
    assert road.rear_end_s() == pytest.approx(0.6 + PAPER.wheelbase_m / V)


def test_half_sine_and_start_time() -> None:
    road = make_road("bump", duration_s=3.0, bump_shape="half-sine", bump_start_s=1.0)
    t = np.array([0.99, 1.1, 1.2, 1.3, 1.41])
    z = road.heights(t)[:, 1]
    np.testing.assert_allclose(z, [0.0, 0.095 * np.sin(np.pi / 4), 0.095,
                                   0.095 * np.sin(3 * np.pi / 4), 0.0], atol=1e-12)


def test_rear_delay_exact() -> None:
    road = make_road("bump", duration_s=3.0, speed_kmh=45.0)
    t = np.linspace(0.0, 2.0, 501)
    d = PAPER.wheelbase_m / road.speed_m_s
    np.testing.assert_allclose(road.heights(t + d)[:, 2:], road.heights(t)[:, :2], atol=1e-12)


def test_bad_bump_config() -> None:
    with pytest.raises(ValueError, match="duration"):
        BumpConfig(duration_s=0.0)
    with pytest.raises(ValueError, match="shape"):
        BumpConfig(shape="square")  # type: ignore[arg-type]
