"""Ride-comfort metrics over time series sampled at the plant rate.

Conventions
-----------
* Signals are 1-D numpy arrays sampled at ``fs`` Hz (1 kHz typical). Weight at the plant
  rate, not at the 50 Hz control rate: :func:`wk_weighted_rms` refuses ``fs < 200 Hz``.
* PSDs are one-sided (power over positive frequencies only) in (unit)^2/Hz, so that the
  integral over 0..fs/2 equals the variance (Parseval).
* :func:`band_rms` is the paper's Table 2 form: the RMS in a 1 Hz wide band centred on each
  integer frequency 1..10 Hz, ``sqrt(int_{c-0.5}^{c+0.5} PSD df)``. The bands tile the axis;
  a PSD bin exactly on a band edge counts half to each neighbour.
* :func:`settling_time` is measured from a reference time ``after_t`` (see its docstring):
  the paper's "returns to the steady state in 0.5 s" for a 0.4 s bump ("recovery rate 1.25")
  reads as the response lasting 0.5 s from the start of the excitation, i.e.
  ``recovery_rate = settling_time(after_t = bump start) / pulse duration``.
* ``comparison_percent(a, b) = (a - b) / b * 100``, the paper's (4WICS - Traditional) /
  Traditional.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fourwics_contract import WHEELS
from plant_sim.loop import PlantResult

FloatArray = NDArray[np.float64]

BODY_SIGNALS: tuple[str, ...] = ("driver", "heave", "pitch", "roll", "lateral", "yaw")
# body signal -> (message, DBC signal) the body ECU sends it in (the 50 Hz samples of a log)
BODY_SIGNAL_SOURCES: dict[str, tuple[str, str]] = {
    "heave": ("BodyImu1", "AccZ"),
    "lateral": ("BodyImu1", "AccY"),
    "driver": ("BodyImu1", "DriverAccZ"),
    "pitch": ("BodyImu2", "PitchAcc"),
    "roll": ("BodyImu2", "RollAcc"),
    "yaw": ("BodyImu2", "YawAcc"),
}
TABLE2_SIGNALS: tuple[str, ...] = ("driver", "heave", "pitch", "roll")
TABLE2_CENTERS_HZ: tuple[int, ...] = tuple(range(1, 11))
DEFAULT_PSD_RESOLUTION_HZ = 0.1  # Welch segment 1/0.1 = 10 s
MIN_WEIGHTING_FS_HZ = 200.0

# ISO 2631-1 Wk parameters (Hz, dimensionless Q)
WK_F1, WK_F2, WK_Q1 = 0.4, 100.0, 1.0 / math.sqrt(2.0)  # band limits, Butterworth
WK_F3, WK_F4, WK_Q4 = 12.5, 12.5, 0.63  # acceleration-velocity transition
WK_F5, WK_Q5, WK_F6, WK_Q6 = 2.37, 0.91, 3.35, 0.91  # upward step


def _vec(x: ArrayLike, name: str = "signal") -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _check_fs(fs: float) -> float:
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"sample rate fs must be > 0 Hz, got {fs}")
    return float(fs)


# --------------------------------------------------------------------------------------------
# ISO 2631-1 Wk
# --------------------------------------------------------------------------------------------

def _wk_analog_sections() -> list[tuple[list[float], list[float]]]:
    """(numerator, denominator) polynomials in s of the four Wk factors."""
    w1, w2 = 2 * math.pi * WK_F1, 2 * math.pi * WK_F2
    w3, w4 = 2 * math.pi * WK_F3, 2 * math.pi * WK_F4
    w5, w6 = 2 * math.pi * WK_F5, 2 * math.pi * WK_F6
    high = ([1.0, 0.0, 0.0], [1.0, w1 / WK_Q1, w1 * w1])
    low = ([w2 * w2], [1.0, w2 / WK_Q1, w2 * w2])
    # Ht = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2) = (w4^2/w3)(s + w3) / (s^2 + s w4/Q4 + w4^2)
    trans = ([w4 * w4 / w3, w4 * w4], [1.0, w4 / WK_Q4, w4 * w4])
    # Hs = (s^2 + s w5/Q5 + w5^2) / (s^2 + s w6/Q6 + w6^2): gain (f5/f6)^2 = 0.5 below the
    # step and 1 above it. This normalisation reproduces the ISO 2631-1 Wk table (0.482 at
    # 1 Hz, 1.039 at 5 Hz); a factor (w6/w5)^2 in front would double every table value.
    step = ([1.0, w5 / WK_Q5, w5 * w5], [1.0, w6 / WK_Q6, w6 * w6])
    return [high, low, trans, step]


def wk_analog_response(f_hz: ArrayLike) -> NDArray[np.complex128]:
    """Complex frequency response of the analog ISO 2631-1 Wk weighting at ``f_hz``."""
    f = np.asarray(f_hz, dtype=np.float64)
    s = 2j * np.pi * f
    h = np.ones_like(s)
    for num, den in _wk_analog_sections():
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return h


def wk_sos(fs: float) -> FloatArray:
    """Digital Wk filter (second-order sections) at ``fs`` Hz: analog prototype, bilinear.

    No pre-warping: at 1 kHz the bilinear transform moves the 100 Hz band limit by about
    3 %, which is outside the 0.5-80 Hz range the comfort metric uses.
    """
    fs = _check_fs(fs)
    if fs < MIN_WEIGHTING_FS_HZ:
        raise ValueError(f"Wk weighting needs fs >= {MIN_WEIGHTING_FS_HZ:g} Hz (weight at the "
                         f"plant rate, not the control rate), got {fs:g} Hz")
    zeros: list[complex] = []
    poles: list[complex] = []
    gain = 1.0
    from scipy import signal  # at first use: scipy.signal takes about a second to import

    for num, den in _wk_analog_sections():
        z, p, k = signal.tf2zpk(num, den)
        zeros.extend(z)
        poles.extend(p)
        gain *= float(k)
    zd, pd, kd = signal.bilinear_zpk(np.array(zeros), np.array(poles), gain, fs)
    return np.asarray(signal.zpk2sos(zd, pd, kd), dtype=np.float64)


def wk_filter(acc: ArrayLike, fs: float) -> FloatArray:
    """Apply the Wk weighting (causal, zero initial state) to an acceleration (m/s^2)."""
    x = _vec(acc, "acceleration")
    from scipy import signal

    return np.asarray(signal.sosfilt(wk_sos(fs), x), dtype=np.float64)


def wk_weighted_rms(acc: ArrayLike, fs: float) -> float:
    """ISO 2631-1 frequency-weighted RMS acceleration a_w (Wk, vertical) in m/s^2."""
    return rms(wk_filter(acc, fs))


# --------------------------------------------------------------------------------------------
# Basic statistics and spectra
# --------------------------------------------------------------------------------------------

def rms(x: ArrayLike) -> float:
    """Root mean square (mean not removed)."""
    a = _vec(x)
    return float(np.sqrt(np.mean(a * a)))


def peak(x: ArrayLike) -> float:
    """Largest absolute value."""
    return float(np.max(np.abs(_vec(x))))


def psd(x: ArrayLike, fs: float, resolution_hz: float = DEFAULT_PSD_RESOLUTION_HZ
        ) -> tuple[FloatArray, FloatArray]:
    """One-sided Welch PSD ``(f_hz, pxx)`` in (unit)^2/Hz.

    Hann window, segments of ``round(fs / resolution_hz)`` samples (default 0.1 Hz: 10 s
    segments) with 50 % overlap, mean removed per segment. A signal shorter than one segment
    is analysed as a single segment of its full length (resolution ``fs / len``). ``sum(pxx) *
    df`` equals the variance to within the window's leakage at DC.
    """
    a = _vec(x)
    fs = _check_fs(fs)
    if not (resolution_hz > 0.0):
        raise ValueError(f"PSD resolution must be > 0 Hz, got {resolution_hz}")
    if a.size < 2:
        raise ValueError("PSD needs at least 2 samples")
    nperseg = min(a.size, max(2, round(fs / resolution_hz)))
    from scipy import signal

    f, p = signal.welch(a, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                        detrend="constant", scaling="density", return_onesided=True)
    return np.asarray(f, dtype=np.float64), np.asarray(p, dtype=np.float64)


def band_rms_from_psd(f_hz: FloatArray, pxx: FloatArray,
                      centers_hz: Sequence[float] = TABLE2_CENTERS_HZ,
                      half_width_hz: float = 0.5) -> dict[str, float]:
    """RMS in ``[c - half_width, c + half_width]`` for each centre: ``sqrt(sum pxx df)``."""
    if f_hz.size < 2:
        raise ValueError("band RMS needs a PSD with at least 2 bins")
    df = float(f_hz[1] - f_hz[0])
    out: dict[str, float] = {}
    tol = 1e-9 * max(1.0, df)
    for c in centers_hz:
        dist = np.abs(f_hz - c)
        weight = np.where(dist < half_width_hz - tol, 1.0,
                          np.where(dist <= half_width_hz + tol, 0.5, 0.0))
        key = str(int(c)) if float(c).is_integer() else str(c)
        out[key] = float(np.sqrt(np.sum(weight * pxx) * df))
    return out


def band_rms(x: ArrayLike, fs: float, centers_hz: Sequence[float] = TABLE2_CENTERS_HZ,
             half_width_hz: float = 0.5,
             resolution_hz: float = DEFAULT_PSD_RESOLUTION_HZ) -> dict[str, float]:
    """Table 2 form: RMS in a +/-``half_width_hz`` band around each centre, from :func:`psd`.

    Keys are the centres as strings (``"1"`` .. ``"10"``). Short signals get a coarser PSD
    (see :func:`psd`); below about 2 s the 1 Hz bands are no longer resolved.
    """
    f, p = psd(x, fs, resolution_hz)
    return band_rms_from_psd(f, p, centers_hz, half_width_hz)


def settling_time(sig: ArrayLike, t: ArrayLike, threshold_fraction: float = 0.05,
                  after_t: float = 0.0) -> float:
    """Time from ``after_t`` until ``|sig|`` stays at or below ``threshold_fraction * peak``.

    ``peak`` is ``max |sig|`` over the whole record. The result is ``t* - after_t`` where
    ``t*`` is the last up-to-down crossing of the threshold (linearly interpolated between
    samples), or ``after_t`` itself when the signal is already inside the band from then on
    (result 0). Returns ``math.inf`` if the last sample is still outside the band (not settled
    within the record). A signal that is identically zero has settling time 0.
    """
    s = np.abs(_vec(sig))
    tt = _vec(t, "time")
    if tt.size != s.size:
        raise ValueError(f"signal and time lengths differ: {s.size} vs {tt.size}")
    if not (0.0 < threshold_fraction < 1.0):
        raise ValueError(f"threshold_fraction must be in (0, 1), got {threshold_fraction}")
    pk = float(s.max())
    if pk == 0.0:
        return 0.0
    thr = threshold_fraction * pk
    above = np.nonzero(s > thr)[0]
    last = int(above[-1])
    if last == s.size - 1:
        return math.inf
    # Interpolate the crossing between samples last (above) and last + 1 (at/below).
    s0, s1 = s[last], s[last + 1]
    frac = (s0 - thr) / (s0 - s1) if s0 != s1 else 0.0
    t_cross = float(tt[last] + frac * (tt[last + 1] - tt[last]))
    return max(0.0, t_cross - after_t)


def comparison_percent(a: float, b: float) -> float:
    """``(a - b) / b * 100``: the paper's (4WICS - Traditional) / Traditional, in percent."""
    if b == 0.0:
        raise ValueError("comparison_percent: reference value b is 0")
    return (a - b) / b * 100.0


