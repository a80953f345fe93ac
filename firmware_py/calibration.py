"""Versioned calibration files: the gains the design module computed, as the firmware loads them.

A calibration is JSON with ``format = "fourwics-calibration"`` and an integer
``schema_version``; ``calibration_version`` names the data set. It records the
fingerprint of the vehicle parameter set it was designed for, so a runner can refuse a
calibration that does not match its vehicle, and ``apply_delay_s`` (D_apply): every
wheel's command of cycle k takes effect at ``t_k + D_apply`` (offline, lockstep and real
time alike; the ECUs' give-up instants follow from it, :mod:`firmware_py.comm.let`).
Loading validates shapes and finiteness and raises ``ValueError`` with a one-line reason.
"""

from __future__ import annotations

import importlib.resources
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_py.linalg import Matrix, as_matrix, is_finite
from firmware_py.lti import DiscreteLTI
from firmware_py.signals import WHEELS

FORMAT = "fourwics-calibration"
SCHEMA_VERSION = 2  # 2: center preview feed-forward, step E, running bounds
# package data of firmware_py (versioned JSON files shipped in the wheel)
CALIBRATION_DIR = Path(str(importlib.resources.files("firmware_py") / "calibration"))
KINDS = ("4wics", "centralized", "centralized-preview")
# D_apply: the plant applies every wheel's command of cycle k at t_k + D_apply (logical
# execution time); a calibration without the field gets this (s)
DEFAULT_APPLY_DELAY_S = 0.007


@dataclass(frozen=True)
class ForceLimits:
    """Actuator limits: force (N) and force rate (N/s)."""

    force_max_N: float
    force_rate_max_N_s: float

    def __post_init__(self) -> None:
        if not (self.force_max_N > 0.0 and self.force_rate_max_N_s > 0.0):
            raise ValueError("force limits must be > 0")


@dataclass(frozen=True)
class PreviewTaps:
    """Road-preview feed-forward (m/s^2 of target per m of road at ``now + tau``)."""

    front_tau_s: tuple[float, ...]
    rear_tau_s: tuple[float, ...]
    front_own: tuple[float, ...]  # on the corner's own track
    front_opp: tuple[float, ...]  # on the opposite track
    rear_own: tuple[float, ...]
    rear_opp: tuple[float, ...]
    lookahead_m: float  # how far ahead of the front axle the preview sensor sees


@dataclass(frozen=True)
class StepE:
    """Step-E correction ``c+ = leak c + gain (reference - rebuilt)``, bounded to +/- max."""

    gain: float
    leak: float
    max_m_s2: float


@dataclass(frozen=True)
class Bounds:
    """3-sigma bounds: running sigma per channel started at ``sigma0``, at least ``floor``."""

    sigma0: tuple[float, ...]  # [z'', theta'', phi'', y'', psi''], SI
    floor: tuple[float, ...]
    time_constant_s: float


@dataclass(frozen=True)
class CenterCalibration:
    """Center layer: preview feed-forward, lateral reference, geometry, force split, step E."""

    lateral_reference: DiscreteLTI  # v = dy_e/dt(4) m/s -> [y'', psi'']
    preview: PreviewTaps
    step_e: StepE
    bounds: Bounds
    masses_kg: tuple[float, ...]  # decoupled quarter masses m_c1..m_c4 (Eqs. 22-25)
    corner_x_m: tuple[float, ...]  # pitch arms, Eqs. 11-14
    corner_y_m: tuple[float, ...]  # roll arms
    corner_long_m: tuple[float, ...]  # yaw arms (front +)
    l_f_m: float
    l_r_m: float
    l_1_m: float
    l_2_m: float
    force_split_y: Matrix  # (4, 2): [y'', psi''] -> corner forces F_iy (N)
    reverse_z: Matrix  # (3, 4): corner accelerations -> [z'', theta'', phi''] (step E)
    reverse_y: Matrix  # (2, 4): corner lateral accelerations -> [y'', psi'']
    preview_history: int  # samples of front preview kept for the rear delay

    @property
    def wheelbase_m(self) -> float:
        return self.l_f_m + self.l_r_m


