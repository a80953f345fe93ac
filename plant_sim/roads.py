"""Road inputs sampled at the plant rate: ISO 8608 random roads, the paper's bump, CSV profiles.

Interface (frozen)
------------------
Every road implements :class:`Road`: ``heights(t_s)`` / ``heights_rate(t_s)`` give the
vertical road height z_r (m) and its time derivative (m/s) under each wheel, ``lateral(t_s)``
/ ``lateral_rate(t_s)`` the lateral excitation displacement y_e (m, the paper's ``y_ei``: a
lateral track irregularity fed to the tire slip model) and its derivative, all as arrays of
shape ``(n, 4)`` in wheel order FR, FL, RR, RL (``fourwics_contract.WHEELS``).
``sample(dt_s, n_steps)`` precomputes a whole run on the grid ``t = k dt_s`` and returns a
frozen :class:`RoadSamples`; that is the fast path a simulation should use.

Geometry
--------
The vehicle runs straight at constant speed ``v``. The front axle is at distance ``x = v t``
(plus a road-specific start offset) along the road; the rear axle is at ``x - wheelbase``, so
the rear wheels see exactly the front-wheel input delayed by ``wheelbase / v`` (every road
evaluates its profile at the rear distance; no time-grid rounding). Right wheels (FR, RR) run
on the right track, left wheels (FL, RL) on the left track.

ISO 8608 and the factor-2 pitfall
---------------------------------
ISO 8608 specifies the *one-sided* displacement PSD in the spatial domain
``Gd(n) = Gd(n0) (n / n0)^-2`` (m^3, n in cycles/m, n0 = 0.1 cycles/m), so the variance of a
profile over a band is ``int Gd(n) dn`` over positive n only. A two-sided PSD would be half of
that on each side. In time at speed v the one-sided PSD is ``G(f) = Gd(f / v) / v``. Both
generators here are scaled so their *one-sided* PSD equals ``Gd`` (tests check it with a
one-sided Welch estimate and with the variance integral).

* :class:`IsoRoad` (default): sinusoid superposition in the spatial domain,
  ``z(x) = sum_k a_k cos(2 pi n_k x + phase_k)`` with ``n_k = k / P`` on the band
  [0.011, 2.83] cycles/m by default and ``a_k^2 / 2 = int Gd(n) dn`` over the bin of width
  1/P around n_k (the integral is analytic). The variance is therefore exactly the band
  integral. The profile repeats with period ``P`` (chosen >= the run length).
* :class:`WhiteNoiseRoad`: the filtered white noise of the paper's Ref. 29,
  ``dz/dt = -2 pi n00 v z + b w(t)``. The often quoted ``b = 2 pi n0 sqrt(Gd(n0) v)`` is
  right only if ``w`` has unit *one-sided* PSD; for white noise of unit two-sided intensity
  (E[w(t) w(s)] = delta(t - s), what ``sqrt(dt) * N(0, 1)`` increments give) that ``b`` yields
  a one-sided PSD twice the ISO target. We use ``b = 2 pi n0 sqrt(Gd(n0) v / 2)`` with unit
  two-sided intensity, discretised exactly (Ornstein-Uhlenbeck).

Left/right tracks (parameter ``lr_model``)
------------------------------------------
``"independent"`` (default): two independent realisations. ``"identical"``: both tracks equal
(pure heave/pitch input). ``"coherent"``: the right track is built per frequency as
``sqrt(g(n))`` times the left component plus ``sqrt(1 - g(n))`` times an independent one, so
both tracks keep the ISO PSD and their magnitude-squared coherence is
``g(n) = exp(-n * coherence_wavelength_m)`` (a simple engineering model, not a standard;
default ``coherence_wavelength_m = 4 * track``: long waves are common to both sides, short
waves independent). ``"coherent"`` is available for :class:`IsoRoad` only.

Lateral excitation (parameter ``lateral_scale``)
-------------------------------------------------
The paper gives no lateral track model. For random roads ``y_e`` is ``lateral_scale`` (default
0.1) times an independent realisation of the same ISO class (independent left/right, rear =
front delayed), i.e. a PSD ``lateral_scale^2`` times the vertical one. The bump has no lateral
excitation. A CSV profile may give optional columns ``lateral_left_m, lateral_right_m``.

Random streams come from ``numpy.random.SeedSequence(seed).spawn(...)``: the same seed gives
the same road, and the lateral tracks are independent of the vertical ones.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant_sim.params import PAPER, VehicleParams

FloatArray = NDArray[np.float64]

ISO_N0_CYC_M = 0.1  # reference spatial frequency n0 of ISO 8608 (cycles/m)
ISO_BAND_CYC_M: tuple[float, float] = (0.011, 2.83)  # ISO 8608 valid band (cycles/m)
ISO_CLASSES = "ABCDEFGH"
WHITE_NOISE_N00_CYC_M = 0.011  # cut-off spatial frequency n00 of the filtered white noise
KMH = 1.0 / 3.6  # m/s per km/h

BUMP_AMPLITUDE_M = 0.095  # paper Sect. 4.1: pulse amplitude (peak height)
BUMP_SPEED_KMH = 30.0  # paper Sect. 4.1
BUMP_DURATION_S = 0.4  # paper Sect. 4.1: "the entire period of sinusoidal bounces is 0.4 s"
BUMP_START_S = 0.5  # default time the front wheels reach the bump
C_ROAD_SPEED_KMH = 60.0  # paper Sect. 4.2

LrModel = Literal["independent", "identical", "coherent"]
BumpShape = Literal["one-minus-cos", "half-sine"]

# Indices of the right (FR, RR) and left (FL, RL) wheels, and which are rear.
_RIGHT = (0, 2)
_LEFT = (1, 3)
_IS_REAR = (False, False, True, True)
_CZT_BLOCK = 1 << 16  # samples per chirp-z block (keeps the transform error ~1e-9 relative)


def iso_gd_n0(iso_class: str) -> float:
    """ISO 8608 geometric-mean ``Gd(n0)`` (m^3) of a class A..H.

    The ISO table gives A = 16e-6, B = 64e-6, C = 256e-6 ... H = 262144e-6 m^3, i.e.
    ``4^(k+2) * 1e-6`` for A = 0 ... H = 7. (The project brief's ``4^(k+1)`` contradicts its
    own class C = 256e-6 by a factor 4; we follow the ISO table.)
    """
    letter = iso_class.strip().upper()
    if len(letter) != 1 or letter not in ISO_CLASSES:
        raise ValueError(f"ISO 8608 class must be one of A..H, got {iso_class!r}")
    return 4.0 ** (ISO_CLASSES.index(letter) + 2) * 1e-6


def iso_psd(n_cyc_m: ArrayLike, gd_n0_m3: float) -> FloatArray:
    """One-sided ISO 8608 displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2`` (m^3)."""
    n = np.asarray(n_cyc_m, dtype=float)
    return gd_n0_m3 * (n / ISO_N0_CYC_M) ** -2.0


def iso_band_variance(gd_n0_m3: float, band_cyc_m: tuple[float, float] = ISO_BAND_CYC_M) -> float:
    """Variance (m^2) of an ISO profile over a band: the integral of the one-sided ``Gd``."""
    lo, hi = band_cyc_m
    return gd_n0_m3 * ISO_N0_CYC_M**2 * (1.0 / lo - 1.0 / hi)


@dataclass(frozen=True)
class RoadSamples:
    """A road precomputed on ``t_s = k * dt_s``; arrays ``(n, 4)`` in wheel order FR, FL, RR, RL."""

    t_s: FloatArray  # (n,) sample times (s)
    z_m: FloatArray  # vertical road height under each wheel (m)
    zdot_m_s: FloatArray  # its time derivative (m/s)
    y_m: FloatArray  # lateral excitation displacement y_e (m)
    ydot_m_s: FloatArray  # its time derivative (m/s)


@runtime_checkable
class Road(Protocol):
    """What the plant needs from a road. All arrays ``(n, 4)`` in wheel order FR, FL, RR, RL."""

    @property
    def name(self) -> str: ...

    @property
    def speed_m_s(self) -> float: ...

    @property
    def duration_s(self) -> float: ...

    def heights(self, t_s: ArrayLike) -> FloatArray:
        """Vertical road height z_r (m) under each wheel at times ``t_s`` (s)."""
        ...

    def heights_rate(self, t_s: ArrayLike) -> FloatArray:
        """Time derivative of :meth:`heights` (m/s)."""
        ...

    def lateral(self, t_s: ArrayLike) -> FloatArray:
        """Lateral excitation displacement y_e (m) at each wheel."""
        ...

    def lateral_rate(self, t_s: ArrayLike) -> FloatArray:
        """Time derivative of :meth:`lateral` (m/s)."""
        ...

    def sample(self, dt_s: float, n_steps: int) -> RoadSamples:
        """All of the above on ``t = k dt_s``, ``k = 0 .. n_steps - 1``."""
        ...


def _check_grid(dt_s: float, n_steps: int) -> None:
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"road sample step dt_s must be > 0, got {dt_s}")
    if n_steps < 0:
        raise ValueError(f"road sample count n_steps must be >= 0, got {n_steps}")


def _check_motion(speed_m_s: float, duration_s: float) -> None:
    if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
        raise ValueError(f"vehicle speed must be > 0, got {speed_m_s} m/s")
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"road duration must be >= 0, got {duration_s} s")


def _times(t_s: ArrayLike) -> FloatArray:
    t = np.asarray(t_s, dtype=float)
    if t.ndim > 1:
        raise ValueError(f"road times must be a scalar or 1-D array, got shape {t.shape}")
    return np.atleast_1d(t)


class _DistanceRoad:
    """Shared machinery: a road defined by track profiles as functions of distance.

    Subclasses implement ``_profile(x, track, deriv)`` returning the profile (or its spatial
    derivative, 1/m times m) of track ``track`` (0 right, 1 left; 2, 3 lateral right, left) at
    distances ``x``.
    """

    def __init__(self, name: str, speed_m_s: float, duration_s: float, wheelbase_m: float,
                 x_start_m: float = 0.0) -> None:
        _check_motion(speed_m_s, duration_s)
        self._name = name
        self._v = float(speed_m_s)
        self._duration = float(duration_s)
        self._wheelbase = float(wheelbase_m)
        self._x_start = float(x_start_m)

    @property
    def name(self) -> str:
        return self._name

    @property
    def speed_m_s(self) -> float:
        return self._v

    @property
    def duration_s(self) -> float:
        return self._duration

    @property
    def wheelbase_m(self) -> float:
        return self._wheelbase

    def _profile(self, x: FloatArray, track: int, deriv: bool) -> FloatArray:
        raise NotImplementedError

    def _eval(self, t_s: ArrayLike, lateral: bool, deriv: bool) -> FloatArray:
        t = _times(t_s)
        x_front = self._x_start + self._v * t
        out = np.empty((t.size, 4))
        for wheel in range(4):
            x = x_front - self._wheelbase if _IS_REAR[wheel] else x_front
            track = (0 if wheel in _RIGHT else 1) + (2 if lateral else 0)
            out[:, wheel] = self._profile(x, track, deriv)
        # d/dt = v d/dx at constant speed
        return out * self._v if deriv else out

    def heights(self, t_s: ArrayLike) -> FloatArray:
        return self._eval(t_s, lateral=False, deriv=False)

    def heights_rate(self, t_s: ArrayLike) -> FloatArray:
        return self._eval(t_s, lateral=False, deriv=True)

    def lateral(self, t_s: ArrayLike) -> FloatArray:
        return self._eval(t_s, lateral=True, deriv=False)

    def lateral_rate(self, t_s: ArrayLike) -> FloatArray:
        return self._eval(t_s, lateral=True, deriv=True)

    def sample(self, dt_s: float, n_steps: int) -> RoadSamples:
        _check_grid(dt_s, n_steps)
        t = np.arange(n_steps, dtype=np.float64) * dt_s
        return RoadSamples(t_s=t, z_m=self.heights(t), zdot_m_s=self.heights_rate(t),
                           y_m=self.lateral(t), ydot_m_s=self.lateral_rate(t))


# --------------------------------------------------------------------------------------------
# ISO 8608 by sinusoid superposition
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class IsoRoadConfig:
    """ISO 8608 random road by sinusoid superposition (see module docstring).

    ``period_m`` is the repeat length P of the profile (frequency step 1/P); ``None`` picks
    ``max(min_period_m, wheelbase + speed * duration)`` rounded up to a whole metre.
    """

    iso_class: str = "C"
    gd_n0_m3: float | None = None  # overrides the class value when given
    band_cyc_m: tuple[float, float] = ISO_BAND_CYC_M
    lr_model: LrModel = "independent"
    coherence_wavelength_m: float | None = None  # None: 4 * track
    lateral_scale: float = 0.1
    period_m: float | None = None
    min_period_m: float = 1000.0

    def __post_init__(self) -> None:
        iso_gd_n0(self.iso_class)  # validates the letter
        lo, hi = self.band_cyc_m
        if not (0.0 < lo < hi and math.isfinite(hi)):
            raise ValueError(
                f"ISO band must satisfy 0 < low < high cycles/m, got {self.band_cyc_m}")
        if self.gd_n0_m3 is not None and not (self.gd_n0_m3 > 0.0):
            raise ValueError(f"gd_n0_m3 must be > 0, got {self.gd_n0_m3}")
        if self.lr_model not in ("independent", "identical", "coherent"):
            raise ValueError(
                f"lr_model must be 'independent', 'identical' or 'coherent', got {self.lr_model!r}")
        if not (math.isfinite(self.lateral_scale) and self.lateral_scale >= 0.0):
            raise ValueError(f"lateral_scale must be >= 0, got {self.lateral_scale}")
        for name in ("period_m", "coherence_wavelength_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")

    @property
    def gd(self) -> float:
        """``Gd(n0)`` in m^3 (override or class value)."""
        return self.gd_n0_m3 if self.gd_n0_m3 is not None else iso_gd_n0(self.iso_class)


class IsoRoad(_DistanceRoad):
    """ISO 8608 random road: exact sinusoid superposition in the spatial domain.

    Each track is ``sum_k Re(c_k exp(2 pi i n_k x))`` with ``n_k = k / P`` and
    ``|c_k|^2 / 2 = int Gd dn`` over the bin ``[n_k - 1/(2P), n_k + 1/(2P)]`` clipped to the
    band. ``sample`` evaluates the sums on the time grid with a chirp-z transform (exact up to
    ~1e-9 relative rounding); ``heights(t)`` at arbitrary times sums directly.
    """

    def __init__(self, config: IsoRoadConfig, *, speed_m_s: float, duration_s: float,
                 seed: int = 0, params: VehicleParams = PAPER, name: str | None = None) -> None:
        super().__init__(name or f"iso-{config.iso_class.upper()}", speed_m_s, duration_s,
                         params.wheelbase_m)
        self.config = config
        needed = params.wheelbase_m + speed_m_s * duration_s
        period = config.period_m or float(math.ceil(max(config.min_period_m, needed)))
        self.period_m = period
        lo, hi = config.band_cyc_m
        dn = 1.0 / period
        k = np.arange(max(1, math.ceil(lo / dn - 0.5)), math.floor(hi / dn + 0.5) + 1)
        if k.size == 0:
            raise ValueError(
                f"ISO band {config.band_cyc_m} holds no frequency of step 1/{period} m")
        self._k = k
        self._n: FloatArray = k.astype(np.float64) * dn
        # Exact bin power: int Gd(n0) n0^2 / n^2 dn = Gd n0^2 (1/a - 1/b)
        a = np.clip(self._n - dn / 2, lo, hi)
        b = np.clip(self._n + dn / 2, lo, hi)
        power = config.gd * ISO_N0_CYC_M**2 * (1.0 / a - 1.0 / b)
        amp = np.sqrt(2.0 * power)
        self._amp = amp
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]

        def phases(rng: np.random.Generator) -> NDArray[np.complex128]:
            return np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, k.size))

        left = amp * phases(streams[0])
        if config.lr_model == "identical":
            right = left.copy()
        elif config.lr_model == "coherent":
            lam = config.coherence_wavelength_m or 4.0 * params.track_m
            g = np.exp(-self._n * lam)  # magnitude-squared coherence
            right = np.sqrt(g) * left + np.sqrt(1.0 - g) * amp * phases(streams[1])
        else:
            right = amp * phases(streams[1])
        s = config.lateral_scale
        # Coefficient rows: track 0 right, 1 left, 2 lateral right, 3 lateral left.
        self._coef = np.stack([right, left, s * amp * phases(streams[2]),
                               s * amp * phases(streams[3])])

    @property
    def frequencies_cyc_m(self) -> FloatArray:
        """Spatial frequencies of the components (cycles/m)."""
        return self._n.copy()

    @property
    def component_amplitudes_m(self) -> FloatArray:
        """Amplitude of each cosine component of a vertical track (m)."""
        return self._amp.copy()

    def _profile(self, x: FloatArray, track: int, deriv: bool) -> FloatArray:
        return self._direct(x, [track], deriv)[:, 0]

    def _direct(self, x: FloatArray, tracks: list[int], deriv: bool) -> FloatArray:
        """Direct sums of the given tracks at distances x: shape (x.size, len(tracks))."""
        c = self._coef[tracks].T
        if deriv:
            c = c * (2j * np.pi * self._n)[:, None]
        out = np.empty((x.size, len(tracks)), dtype=np.float64)
        step = max(1, 2_000_000 // self._n.size)  # bound the (chunk, components) matrix
        for i in range(0, x.size, step):
            xs = x[i:i + step]
            out[i:i + step] = (np.exp(2j * np.pi * np.outer(xs, self._n)) @ c).real
        return out

    def _eval(self, t_s: ArrayLike, lateral: bool, deriv: bool) -> FloatArray:
        # One exponential matrix per axle serves both tracks (half the work of per wheel).
        t = _times(t_s)
        x_front = self._x_start + self._v * t
        base = 2 if lateral else 0
        out = np.empty((t.size, 4))
        out[:, [0, 1]] = self._direct(x_front, [base, base + 1], deriv)
        out[:, [2, 3]] = self._direct(x_front - self._wheelbase, [base, base + 1], deriv)
        return out * self._v if deriv else out

    def sample(self, dt_s: float, n_steps: int) -> RoadSamples:
        _check_grid(dt_s, n_steps)
        t = np.arange(n_steps, dtype=np.float64) * dt_s
        v, dx = self._v, self._v * dt_s
        # Rows: 4 wheels x (z, y) x (value, d/dx). Rear = phase shift by -2 pi n L (exact delay).
        rear_shift = np.exp(-2j * np.pi * self._n * self._wheelbase)
        dphase = 2j * np.pi * self._n
        rows = []
        for lateral in (False, True):
            for wheel in range(4):
                track = (0 if wheel in _RIGHT else 1) + (2 if lateral else 0)
                c = self._coef[track] * (rear_shift if _IS_REAR[wheel] else 1.0)
                rows.append(c)
                rows.append(c * dphase)
        coef = np.stack(rows)
        out = np.empty((coef.shape[0], n_steps))
        from scipy.signal import czt  # at first use: scipy.signal takes a second to import

        w = np.exp(2j * np.pi * dx / self.period_m)  # one time step, one frequency step
        k0 = self._k[0]
        for start in range(0, n_steps, _CZT_BLOCK):
            m = min(_CZT_BLOCK, n_steps - start)
            x0 = self._x_start + start * dx
            block = czt(coef * np.exp(2j * np.pi * self._n * x0), m=m, w=w, a=1.0, axis=-1)
            block *= np.exp(2j * np.pi * k0 * np.arange(m) * dx / self.period_m)
            out[:, start:start + m] = block.real
        vals = out.reshape(2, 4, 2, n_steps)  # (lateral, wheel, deriv, time)
        return RoadSamples(t_s=t, z_m=vals[0, :, 0].T.copy(), zdot_m_s=v * vals[0, :, 1].T,
                           y_m=vals[1, :, 0].T.copy(), ydot_m_s=v * vals[1, :, 1].T)


# --------------------------------------------------------------------------------------------
# ISO 8608 by filtered white noise (paper Ref. 29)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WhiteNoiseRoadConfig:
    """Filtered white noise ``dz/dt = -2 pi n00 v z + 2 pi n0 sqrt(Gd v / 2) w`` (unit
    two-sided intensity ``w``; see the module docstring for the factor 2).

    The process is generated once on an internal grid of ``internal_dt_s`` from
    ``-wheelbase / v`` to the duration (stationary start); values between grid points are
    interpolated linearly, and the derivative is the slope of that interpolant (the process
    itself has no derivative; its value is meaningful only well below ``1/(2 internal_dt_s)``).
    ``lr_model`` may be ``"independent"`` or ``"identical"``.
    """

    iso_class: str = "C"
    gd_n0_m3: float | None = None
    n00_cyc_m: float = WHITE_NOISE_N00_CYC_M
    lr_model: LrModel = "independent"
    lateral_scale: float = 0.1
    internal_dt_s: float = 1e-3

    def __post_init__(self) -> None:
        iso_gd_n0(self.iso_class)
        if self.gd_n0_m3 is not None and not (self.gd_n0_m3 > 0.0):
            raise ValueError(f"gd_n0_m3 must be > 0, got {self.gd_n0_m3}")
        if not (self.n00_cyc_m > 0.0):
            raise ValueError(f"n00_cyc_m must be > 0, got {self.n00_cyc_m}")
        if self.lr_model not in ("independent", "identical"):
            raise ValueError(
                f"white-noise road lr_model must be 'independent' or 'identical', "
                f"got {self.lr_model!r}")
        if not (math.isfinite(self.lateral_scale) and self.lateral_scale >= 0.0):
            raise ValueError(f"lateral_scale must be >= 0, got {self.lateral_scale}")
        if not (self.internal_dt_s > 0.0):
            raise ValueError(f"internal_dt_s must be > 0, got {self.internal_dt_s}")

    @property
    def gd(self) -> float:
        return self.gd_n0_m3 if self.gd_n0_m3 is not None else iso_gd_n0(self.iso_class)


def white_noise_target_psd(f_hz: ArrayLike, gd_n0_m3: float, speed_m_s: float,
                           n00_cyc_m: float = WHITE_NOISE_N00_CYC_M) -> FloatArray:
    """One-sided temporal PSD (m^2/Hz) of the filtered white noise road:
    ``n0^2 Gd(n0) v / ((n00 v)^2 + f^2)``, which tends to the ISO ``Gd(f/v)/v`` for f >> n00 v."""
    f = np.asarray(f_hz, dtype=float)
    v = speed_m_s
    return ISO_N0_CYC_M**2 * gd_n0_m3 * v / ((n00_cyc_m * v) ** 2 + f**2)


def ornstein_uhlenbeck(rng: np.random.Generator, n: int, dt_s: float, rate_1_s: float,
                       gain: float) -> FloatArray:
    """Exact samples of ``dz/dt = -rate z + gain w`` (unit two-sided white noise ``w``),
    started from the stationary distribution (variance ``gain^2 / (2 rate)``)."""
    phi = math.exp(-rate_1_s * dt_s)
    sigma_stat = gain / math.sqrt(2.0 * rate_1_s)
    sigma_step = sigma_stat * math.sqrt(1.0 - phi * phi)
    e = rng.standard_normal(n)
    z = np.empty(n)
    if n == 0:
        return z
    z[0] = sigma_stat * e[0]
    # Recursive AR(1) filter: z[k] = phi z[k-1] + sigma_step e[k]
    from scipy.signal import lfilter

    z[1:] = lfilter([sigma_step], [1.0, -phi], e[1:], zi=[phi * z[0]])[0]
    return z


class WhiteNoiseRoad(_DistanceRoad):
    """ISO 8608 random road by filtered white noise (temporal generator, see config)."""

    def __init__(self, config: WhiteNoiseRoadConfig, *, speed_m_s: float, duration_s: float,
                 seed: int = 0, params: VehicleParams = PAPER, name: str | None = None) -> None:
        super().__init__(name or f"iso-{config.iso_class.upper()}-wn", speed_m_s, duration_s,
                         params.wheelbase_m)
        self.config = config
        v, h = self._v, config.internal_dt_s
        self._dx = v * h
        # Grid in distance covering the rear axle at t = 0 to the front axle at the end.
        self._x0 = -params.wheelbase_m
        n = math.ceil((params.wheelbase_m + v * duration_s) / self._dx) + 2
        self._x_grid = self._x0 + np.arange(n) * self._dx
        rate = 2.0 * np.pi * config.n00_cyc_m * v
        gain = 2.0 * np.pi * ISO_N0_CYC_M * math.sqrt(config.gd * v / 2.0)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
        tracks = [ornstein_uhlenbeck(r, n, h, rate, gain) for r in rngs]
        if config.lr_model == "identical":
            tracks[0] = tracks[1]
        tracks[2] = tracks[2] * config.lateral_scale
        tracks[3] = tracks[3] * config.lateral_scale
        self._tracks = np.stack(tracks)

    def _profile(self, x: FloatArray, track: int, deriv: bool) -> FloatArray:
        grid, prof = self._x_grid, self._tracks[track]
        if x.size and (x.min() < grid[0] - 1e-9 or x.max() > grid[-1] + 1e-9):
            raise ValueError(
                f"white-noise road generated for {self._duration} s only; requested distance "
                f"{x.min():.2f}..{x.max():.2f} m is outside {grid[0]:.2f}..{grid[-1]:.2f} m")
        if not deriv:
            return np.interp(x, grid, prof)
        slope = np.diff(prof) / self._dx
        idx = np.clip(((x - grid[0]) / self._dx).astype(int), 0, slope.size - 1)
        return slope[idx]


# --------------------------------------------------------------------------------------------
# The paper's bump
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BumpConfig:
    """Sinusoidal pulse under both tracks (paper Sect. 4.1).

    ``shape = "one-minus-cos"`` (default): ``z = A/2 (1 - cos(2 pi s))`` for the pulse phase
    ``s`` in [0, 1], peak height ``A`` at mid-pulse, zero slope at both ends (continuous z and
    dz/dt). ``"half-sine"``: ``z = A sin(pi s)``, peak ``A``, slope jumps at the ends.
    ``amplitude_m`` is the peak height. The pulse lasts ``duration_s`` under each wheel (its
    length in distance is ``speed * duration_s``); the front wheels reach it at ``start_s``,
    the rear wheels ``wheelbase / speed`` later.
    """

    amplitude_m: float = BUMP_AMPLITUDE_M
    duration_s: float = BUMP_DURATION_S
    start_s: float = BUMP_START_S
    shape: BumpShape = "one-minus-cos"

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude_m):
            raise ValueError(f"bump amplitude must be finite, got {self.amplitude_m}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"bump duration must be > 0, got {self.duration_s} s")
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"bump start time must be >= 0, got {self.start_s} s")
        if self.shape not in ("one-minus-cos", "half-sine"):
            raise ValueError(
                f"bump shape must be 'one-minus-cos' or 'half-sine', got {self.shape!r}")


class BumpRoad(_DistanceRoad):
    """The paper's bump (see :class:`BumpConfig`); no lateral excitation."""

    def __init__(self, config: BumpConfig = BumpConfig(), *,
                 speed_m_s: float = BUMP_SPEED_KMH * KMH, duration_s: float,
                 params: VehicleParams = PAPER, name: str = "bump") -> None:
        super().__init__(name, speed_m_s, duration_s, params.wheelbase_m)
        self.config = config
        self._x_bump = self._v * config.start_s
        self._len = self._v * config.duration_s

    def front_end_s(self) -> float:
        """Time the front wheels leave the bump (s)."""
        return self.config.start_s + self.config.duration_s

    def rear_end_s(self) -> float:
        """Time the rear wheels leave the bump (s): the end of the excitation."""
        return self.front_end_s() + self._wheelbase / self._v

    def _profile(self, x: FloatArray, track: int, deriv: bool) -> FloatArray:
        if track >= 2:
            return np.zeros(x.size)
        s = (x - self._x_bump) / self._len
        inside = (s >= 0.0) & (s <= 1.0)
        A = self.config.amplitude_m
        if self.config.shape == "one-minus-cos":
            val = (A * np.pi / self._len) * np.sin(2 * np.pi * s) if deriv else \
                0.5 * A * (1.0 - np.cos(2 * np.pi * s))
        else:
            val = (A * np.pi / self._len) * np.cos(np.pi * s) if deriv else A * np.sin(np.pi * s)
        return np.where(inside, val, 0.0)


