"""Ride metrics: Wk weighting, RMS/PSD/band RMS, settling time, comparison tables."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import brentq

from hil.analysis.ride import (
    band_rms,
    comparison_percent,
    peak,
    psd,
    ride_metrics,
    rms,
    settling_time,
    table2_comparison,
    wk_analog_response,
    wk_sos,
    wk_weighted_rms,
)

FS = 1000.0

# ISO 2631-1 Table 3 (Wk, x 1000 in the standard), a few one-third-octave centres.
ISO_WK_TABLE = {0.5: 0.418, 1.0: 0.482, 2.0: 0.531, 4.0: 0.967, 5.0: 1.039, 6.3: 1.054,
                8.0: 1.036, 10.0: 0.988, 16.0: 0.768, 31.5: 0.405}


def _wk_by_hand(f: float) -> float:
    """|Wk| from the ISO 2631-1 factors, written out independently with complex numbers."""
    s = 2j * math.pi * f
    w = [2 * math.pi * x for x in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35)]
    q1 = 1 / math.sqrt(2)
    hh = s * s / (s * s + s * w[0] / q1 + w[0] ** 2)
    hl = w[1] ** 2 / (s * s + s * w[1] / q1 + w[1] ** 2)
    ht = (1 + s / w[2]) / (1 + s / (0.63 * w[3]) + (s / w[3]) ** 2)
    hs = (s * s + s * w[4] / 0.91 + w[4] ** 2) / (s * s + s * w[5] / 0.91 + w[5] ** 2)
    return abs(hh * hl * ht * hs)


def test_wk_matches_iso_table_and_hand_evaluation() -> None:
    for f, table in ISO_WK_TABLE.items():
        analog = abs(wk_analog_response(f))
        assert analog == pytest.approx(table, rel=0.01), f
        assert analog == pytest.approx(_wk_by_hand(f), rel=1e-9)
    freqs = sorted(ISO_WK_TABLE)
    _, h = signal.sosfreqz(wk_sos(FS), worN=np.array(freqs), fs=FS)
    # Digital (bilinear at 1 kHz) within 1 % of the table up to 16 Hz, 2 % at 31.5 Hz.
    for fi, hi in zip(freqs, np.abs(h), strict=True):
        assert hi == pytest.approx(ISO_WK_TABLE[fi], rel=0.01 if fi <= 16 else 0.02), fi


def test_wk_weighted_rms_of_sine() -> None:
    t = np.arange(0, 30.0, 1 / FS)
    for f in (1.0, 6.3):
        x = 2.0 * np.sin(2 * np.pi * f * t)
        expected = 2.0 / math.sqrt(2) * ISO_WK_TABLE[f]
        # skip the start-up transient of the 0.4 Hz high-pass: use the last 20 s only
        y = signal.sosfilt(wk_sos(FS), x)[10000:]
        assert rms(y) == pytest.approx(expected, rel=0.01)
        assert wk_weighted_rms(x, FS) == pytest.approx(expected, rel=0.03)


def test_wk_refuses_control_rate() -> None:
    with pytest.raises(ValueError, match="plant rate"):
        wk_weighted_rms(np.zeros(100), 50.0)


def test_rms_peak_psd_band_rms_of_sine() -> None:
    A = 0.7
    t = np.arange(0, 40.0, 1 / FS)
    x = A * np.sin(2 * np.pi * 3.0 * t + 0.3)
    assert rms(x) == pytest.approx(A / math.sqrt(2), rel=1e-4)
    assert peak(-3.0 * np.ones(4)) == 3.0
    bands = band_rms(x, FS)
    assert list(bands) == [str(i) for i in range(1, 11)]
    assert bands["3"] == pytest.approx(A / math.sqrt(2), rel=0.01)
    for k, v in bands.items():
        if k != "3":
            assert v < 1e-3 * A, (k, v)
    f, p = psd(x, FS)
    assert f[1] - f[0] == pytest.approx(0.1)
    assert f[np.argmax(p)] == pytest.approx(3.0)


def test_parseval_psd_integral_equals_variance() -> None:
    rng = np.random.default_rng(0)
    x = signal.lfilter([1.0], [1.0, -0.9], rng.standard_normal(120_000))  # coloured noise
    f, p = psd(x, FS)
    assert np.sum(p) * (f[1] - f[0]) == pytest.approx(np.var(x), rel=0.03)
    # Band RMS over 0.5..10.5 Hz squared-sum equals the PSD integral over that range.
    bands = band_rms(x, FS)
    sel = (f > 0.5 + 1e-9) & (f < 10.5 - 1e-9)
    edges = np.isclose(f, 0.5) | np.isclose(f, 10.5)  # edge bins count half to each band
    direct = (np.sum(p[sel]) + 0.5 * np.sum(p[edges])) * (f[1] - f[0])
    assert sum(v * v for v in bands.values()) == pytest.approx(direct, rel=0.01)


def test_short_signal_psd_uses_one_segment() -> None:
    x = np.sin(2 * np.pi * 5.0 * np.arange(4000) / FS)  # 4 s < 10 s segment
    f, p = psd(x, FS)
    assert f[1] - f[0] == pytest.approx(0.25)
    assert band_rms(x, FS)["5"] == pytest.approx(1 / math.sqrt(2), rel=0.05)
    with pytest.raises(ValueError, match="NaN"):
        psd(np.array([0.0, np.nan, 1.0]), FS)


def test_settling_time_exponential_closed_form() -> None:
    t = np.arange(0, 5.0, 1e-4)
    t0, tau = 0.5, 0.2
    x = np.where(t >= t0, np.exp(-(t - t0) / tau), 0.0)
    # |x| <= 0.05 * peak once exp(-(t - t0)/tau) = 0.05: t = t0 + tau ln 20
    expected = tau * math.log(20.0)
    assert settling_time(x, t, 0.05, after_t=t0) == pytest.approx(expected, abs=2e-4)
    assert settling_time(x, t, 0.05, after_t=10.0) == 0.0
    assert settling_time(np.ones(10), np.arange(10.0)) == math.inf
    assert settling_time(np.zeros(10), np.arange(10.0)) == 0.0


def test_settling_time_decaying_oscillation() -> None:
    zeta, fn = 0.2, 2.0
    wn, wd = 2 * math.pi * fn, 2 * math.pi * fn * math.sqrt(1 - 0.2**2)

    def g(tt: float) -> float:
        return math.exp(-zeta * wn * tt) * math.cos(wd * tt)

    t = np.arange(0, 6.0, 1e-4)
    x = np.array([g(v) for v in t])
    thr = 0.05 * np.abs(x).max()
    # Last time |g| = thr: inside the half-cycle whose peak is the last one above thr.
    half = math.pi / wd
    k = max(i for i in range(60) if abs(g(i * half)) > thr)
    root = brentq(lambda s: abs(g(s)) - thr, k * half, k * half + half / 2)
    assert settling_time(x, t, 0.05) == pytest.approx(root, abs=2e-4)


def test_comparison_percent() -> None:
    assert comparison_percent(1.5, 1.0) == pytest.approx(50.0)
    assert comparison_percent(0.25, 1.0) == pytest.approx(-75.0)
    with pytest.raises(ValueError):
        comparison_percent(1.0, 0.0)


def _series(scale: float, n: int = 20000) -> dict[str, np.ndarray]:
    t = np.arange(n) / FS
    s = {name: scale * (i + 1) * np.sin(2 * np.pi * (i + 1) * t) * np.exp(-t)
         for i, name in enumerate(("driver", "heave", "pitch", "roll", "lateral", "yaw"))}
    wheel = np.stack([np.sin(2 * np.pi * t + k) for k in range(4)], axis=1)
    s["travel"] = 0.05 * scale * wheel
    s["tire_deflection"] = 0.01 * scale * wheel
    s["force"] = 1000.0 * scale * wheel
    return s


def test_ride_metrics_structure_and_values() -> None:
    m = ride_metrics(_series(1.0), FS, settle_after_s=0.0, pulse_duration_s=0.4)
    json.dumps(m)  # must be JSON serialisable
    assert set(m["rms"]) == {"driver", "heave", "pitch", "roll", "lateral", "yaw"}
    assert set(m["band_rms"]) == {"driver", "heave", "pitch", "roll"}
    assert set(m["band_rms"]["pitch"]) == {str(i) for i in range(1, 11)}
    assert m["peak"]["heave"] <= 2.0 and m["peak"]["heave"] > 1.5
    # exp(-t) envelope settles near ln 20 = 3.0 s at 5 %
    assert m["settling_time_s"]["driver"] == pytest.approx(math.log(20), abs=0.3)
    assert m["recovery_rate"]["driver"] == pytest.approx(m["settling_time_s"]["driver"] / 0.4)
    assert m["max_travel_m"] == pytest.approx(0.05, rel=1e-3)
    assert m["max_tire_deflection_m"] == pytest.approx(0.01, rel=1e-3)
    assert m["force_rms_N"] == pytest.approx(1000 / math.sqrt(2), rel=1e-3)
    assert m["force_peak_N"] == pytest.approx(1000.0, rel=1e-3)
    assert set(m["per_wheel"]["force_rms_N"]) == {"FR", "FL", "RR", "RL"}
    assert "settling_time_s" not in ride_metrics({"heave": np.ones(100)}, FS)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        ride_metrics({"travel": np.zeros((10, 3))}, FS)


def test_table2_comparison() -> None:
    a = ride_metrics(_series(0.5), FS)
    b = ride_metrics(_series(1.0), FS)
    table = table2_comparison(a, b)
    cell = table["band_rms"]["heave"]["2"]
    assert cell["4wics"] == pytest.approx(0.5 * cell["traditional"])
    assert cell["comparison_percent"] == pytest.approx(-50.0)
    assert table["rms"]["yaw"]["comparison_percent"] == pytest.approx(-50.0)
    assert table["weighted_rms_driver"]["comparison_percent"] == pytest.approx(-50.0, abs=1e-6)
    json.dumps(table)


def test_dynamic_tire_load_ratio_per_wheel() -> None:
    from hil.analysis.ride import dynamic_tire_load_ratio

    t = np.arange(2000) / 1000.0
    static = np.array([3000.0, 3000.0, 1500.0, 1500.0])
    amp = np.array([300.0, 600.0, 150.0, 0.0])
    load = static + amp * np.sin(2 * np.pi * 5.0 * t)[:, None]
    r = dynamic_tire_load_ratio(load, static)
    assert list(r) == ["FR", "FL", "RR", "RL"]
    # RMS of a sine is amp / sqrt(2)
    assert r["FR"] == pytest.approx(0.1 / np.sqrt(2), rel=1e-3)
    assert r["FL"] == pytest.approx(0.2 / np.sqrt(2), rel=1e-3)
    assert r["RL"] == 0.0
    with pytest.raises(ValueError, match="static_load_N"):
        dynamic_tire_load_ratio(load, [1.0, 0.0, 1.0, 1.0])