@dataclass(frozen=True)
class LocalCalibration:
    """One local layer: its strategy, controller block and error compensation."""

    wheel: str
    strategy: str  # "lqg" or "hinf"
    controller: DiscreteLTI  # v = [sprung acc, unsprung acc, defl, defl rate, target] -> u
    sprung_mass_kg: float
    comp_gain: float  # step (c): fraction of m_s * error added per round
    comp_leak: float  # per-round retention of the compensation (0..1)
    comp_max_N: float


@dataclass(frozen=True)
class CentralPreviewCalibration:
    """Centralized LQG with wheelbase preview: one block from ``[20 measurements; F; R]``
    to the four forces, ``F``/``R`` the (right, left) road heights at the front/rear axle
    at ``now + j T`` (``j < n_front`` / ``n_rear``), read from the front preview history."""

    controller: DiscreteLTI
    n_front: int
    n_rear: int
    lookahead_m: float  # how far ahead of the front axle the preview sensor sees
    wheelbase_m: float
    preview_history: int  # front preview samples the history may hold


@dataclass(frozen=True)
class Calibration:
    kind: str
    calibration_version: str
    vehicle_name: str
    vehicle_fingerprint: str
    control_period_s: float
    design_speed_m_s: float
    limits: ForceLimits
    center: CenterCalibration | None = None
    locals: tuple[LocalCalibration, ...] | None = None
    centralized: DiscreteLTI | None = None
    centralized_preview: CentralPreviewCalibration | None = None
    # when a command of cycle k takes effect: t_k + apply_delay_s (s, 0 <= D <= period)
    apply_delay_s: float = DEFAULT_APPLY_DELAY_S
    # the input delay the gains were designed for (s); a run at another D_apply is not the
    # loop they were designed for
    design_input_delay_s: float = 0.0

    @property
    def control_period_ns(self) -> int:
        return round(self.control_period_s * 1e9)

    @property
    def apply_delay_ns(self) -> int:
        return round(self.apply_delay_s * 1e9)


def default_calibration_path(kind: str) -> Path:
    if kind not in KINDS:
        raise ValueError(f"no calibration kind {kind!r}; known: {', '.join(KINDS)}")
    return CALIBRATION_DIR / f"{kind}.json"


def _floats(data: Any, n: int, name: str) -> tuple[float, ...]:
    if not isinstance(data, list) or len(data) != n:
        raise ValueError(f"calibration field {name} needs {n} numbers")
    out = tuple(float(v) for v in data)
    if not is_finite(out):
        raise ValueError(f"calibration field {name} holds a non-finite value")
    return out


def _matrix(data: Any, rows: int, cols: int, name: str) -> Matrix:
    m = as_matrix(data, name)
    if len(m) != rows or any(len(r) != cols for r in m):
        raise ValueError(f"calibration field {name} must be {rows}x{cols}")
    return m


def _lti(data: Any, n_in: int, n_out: int, dt_s: float, name: str) -> DiscreteLTI:
    if not isinstance(data, Mapping):
        raise ValueError(f"calibration field {name} must be an object of matrices")
    lti = DiscreteLTI.from_dict(data, name)
    if lti.n_inputs != n_in or lti.n_outputs != n_out:
        raise ValueError(f"calibration field {name} must map {n_in} inputs to {n_out} outputs")
    if abs(lti.dt_s - dt_s) > 1e-12:
        raise ValueError(f"calibration field {name} was sampled at {lti.dt_s} s, not {dt_s} s")
    return lti