# --------------------------------------------------------------------------------------------
# Measured profile from CSV
# --------------------------------------------------------------------------------------------

CSV_REQUIRED_COLUMNS = ("distance_m", "left_m", "right_m")
CSV_OPTIONAL_COLUMNS = ("lateral_left_m", "lateral_right_m")


@dataclass(frozen=True)
class CsvProfile:
    """Track profiles read from CSV (see :func:`read_profile_csv`)."""

    distance_m: FloatArray
    left_m: FloatArray
    right_m: FloatArray
    lateral_left_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    lateral_right_m: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1] - self.distance_m[0])


def read_profile_csv(path: str | Path) -> CsvProfile:
    """Read a measured road profile.

    Format: comma-separated, a header row naming the columns (any order, extra columns
    ignored), required ``distance_m`` (strictly increasing, m), ``left_m`` and ``right_m``
    (heights of the left and right tracks, m); optional ``lateral_left_m`` and
    ``lateral_right_m`` (lateral excitation y_e, m; zero when absent). At least two rows.
    Lines starting with ``#`` are skipped. Raises ValueError with the reason.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"road profile CSV not found: {p}")
    with p.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"road profile CSV {p} is empty "
                         f"(needs a header {','.join(CSV_REQUIRED_COLUMNS)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_REQUIRED_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"road profile CSV {p} is missing column(s) {', '.join(missing)}; "
                         f"header must name {', '.join(CSV_REQUIRED_COLUMNS)}, got {header}")
    wanted = list(CSV_REQUIRED_COLUMNS) + [c for c in CSV_OPTIONAL_COLUMNS if c in header]
    cols: dict[str, list[float]] = {c: [] for c in wanted}
    for line_no, row in enumerate(rows[1:], start=2):
        for c in wanted:
            i = header.index(c)
            cell = row[i].strip() if i < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"road profile CSV {p} line {line_no}: column {c} value "
                                 f"{cell!r} is not a number") from None
            if not math.isfinite(value):
                raise ValueError(f"road profile CSV {p} line {line_no}: column {c} value "
                                 f"{cell!r} is not finite (NaN/inf)")
            cols[c].append(value)
    d = np.asarray(cols["distance_m"])
    if d.size < 2:
        raise ValueError(f"road profile CSV {p} needs at least 2 data rows, got {d.size}")
    bad = np.nonzero(np.diff(d) <= 0.0)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"road profile CSV {p}: distance_m must be strictly increasing; "
                         f"row {i + 2} has {d[i]} and row {i + 3} has {d[i + 1]}")
    zero = np.zeros(0)
    return CsvProfile(
        distance_m=d, left_m=np.asarray(cols["left_m"]), right_m=np.asarray(cols["right_m"]),
        lateral_left_m=np.asarray(cols["lateral_left_m"]) if "lateral_left_m" in cols else zero,
        lateral_right_m=np.asarray(cols["lateral_right_m"]) if "lateral_right_m" in cols else zero,
    )


class CsvRoad(_DistanceRoad):
    """A measured profile driven at constant speed.

    At ``t = 0`` the rear axle is at the first profile distance and the front axle one
    wheelbase further, so both axles stay on measured data: the profile must be at least
    ``wheelbase + speed * duration`` long. Heights are linearly interpolated in distance;
    the derivative is ``speed`` times the slope of the segment (piecewise constant).
    """

    def __init__(self, profile: CsvProfile, *, speed_m_s: float, duration_s: float,
                 params: VehicleParams = PAPER, name: str = "csv") -> None:
        super().__init__(name, speed_m_s, duration_s, params.wheelbase_m,
                         x_start_m=float(profile.distance_m[0]) + params.wheelbase_m)
        need = params.wheelbase_m + speed_m_s * duration_s
        if profile.length_m < need - 1e-9:
            raise ValueError(
                f"road profile {name} is {profile.length_m:.3f} m long but {duration_s} s at "
                f"{speed_m_s * 3.6:.1f} km/h needs {need:.3f} m (wheelbase "
                f"{params.wheelbase_m:.3f} m + {speed_m_s * duration_s:.3f} m driven)")
        self.profile = profile
        n = profile.distance_m.size
        lat_r = profile.lateral_right_m if profile.lateral_right_m.size else np.zeros(n)
        lat_l = profile.lateral_left_m if profile.lateral_left_m.size else np.zeros(n)
        self._tracks = (profile.right_m, profile.left_m, lat_r, lat_l)

    def _profile(self, x: FloatArray, track: int, deriv: bool) -> FloatArray:
        d = self.profile.distance_m
        if x.size and (x.min() < d[0] - 1e-9 or x.max() > d[-1] + 1e-9):
            raise ValueError(f"road profile {self._name} covers {d[0]}..{d[-1]} m; requested "
                             f"distance {x.min():.3f}..{x.max():.3f} m (time beyond the profile)")
        prof = self._tracks[track]
        if not deriv:
            return np.interp(x, d, prof)
        slope = np.diff(prof) / np.diff(d)
        idx = np.clip(np.searchsorted(d, x, side="right") - 1, 0, slope.size - 1)
        return slope[idx]


# --------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------

SCENARIOS: tuple[str, ...] = ("bump", "c-road", *(f"iso-{c}" for c in ISO_CLASSES), "csv:PATH")
_ISO_RE = re.compile(r"^iso-([A-Ha-h])$")


def check_scenario(scenario: str) -> str:
    """``scenario`` if it names a road of :func:`make_road` (``csv:`` paths are read only
    by it); ValueError naming the choices otherwise."""
    if scenario in ("bump", "c-road") or _ISO_RE.match(scenario) or scenario.startswith("csv:"):
        return scenario
    raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")


def make_road(scenario: str, *, speed_kmh: float | None = None, duration_s: float, seed: int = 0,
              params: VehicleParams = PAPER, generator: str = "sinusoids",
              lr_model: LrModel = "independent", lateral_scale: float = 0.1,
              bump_start_s: float = BUMP_START_S, bump_shape: BumpShape = "one-minus-cos",
              bump_amplitude_m: float = BUMP_AMPLITUDE_M,
              bump_duration_s: float = BUMP_DURATION_S,
              band_cyc_m: Sequence[float] = ISO_BAND_CYC_M) -> Road:
    """Build a road for a named scenario.

    Scenarios: ``bump`` (default 30 km/h), ``c-road`` (ISO class C, default 60 km/h),
    ``iso-A`` .. ``iso-H`` (default 60 km/h), ``csv:PATH`` (default 60 km/h).
    ``generator`` selects the random-road method: ``"sinusoids"`` or ``"white-noise"``.
    Geometry (wheelbase) comes from ``params``. Bad input raises ValueError.
    """
    if not isinstance(scenario, str) or not scenario.strip():
        raise ValueError(
            f"road scenario must be a non-empty string; choose from {', '.join(SCENARIOS)}")
    s = scenario.strip()
    if not math.isfinite(duration_s) or duration_s < 0.0:
        raise ValueError(f"road duration must be >= 0 s, got {duration_s}")
    if speed_kmh is not None and not (math.isfinite(speed_kmh) and speed_kmh > 0.0):
        raise ValueError(f"vehicle speed must be > 0 km/h, got {speed_kmh}")
    band = (float(band_cyc_m[0]), float(band_cyc_m[1]))

    def speed(default_kmh: float) -> float:
        return (speed_kmh if speed_kmh is not None else default_kmh) * KMH

    if s.lower() == "bump":
        cfg = BumpConfig(amplitude_m=bump_amplitude_m, duration_s=bump_duration_s,
                         start_s=bump_start_s, shape=bump_shape)
        return BumpRoad(cfg, speed_m_s=speed(BUMP_SPEED_KMH), duration_s=duration_s,
                        params=params)
    iso_class: str | None = None
    if s.lower() == "c-road":
        iso_class = "C"
    elif m := _ISO_RE.match(s):
        iso_class = m.group(1).upper()
    if iso_class is not None:
        name = "c-road" if s.lower() == "c-road" else f"iso-{iso_class}"
        if generator == "sinusoids":
            return IsoRoad(IsoRoadConfig(iso_class=iso_class, band_cyc_m=band, lr_model=lr_model,
                                         lateral_scale=lateral_scale),
                           speed_m_s=speed(C_ROAD_SPEED_KMH), duration_s=duration_s, seed=seed,
                           params=params, name=name)
        if generator == "white-noise":
            return WhiteNoiseRoad(WhiteNoiseRoadConfig(iso_class=iso_class, lr_model=lr_model,
                                                       lateral_scale=lateral_scale),
                                  speed_m_s=speed(C_ROAD_SPEED_KMH), duration_s=duration_s,
                                  seed=seed, params=params, name=f"{name}-wn")
        raise ValueError(f"random road generator must be 'sinusoids' or 'white-noise', "
                         f"got {generator!r}")
    if s.lower().startswith("csv:"):
        path = s[4:].strip()
        if not path:
            raise ValueError("road scenario 'csv:PATH' needs a file path after 'csv:'")
        return CsvRoad(read_profile_csv(path), speed_m_s=speed(C_ROAD_SPEED_KMH),
                       duration_s=duration_s, params=params, name=f"csv:{Path(path).name}")
    raise ValueError(f"unknown road scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
