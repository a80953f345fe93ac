"""Bad input to the vehicle model: clear ValueError, never silent garbage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sim.params import PAPER
from plant_sim.vehicle import VehicleModel

ZEROS = np.zeros((20, 4))


@pytest.mark.parametrize("speed", [0.0, -5.0, math.nan, math.inf])
def test_bad_speed(speed: float) -> None:
    with pytest.raises(ValueError, match="speed"):
        VehicleModel(PAPER, speed_m_s=speed)


@pytest.mark.parametrize("dt", [0.0, -0.001, 0.002, 0.02, math.nan])
def test_bad_step(dt: float) -> None:
    with pytest.raises(ValueError, match="step"):
        VehicleModel(PAPER, speed_m_s=10.0, dt_s=dt)


@pytest.mark.parametrize("force", [[math.nan, 0, 0, 0], [0, math.inf, 0, 0], [0, 0, 0],
                                   [[0, 0, 0, 0]]])
def test_bad_force(force: list[float]) -> None:
    vm = VehicleModel(PAPER, speed_m_s=10.0)
    with pytest.raises(ValueError, match="force"):
        vm.advance(np.array(force, dtype=float), ZEROS, ZEROS, ZEROS)


def test_bad_road_arrays() -> None:
    vm = VehicleModel(PAPER, speed_m_s=10.0)
    f = np.zeros(4)
    bad = ZEROS.copy()
    bad[3, 2] = math.nan
    with pytest.raises(ValueError, match="road_z_m is not finite"):
        vm.advance(f, bad, ZEROS, ZEROS)
    inf = ZEROS.copy()
    inf[0, 0] = math.inf
    with pytest.raises(ValueError, match="road_ydot_m_s is not finite"):
        vm.advance(f, ZEROS, ZEROS, inf)
    with pytest.raises(ValueError, match="shape"):
        vm.advance(f, np.zeros(4), np.zeros(4), np.zeros(4))  # (4,) is not (n, 4)
    with pytest.raises(ValueError, match="shape"):
        vm.advance(f, ZEROS, np.zeros((19, 4)), ZEROS)
    with pytest.raises(ValueError, match="shape"):
        vm.advance(f, np.zeros((0, 4)), np.zeros((0, 4)), np.zeros((0, 4)))
    with pytest.raises(ValueError, match="shape"):
        vm.advance(f, np.zeros((20, 3)), np.zeros((20, 3)), np.zeros((20, 3)))
    # nothing was integrated by the rejected calls
    assert np.all(vm.x == 0.0) and vm.lat == [0.0, 0.0]


def test_long_block_equals_short_blocks() -> None:
    """Splitting a request into blocks (internal limit) does not change the result."""
    rng = np.random.default_rng(3)
    z = np.cumsum(rng.normal(0.0, 2e-4, (230, 4)), axis=0)
    zd = np.gradient(z, 0.001, axis=0)
    yd = 0.1 * zd
    f = np.array([100.0, -50.0, 20.0, 0.0])
    a = VehicleModel(PAPER, speed_m_s=16.0)
    b = VehicleModel(PAPER, speed_m_s=16.0)
    one = a.advance(f, z, zd, yd)
    many = [b.advance(f, z[k:k + 7], zd[k:k + 7], yd[k:k + 7]) for k in range(0, 230, 7)]
    for name in ("heave", "pitch", "roll", "driver", "lateral", "yaw"):
        np.testing.assert_allclose(getattr(one, name),
                                   np.concatenate([getattr(m, name) for m in many]),
                                   rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-15)