def _center(d: Mapping[str, Any], dt_s: float) -> CenterCalibration:
    pv = d["preview"]
    nf = len(pv["front_tau_s"])
    nr = len(pv["rear_tau_s"])
    se = d["step_e"]
    bd = d["bounds"]
    step_e = StepE(float(se["gain"]), float(se["leak"]), float(se["max_m_s2"]))
    if not (0.0 <= step_e.leak < 1.0 and step_e.max_m_s2 >= 0.0):
        raise ValueError("center.step_e needs 0 <= leak < 1 and max_m_s2 >= 0")
    bounds = Bounds(_floats(bd["sigma0"], 5, "center.bounds.sigma0"),
                    _floats(bd["floor"], 5, "center.bounds.floor"),
                    float(bd["time_constant_s"]))
    if not bounds.time_constant_s > 0.0:
        raise ValueError("center.bounds.time_constant_s must be > 0")
    return CenterCalibration(
        lateral_reference=_lti(d["lateral_reference"], 4, 2, dt_s, "center.lateral_reference"),
        preview=PreviewTaps(
            front_tau_s=_floats(pv["front_tau_s"], nf, "center.preview.front_tau_s"),
            rear_tau_s=_floats(pv["rear_tau_s"], nr, "center.preview.rear_tau_s"),
            front_own=_floats(pv["front_own"], nf, "center.preview.front_own"),
            front_opp=_floats(pv["front_opp"], nf, "center.preview.front_opp"),
            rear_own=_floats(pv["rear_own"], nr, "center.preview.rear_own"),
            rear_opp=_floats(pv["rear_opp"], nr, "center.preview.rear_opp"),
            lookahead_m=float(pv["lookahead_m"])),
        step_e=step_e,
        bounds=bounds,
        masses_kg=_floats(d["masses_kg"], 4, "center.masses_kg"),
        corner_x_m=_floats(d["corner_x_m"], 4, "center.corner_x_m"),
        corner_y_m=_floats(d["corner_y_m"], 4, "center.corner_y_m"),
        corner_long_m=_floats(d["corner_long_m"], 4, "center.corner_long_m"),
        l_f_m=float(d["l_f_m"]),
        l_r_m=float(d["l_r_m"]),
        l_1_m=float(d["l_1_m"]),
        l_2_m=float(d["l_2_m"]),
        force_split_y=_matrix(d["force_split_y"], 4, 2, "center.force_split_y"),
        reverse_z=_matrix(d["reverse_z"], 3, 4, "center.reverse_z"),
        reverse_y=_matrix(d["reverse_y"], 2, 4, "center.reverse_y"),
        preview_history=int(d["preview_history"]),
    )


def _local(wheel: str, d: Mapping[str, Any], dt_s: float) -> LocalCalibration:
    strategy = str(d["strategy"])
    if strategy not in ("lqg", "hinf"):
        raise ValueError(f"local.{wheel}.strategy must be 'lqg' or 'hinf', got {strategy!r}")
    leak = float(d["comp_leak"])
    if not 0.0 <= leak < 1.0:
        raise ValueError(f"local.{wheel}.comp_leak must be in [0, 1)")
    return LocalCalibration(
        wheel=wheel,
        strategy=strategy,
        controller=_lti(d["controller"], 5, 1, dt_s, f"local.{wheel}.controller"),
        sprung_mass_kg=float(d["sprung_mass_kg"]),
        comp_gain=float(d["comp_gain"]),
        comp_leak=leak,
        comp_max_N=float(d["comp_max_N"]),
    )


def _central_preview(d: Mapping[str, Any], dt_s: float) -> CentralPreviewCalibration:
    n_front, n_rear = int(d["n_front"]), int(d["n_rear"])
    history = int(d["preview_history"])
    if not (n_front >= 1 and n_rear >= 1 and history >= 2):
        raise ValueError("centralized_preview needs n_front, n_rear >= 1 and "
                         "preview_history >= 2")
    la, wb = float(d["lookahead_m"]), float(d["wheelbase_m"])
    if not (la >= 0.0 and wb > 0.0 and is_finite((la, wb))):
        raise ValueError("centralized_preview needs lookahead_m >= 0 and wheelbase_m > 0")
    n_in = 20 + 2 * (n_front + n_rear)
    return CentralPreviewCalibration(
        controller=_lti(d["controller"], n_in, 4, dt_s, "centralized_preview.controller"),
        n_front=n_front, n_rear=n_rear, lookahead_m=la, wheelbase_m=wb,
        preview_history=history)


