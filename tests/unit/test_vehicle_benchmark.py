"""Plant speed: 60 s of road at 1 kHz in blocks of 20 steps (the 50 Hz control cycle).

A benchmark, not a pass/fail timing test: run with
``.venv/bin/pytest tests/unit/test_vehicle_benchmark.py --benchmark-enable`` to get timings.
The offline 60 s run including controllers must stay under 2 s; the plant's share is
reported here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from plant_sim.params import PAPER
from plant_sim.vehicle import VehicleModel

DT, SECONDS, BLOCK = 0.001, 60.0, 20


def rough_road(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random-walk road of a few cm with lateral excitation (no bump stops, no lift-off)."""
    rng = np.random.default_rng(7)
    z = np.cumsum(rng.normal(0.0, 1e-4, (n, 4)), axis=0)
    z -= np.linspace(z[0], z[-1], n)  # no drift
    zd = np.gradient(z, DT, axis=0)
    return z, zd, 0.1 * zd


def run_60s(z: np.ndarray, zd: np.ndarray, yd: np.ndarray) -> VehicleModel:
    vm = VehicleModel(PAPER, speed_m_s=60.0 / 3.6, dt_s=DT)
    f = np.zeros(4)
    for k in range(0, z.shape[0], BLOCK):
        out = vm.advance(f, z[k:k + BLOCK], zd[k:k + BLOCK], yd[k:k + BLOCK])
    assert np.all(np.isfinite(out.heave)) and np.all(np.isfinite(out.lateral))
    return vm


@pytest.mark.slow
def test_plant_60s_at_1khz(benchmark: Any) -> None:
    z, zd, yd = rough_road(int(SECONDS / DT))
    vm = benchmark.pedantic(run_60s, args=(z, zd, yd), rounds=3, iterations=1)
    assert np.all(np.isfinite(vm.x))
