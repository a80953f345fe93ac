"""Online redesign rounds (paper Sect. 4.3): the per-round designs are real, the benchmark
reports the issue's keys."""

from __future__ import annotations

import numpy as np
import pytest

from design.calibrate import DesignSettings
from design.online import (
    center_round,
    centralized_round,
    local_round,
    mass_estimates,
    quarter_cars,
    with_mass,
)
from design.quarter_car import continuous_model
from plant_sim.params import PAPER
from plant_sim.vehicle import discretize


@pytest.mark.parametrize("scale", [0.8, 1.0, 1.2])
@pytest.mark.parametrize("wheel", [0, 2])  # front H-infinity, rear LQG
def test_online_local_gains_stabilise_the_quarter_car(scale: float, wheel: int) -> None:
    s = DesignSettings()
    qc = quarter_cars(with_mass(PAPER, PAPER.m_c_kg * scale))[wheel]
    strategy = "hinf" if wheel < 2 else "lqg"
    K, L = local_round(qc, s.local, 0.02, strategy)
    A, B, _ = continuous_model(qc, s.local.road_leak_1_s)
    Ad, Bd = discretize(A, B, 0.02)
    Ad[5, 5] = s.local.ref_markov
    # the road and reference states are uncontrollable by design: check the car's modes
    rho = max(abs(np.linalg.eigvals((Ad - Bd @ K)[:4, :4])))
    assert rho < 1.0
    assert np.all(np.isfinite(L))


def test_center_and_centralized_rounds_follow_the_mass_estimate() -> None:
    s = DesignSettings()
    lo, hi = (with_mass(PAPER, m) for m in (600.0, 900.0))
    a = center_round(lo, 0.02, s.reference, s.design_speed_m_s)
    b = center_round(hi, 0.02, s.reference, s.design_speed_m_s)
    assert b.masses_kg.sum() == pytest.approx(900.0) and a.masses_kg.sum() == pytest.approx(600.0)
    assert not np.allclose(a.reference_Ad, b.reference_Ad)
    Ka, _ = centralized_round(lo, s.central, 0.02)
    Kb, _ = centralized_round(hi, s.central, 0.02)
    assert Ka.shape == (4, 20) and not np.allclose(Ka, Kb)
    m = mass_estimates(PAPER, 200)
    assert min(m) == pytest.approx(0.8 * PAPER.m_c_kg, rel=1e-3)
    assert max(m) == pytest.approx(1.2 * PAPER.m_c_kg, rel=1e-3)


@pytest.mark.process
def test_online_bench_reports_the_issue_keys() -> None:
    from hil.bench.online import run_online_bench

    o = run_online_bench(3, parallel=True)
    for key in ("center_us", "local_us", "locals_sequential_us", "centralized_us",
                "ratio_parallel", "ratio_sequential", "locals_parallel_measured_us"):
        assert o[key] > 0.0, key
    assert o["ratio_parallel"] == pytest.approx((o["center_us"] + o["local_us"])
                                                / o["centralized_us"])
    assert o["locals_sequential_us"] >= o["local_us"] * 0.9
    assert o["paper"]["4wics_s"] == 1.163 and o["paper"]["traditional_s"] == 3.954