def calibration_from_dict(data: Mapping[str, Any], expected_fingerprint: str | None = None,
                          expected_kind: str | None = None) -> Calibration:
    """Validate and freeze a calibration; ``expected_fingerprint`` checks the vehicle,
    ``expected_kind`` the kind."""
    if data.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} file (format = {data.get('format')!r})")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"calibration schema_version {data.get('schema_version')!r} is not "
                         f"supported (this firmware reads {SCHEMA_VERSION})")
    kind = data.get("kind")
    if kind not in KINDS:
        raise ValueError(f"calibration kind {kind!r} unknown; known: {', '.join(KINDS)}")
    if expected_kind is not None and kind != expected_kind:
        raise ValueError(f"calibration {data.get('calibration_version')!r} is {kind!r}: this "
                         f"needs a {expected_kind!r} calibration")
    fingerprint = str(data.get("vehicle_fingerprint", ""))
    if expected_fingerprint is not None and fingerprint != expected_fingerprint:
        raise ValueError(
            f"calibration {data.get('calibration_version')!r} was designed for vehicle "
            f"{data.get('vehicle_name')!r} ({fingerprint[:12]}), not this vehicle "
            f"({expected_fingerprint[:12]}); run `fourwics design` for it")
    try:
        dt_s = float(data["control_period_s"])
        apply_s = float(data.get("apply_delay_s", DEFAULT_APPLY_DELAY_S))
        design_s = float(data.get("design_input_delay_s", 0.0))
        for name, v in (("apply_delay_s", apply_s), ("design_input_delay_s", design_s)):
            if not (math.isfinite(v) and 0.0 <= v <= dt_s):
                raise ValueError(f"calibration {name} {v} must be in [0, "
                                 f"control_period_s = {dt_s}] s")
        lim = data["limits"]
        common: dict[str, Any] = dict(
            kind=kind,
            calibration_version=str(data["calibration_version"]),
            vehicle_name=str(data["vehicle_name"]),
            vehicle_fingerprint=fingerprint,
            control_period_s=dt_s,
            design_speed_m_s=float(data["design_speed_m_s"]),
            limits=ForceLimits(float(lim["force_max_N"]), float(lim["force_rate_max_N_s"])),
            apply_delay_s=apply_s,
            design_input_delay_s=design_s,
        )
        if kind == "4wics":
            loc = data["local"]
            return Calibration(**common, center=_center(data["center"], dt_s),
                               locals=tuple(_local(w, loc[w], dt_s) for w in WHEELS))
        if kind == "centralized-preview":
            return Calibration(**common, centralized_preview=_central_preview(
                data["centralized_preview"], dt_s))
        return Calibration(**common, centralized=_lti(data["centralized"], 20, 4, dt_s,
                                                      "centralized"))
    except KeyError as exc:
        raise ValueError(f"calibration lacks field {exc.args[0]!r}") from exc
    except (TypeError, AttributeError) as exc:
        raise ValueError(f"calibration is malformed: {exc}") from exc


def load_calibration(path: str | Path, expected_fingerprint: str | None = None,
                     expected_kind: str | None = None) -> Calibration:
    """Read and validate a calibration file (see :func:`calibration_from_dict`)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError as exc:
        raise ValueError(f"calibration file not found: {p}") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"calibration file {p} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"calibration file {p} must hold a JSON object")
    return calibration_from_dict(data, expected_fingerprint, expected_kind)