# --------------------------------------------------------------------------------------------
# Per-controller metrics and the Table 2 comparison
# --------------------------------------------------------------------------------------------

def _wheels(x: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 4 or a.shape[0] == 0:
        raise ValueError(f"series {name!r} must have shape (n, 4), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"series {name!r} contains NaN or inf")
    return a


def ride_metrics(series: Mapping[str, ArrayLike], fs: float, *,
                 t_s: ArrayLike | None = None, settle_after_s: float | None = None,
                 pulse_duration_s: float | None = None,
                 threshold_fraction: float = 0.05,
                 resolution_hz: float = DEFAULT_PSD_RESOLUTION_HZ) -> dict[str, Any]:
    """Metrics of one controller's run, as the JSON structure of the compare report.

    ``series``: 1-D accelerations named ``driver, heave, pitch, roll, lateral, yaw`` (m/s^2
    or rad/s^2; any subset), and optionally ``travel``, ``tire_deflection`` (m) and
    ``force`` (N), each ``(n, 4)`` in wheel order FR, FL, RR, RL. Other names are ignored.

    Returns ``rms.<sig>``, ``peak.<sig>``, ``weighted_rms_driver`` (Wk, when ``driver`` is
    given), ``band_rms.<driver|heave|pitch|roll>`` -> ``{"1": .., "10": ..}``; when
    ``settle_after_s`` is given ``settling_time_s.<driver|heave|pitch|roll>`` (s from
    ``settle_after_s``, ``None`` if not settled in the record), and with
    ``pulse_duration_s`` also ``recovery_rate.<sig>`` = settling time / pulse duration. From
    wheel series: ``max_travel_m``, ``max_tire_deflection_m`` (max |.| over wheels),
    ``force_rms_N`` (over all wheels and samples), ``force_peak_N``, and ``per_wheel``.
    """
    fs = _check_fs(fs)
    sigs = {k: _vec(series[k], k) for k in BODY_SIGNALS if k in series}
    lengths = {v.size for v in sigs.values()}
    if len(lengths) > 1:
        raise ValueError(f"acceleration series have different lengths: {sorted(lengths)}")
    out: dict[str, Any] = {
        "fs_hz": fs,
        "rms": {k: rms(v) for k, v in sigs.items()},
        "peak": {k: peak(v) for k, v in sigs.items()},
    }
    if "driver" in sigs:
        out["weighted_rms_driver"] = wk_weighted_rms(sigs["driver"], fs)
    out["band_rms"] = {k: band_rms(sigs[k], fs, resolution_hz=resolution_hz)
                       for k in TABLE2_SIGNALS if k in sigs}
    if settle_after_s is not None and sigs:
        n = next(iter(sigs.values())).size
        tt = np.arange(n) / fs if t_s is None else _vec(t_s, "t_s")
        settle: dict[str, float | None] = {}
        for k in TABLE2_SIGNALS:
            if k in sigs:
                st = settling_time(sigs[k], tt, threshold_fraction, settle_after_s)
                settle[k] = None if math.isinf(st) else st
        out["settling_time_s"] = settle
        if pulse_duration_s is not None:
            if not (pulse_duration_s > 0.0):
                raise ValueError(f"pulse_duration_s must be > 0, got {pulse_duration_s}")
            out["recovery_rate"] = {k: (None if v is None else v / pulse_duration_s)
                                    for k, v in settle.items()}
    per_wheel: dict[str, dict[str, float]] = {}
    if "travel" in series:
        a = np.abs(_wheels(series["travel"], "travel")).max(axis=0)
        out["max_travel_m"] = float(a.max())
        per_wheel["max_travel_m"] = dict(zip(WHEELS, map(float, a), strict=True))
    if "tire_deflection" in series:
        a = np.abs(_wheels(series["tire_deflection"], "tire_deflection")).max(axis=0)
        out["max_tire_deflection_m"] = float(a.max())
        per_wheel["max_tire_deflection_m"] = dict(zip(WHEELS, map(float, a), strict=True))
    if "force" in series:
        f = _wheels(series["force"], "force")
        out["force_rms_N"] = float(np.sqrt(np.mean(f * f)))
        out["force_peak_N"] = float(np.abs(f).max())
        per_wheel["force_rms_N"] = dict(zip(WHEELS, map(float, np.sqrt(np.mean(f * f, 0))),
                                            strict=True))
        per_wheel["force_peak_N"] = dict(zip(WHEELS, map(float, np.abs(f).max(0)),
                                             strict=True))
    if per_wheel:
        out["per_wheel"] = per_wheel
    return out


def dynamic_tire_load_ratio(tire_load_N: ArrayLike, static_load_N: ArrayLike) -> dict[str, float]:
    """Road holding per wheel: RMS of the dynamic tire load over the static load (-).

    ``tire_load_N`` is ``(n, 4)`` (FR, FL, RR, RL, compression +, 0 while lifted off),
    ``static_load_N`` the four static loads (> 0 N). 1.0 or more means the tire is often off
    the road; passive cars sit around 0.1-0.3 on a class-C road.
    """
    load = _wheels(tire_load_N, "tire_load_N")
    static = np.asarray(static_load_N, dtype=np.float64).reshape(-1)
    if static.shape != (4,) or not np.all(static > 0.0):
        raise ValueError(f"static_load_N must be four loads > 0 N, got {static_load_N!r}")
    dyn = load - static
    ratio = np.sqrt(np.mean(dyn * dyn, axis=0)) / static
    return dict(zip(WHEELS, map(float, ratio), strict=True))


def _pair(a: float | None, b: float | None, name_a: str, name_b: str) -> dict[str, Any]:
    pct = None if a is None or b is None or b == 0.0 else comparison_percent(a, b)
    return {name_a: a, name_b: b, "comparison_percent": pct}


def table2_comparison(metrics_a: Mapping[str, Any], metrics_b: Mapping[str, Any], *,
                      name_a: str = "4wics", name_b: str = "traditional") -> dict[str, Any]:
    """Table 2 style comparison of two :func:`ride_metrics` results (``a`` against ``b``).

    ``band_rms.<sig>.<"1".."10">``, ``rms.<sig>``, ``peak.<sig>`` and the scalar metrics each
    become ``{name_a: x, name_b: y, "comparison_percent": (x - y) / y * 100}`` (``None``
    where a value is missing or ``y == 0``). Only entries present in either input appear.
    """
    out: dict[str, Any] = {"a": name_a, "b": name_b}
    bands: dict[str, dict[str, Any]] = {}
    ba, bb = metrics_a.get("band_rms", {}), metrics_b.get("band_rms", {})
    for sig in [s for s in TABLE2_SIGNALS if s in ba or s in bb]:
        keys = sorted(set(ba.get(sig, {})) | set(bb.get(sig, {})), key=float)
        bands[sig] = {k: _pair(ba.get(sig, {}).get(k), bb.get(sig, {}).get(k), name_a, name_b)
                      for k in keys}
    out["band_rms"] = bands
    for group in ("rms", "peak", "settling_time_s"):
        ga, gb = metrics_a.get(group, {}), metrics_b.get(group, {})
        if ga or gb:
            out[group] = {s: _pair(ga.get(s), gb.get(s), name_a, name_b)
                          for s in BODY_SIGNALS if s in ga or s in gb}
    for key in ("weighted_rms_driver", "max_travel_m", "max_tire_deflection_m", "force_rms_N",
                "force_peak_N"):
        if key in metrics_a or key in metrics_b:
            out[key] = _pair(metrics_a.get(key), metrics_b.get(key), name_a, name_b)
    return out


def plant_metrics(plant: PlantResult, *, bump: bool = False) -> dict[str, Any]:
    """Ride metrics of everything a plant integrated (the JSON form of
    :func:`ride_metrics`), with events, minimum and dynamic tire loads; ``bump``: the
    settling metrics of the bump pulse too."""
    s = plant.series
    named = {k: s[k] for k in ("driver", "heave", "pitch", "roll", "lateral", "yaw")}
    named.update(travel=s["travel_m"], tire_deflection=s["tire_deflection_m"], force=s["force_N"])
    kw: dict[str, Any] = {}
    if bump:
        kw = dict(t_s=plant.t_s, settle_after_s=0.5, pulse_duration_s=0.4)
    m = ride_metrics(named, plant.fs_hz, **kw)
    m["bump_stop_steps"] = plant.bump_stop_steps
    m["lift_off_steps"] = plant.lift_off_steps
    m["min_tire_load_N"] = float(s["tire_load_N"].min())
    m["dynamic_tire_load_ratio"] = dynamic_tire_load_ratio(s["tire_load_N"],
                                                           plant.static_tire_load_N)
    return m
