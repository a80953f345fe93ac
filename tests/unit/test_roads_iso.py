"""ISO 8608 random roads: PSD level (one-sided), variance, delays, derivatives, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from plant_sim.params import PAPER
from plant_sim.roads import (
    ISO_N0_CYC_M,
    IsoRoad,
    IsoRoadConfig,
    WhiteNoiseRoad,
    WhiteNoiseRoadConfig,
    iso_gd_n0,
    make_road,
)

V = 60.0 / 3.6
GD_C = 256e-6  # class C geometric mean, m^3 (ISO 8608 table, independent of the code)


def _iso(n: np.ndarray) -> np.ndarray:
    return GD_C * (n / 0.1) ** -2


def _one_period(road: IsoRoad, m: int = 20000):
    """Sample exactly one repeat period on m points: returns (dx, samples)."""
    dx = road.period_m / m
    return dx, road.sample(dx / road.speed_m_s, m)


def test_class_values_follow_iso_table() -> None:
    # ISO 8608 geometric means: A 16e-6, C 256e-6, H 262144e-6 m^3
    assert iso_gd_n0("A") == pytest.approx(16e-6)
    assert iso_gd_n0("c") == pytest.approx(GD_C)
    assert iso_gd_n0("H") == pytest.approx(262144e-6)
    with pytest.raises(ValueError, match="A..H"):
        iso_gd_n0("I")


def test_variance_equals_one_sided_band_integral() -> None:
    road = IsoRoad(IsoRoadConfig("C"), speed_m_s=V, duration_s=20.0, seed=1)
    lo, hi = 0.011, 2.83
    integral = GD_C * 0.1**2 * (1 / lo - 1 / hi)  # int_lo^hi Gd(n) dn, one-sided
    # Over exactly one period the sampled variance equals the sum of component powers.
    _, s = _one_period(road)
    var = s.z_m.var(axis=0)
    np.testing.assert_allclose(var, integral, rtol=0.02)
    # A two-sided reading (half the power) or a doubled one would be far outside 2 %.
    assert np.all(np.abs(var / (integral / 2) - 1) > 0.5)


def test_spatial_welch_psd_matches_iso_formula_over_band() -> None:
    road = IsoRoad(IsoRoadConfig("C"), speed_m_s=V, duration_s=20.0, seed=7)
    dx, s = _one_period(road, m=40000)
    ratios = []
    for col in range(4):
        n, g = welch(s.z_m[:, col], fs=1.0 / dx, nperseg=8000, detrend=False)  # one-sided
        edges = np.geomspace(0.02, 2.5, 9)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            sel = (n >= a) & (n < b)
            ratios.append(g[sel].mean() / _iso(n[sel]).mean())
    ratios_arr = np.array(ratios)
    assert np.all(np.abs(ratios_arr - 1.0) < 0.25), ratios_arr
    assert abs(np.median(ratios_arr) - 1.0) < 0.08


def test_temporal_psd_at_speed_matches_gd_over_v() -> None:
    road = make_road("c-road", duration_s=60.0, seed=3)
    s = road.sample(1e-3, 60000)
    f, g = welch(s.z_m[:, 0], fs=1000.0, nperseg=2**14)
    sel = (f > 1.0) & (f < 40.0)  # n = f / v inside 0.06 .. 2.4 cycles/m
    target = _iso(f[sel] / V) / V
    ratio = g[sel].sum() / target.sum()
    assert ratio == pytest.approx(1.0, abs=0.15)


def test_rear_is_front_delayed_by_wheelbase_over_speed() -> None:
    road = make_road("iso-D", duration_s=10.0, seed=5)
    t = np.linspace(0.0, 8.0, 301)
    delay = PAPER.wheelbase_m / road.speed_m_s
    front, rear = road.heights(t), road.heights(t + delay)
    np.testing.assert_allclose(rear[:, 2], front[:, 0], atol=1e-12)  # RR follows FR
    np.testing.assert_allclose(rear[:, 3], front[:, 1], atol=1e-12)  # RL follows FL
    lat_f, lat_r = road.lateral(t), road.lateral(t + delay)
    np.testing.assert_allclose(lat_r[:, 2:], lat_f[:, :2], atol=1e-12)


def test_sample_agrees_with_direct_evaluation_and_derivative() -> None:
    road = make_road("c-road", duration_s=5.0, seed=11)
    s = road.sample(1e-3, 5000)
    idx = np.arange(0, 5000, 97)
    t = s.t_s[idx]
    np.testing.assert_allclose(s.z_m[idx], road.heights(t), atol=1e-10)
    np.testing.assert_allclose(s.zdot_m_s[idx], road.heights_rate(t), atol=1e-8)
    np.testing.assert_allclose(s.y_m[idx], road.lateral(t), atol=1e-10)
    np.testing.assert_allclose(s.ydot_m_s[idx], road.lateral_rate(t), atol=1e-8)
    # zdot is the time derivative of z: compare with a central difference.
    h = 1e-6
    num = (road.heights(t + h) - road.heights(t - h)) / (2 * h)
    np.testing.assert_allclose(s.zdot_m_s[idx], num, atol=1e-5 * np.abs(num).max())


def test_seed_reproducible_and_lateral_scale() -> None:
    a = make_road("c-road", duration_s=5.0, seed=2).sample(1e-3, 2000)
    b = make_road("c-road", duration_s=5.0, seed=2).sample(1e-3, 2000)
    c = make_road("c-road", duration_s=5.0, seed=3).sample(1e-3, 2000)
    np.testing.assert_array_equal(a.z_m, b.z_m)
    assert np.abs(a.z_m - c.z_m).max() > 1e-3
    road = IsoRoad(IsoRoadConfig("C", lateral_scale=0.1), speed_m_s=V, duration_s=5.0, seed=4)
    _, s = _one_period(road)
    ratio = s.y_m.var(axis=0) / s.z_m.var(axis=0)
    np.testing.assert_allclose(ratio, 0.01, rtol=0.05)
    # Lateral track is independent of the vertical one.
    assert abs(np.corrcoef(s.y_m[:, 0], s.z_m[:, 0])[0, 1]) < 0.2
    none = make_road("c-road", duration_s=5.0, seed=4, lateral_scale=0.0).sample(1e-3, 100)
    assert np.all(none.y_m == 0.0)


def test_left_right_models() -> None:
    same = IsoRoad(IsoRoadConfig("C", lr_model="identical"), speed_m_s=V, duration_s=5, seed=1)
    s = same.sample(1e-3, 1000)
    np.testing.assert_array_equal(s.z_m[:, 0], s.z_m[:, 1])
    corr = {}
    for model in ("independent", "coherent"):
        road = IsoRoad(IsoRoadConfig("C", lr_model=model), speed_m_s=V, duration_s=5, seed=1)
        _, s = _one_period(road)
        corr[model] = np.corrcoef(s.z_m[:, 0], s.z_m[:, 1])[0, 1]
        # both tracks keep the ISO power
        integral = GD_C * 0.1**2 * (1 / 0.011 - 1 / 2.83)
        np.testing.assert_allclose(s.z_m.var(axis=0), integral, rtol=0.15)
    assert abs(corr["independent"]) < 0.35
    assert corr["coherent"] > 0.8  # long waves dominate and are common to both sides


def test_band_override() -> None:
    road = IsoRoad(IsoRoadConfig("C", band_cyc_m=(0.1, 1.0)), speed_m_s=V, duration_s=5)
    n = road.frequencies_cyc_m
    assert n.min() >= 0.1 - 1e-9 and n.max() <= 1.0 + 1e-9
    with pytest.raises(ValueError, match="band"):
        IsoRoadConfig("C", band_cyc_m=(1.0, 0.5))


def test_white_noise_psd_is_iso_not_twice() -> None:
    duration = 600.0
    road = WhiteNoiseRoad(WhiteNoiseRoadConfig("C"), speed_m_s=V, duration_s=duration, seed=9)
    s = road.sample(1e-3, int(duration * 1000))
    f, g = welch(s.z_m[:, 0], fs=1000.0, nperseg=2**15)
    n00 = 0.011
    target = ISO_N0_CYC_M**2 * GD_C * V / ((n00 * V) ** 2 + f**2)  # one-sided, m^2/Hz
    edges = np.geomspace(0.1, 30.0, 8)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (f >= a) & (f < b)
        assert g[sel].mean() / target[sel].mean() == pytest.approx(1.0, abs=0.15), (a, b)
    # Well above n00 v the target is the ISO Gd(f/v)/v itself.
    sel = (f > 2.0) & (f < 20.0)
    assert g[sel].sum() / (_iso(f[sel] / V) / V).sum() == pytest.approx(1.0, abs=0.1)
    # Variance: pi n0^2 Gd / (2 n00) (integral of the one-sided target); naive scaling gives 2x.
    var_theory = math.pi * 0.1**2 * GD_C / (2 * n00)
    assert s.z_m[:, 0].var() == pytest.approx(var_theory, rel=0.2)


def test_white_noise_rear_delay_and_range() -> None:
    road = make_road("c-road", duration_s=4.0, seed=1, generator="white-noise")
    t = np.linspace(0.0, 3.5, 300)
    delay = PAPER.wheelbase_m / road.speed_m_s
    np.testing.assert_allclose(road.heights(t + delay)[:, 2:], road.heights(t)[:, :2],
                               atol=1e-9)
    with pytest.raises(ValueError, match="generated for"):
        road.heights(np.array([10.0]))
    rate = road.heights_rate(np.array([1.0]))
    assert rate.shape == (1, 4) and np.all(np.isfinite(rate))
