"""Vehicle parameter sets (SI units), built once and frozen.

The ``paper`` set is Table 1 of the 4WICS paper used verbatim, read as follows (see
also the README's "Model and design choices"):

* Table 1 lists ``k_u1, k_u2`` twice and ``m_u3, m_u2``: read as ``k_u = 175500 N/m`` on
  all four tires, ``m_u = 40 kg`` front and ``35.5 kg`` rear.
* ``I_x = I_y = 1230 kg m^2`` is unusual (roll inertia is normally much smaller than
  pitch inertia) and ``m_c = 730 kg`` is about half a common full car; kept verbatim.
* ``c_p = 12829 N s/m`` gives a seat damping ratio near 7.9 (an almost rigid seat);
  ``1282.9`` would give 0.79. Kept verbatim; override with a file to change it.

Wheel order everywhere in this project: 0 = front right (paper wheel 1), 1 = front
left (2), 2 = rear right (3), 3 = rear left (4).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

GRAVITY_M_S2 = 9.81


def _four(front: float, rear: float) -> tuple[float, float, float, float]:
    return (front, front, rear, rear)


@dataclass(frozen=True)
class TireParams:
    """Magic Formula lateral tire: ``Fy = D sin(C atan(B a - E (B a - atan(B a))))``.

    ``a`` is the slip angle in rad and ``D = mu * Fz`` (dimensionless peak factor times
    the vertical load). Defaults are a common passenger-car set from the design notes.
    """

    B: float = 10.0
    C: float = 1.9
    D: float = 1.0
    E: float = 0.97

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, float | int) and math.isfinite(v)):
                raise ValueError(f"tire parameter {f.name} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Full-vehicle parameters of the paper's Fig. 1 (SI units: kg, m, N/m, N s/m)."""

    name: str = "paper"
    m_c_kg: float = 730.0  # sprung body mass
    I_y_kgm2: float = 1230.0  # pitch inertia
    I_x_kgm2: float = 1230.0  # roll inertia (verbatim Table 1, see module doc)
    I_z_kgm2: float = 460.0  # yaw inertia
    m_p_kg: float = 75.0  # driver (seat) mass
    k_p_N_m: float = 8791.0  # seat stiffness
    c_p_Ns_m: float = 12829.0  # seat damping (verbatim Table 1, see module doc)
    m_u_kg: tuple[float, float, float, float] = _four(40.0, 35.5)
    k_m_N_m: tuple[float, float, float, float] = _four(19960.0, 17500.0)  # suspension springs
    c_m_Ns_m: tuple[float, float, float, float] = _four(1290.0, 1620.0)  # suspension dampers
    k_u_N_m: tuple[float, float, float, float] = _four(175500.0, 175500.0)  # tire vertical
    c_u_Ns_m: tuple[float, float, float, float] = _four(0.0, 0.0)  # tire damping (paper: none)
    l_f_m: float = 1.011  # CG to front axle
    l_r_m: float = 1.803  # CG to rear axle
    l_1_m: float = 0.761  # CG to right track
    l_2_m: float = 0.761  # CG to left track
    l_3_m: float = 0.755  # lateral offset of the seat (to the left, from Eq. 4)
    l_4_m: float = 0.755  # longitudinal offset of the seat (forward, from Eq. 3)
    travel_limit_m: float = 0.1  # suspension travel, +/- (bump stop engages beyond)
    tire_deflection_limit_m: float = 0.1  # tire deflection, +/-
    bump_stop_k_N_m: float = 500000.0  # stiffness of the bump stop beyond the travel limit
    tire: TireParams = field(default_factory=TireParams)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, float) and not math.isfinite(v):
                    raise ValueError(f"vehicle parameter {f.name} is not finite: {v}")
        positive = ("m_c_kg", "I_y_kgm2", "I_x_kgm2", "I_z_kgm2", "m_p_kg", "l_f_m", "l_r_m",
                    "l_1_m", "l_2_m", "travel_limit_m", "tire_deflection_limit_m")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"vehicle parameter {name} must be > 0, got {getattr(self, name)}")
        for name in ("m_u_kg", "k_m_N_m", "k_u_N_m"):
            value = getattr(self, name)
            if len(value) != 4 or min(value) <= 0.0:
                raise ValueError(f"vehicle parameter {name} needs four values > 0, got {value}")
        if self.bump_stop_k_N_m < 0.0:
            raise ValueError(f"vehicle parameter bump_stop_k_N_m must be >= 0, "
                             f"got {self.bump_stop_k_N_m}")
        for name in ("c_m_Ns_m", "c_u_Ns_m"):
            value = getattr(self, name)
            if len(value) != 4 or min(value) < 0.0:
                raise ValueError(f"vehicle parameter {name} needs four values >= 0, got {value}")

    # --- geometry -------------------------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        return self.l_f_m + self.l_r_m

    @property
    def track_m(self) -> float:
        return self.l_1_m + self.l_2_m

    @property
    def corner_x_m(self) -> tuple[float, float, float, float]:
        """Pitch arm of each corner in ``z_ci = z_c + x_i theta + y_i phi`` (Eqs. 11-14)."""
        return (-self.l_f_m, -self.l_f_m, self.l_r_m, self.l_r_m)

    @property
    def corner_y_m(self) -> tuple[float, float, float, float]:
        """Roll arm of each corner (pitch positive nose-down, roll positive right-up)."""
        return (self.l_1_m, -self.l_2_m, self.l_1_m, -self.l_2_m)

    @property
    def corner_long_m(self) -> tuple[float, float, float, float]:
        """Longitudinal position of each axle, forward positive (for yaw and road delay)."""
        return (self.l_f_m, self.l_f_m, -self.l_r_m, -self.l_r_m)

    @property
    def seat_x_m(self) -> float:
        """Pitch arm of the seat: ``z_seat = z_c - l_4 theta - l_3 phi`` (Eqs. 3, 4)."""
        return -self.l_4_m

    @property
    def seat_y_m(self) -> float:
        return -self.l_3_m

    @property
    def decoupled_masses_kg(self) -> tuple[float, float, float, float]:
        """Quarter-vehicle sprung masses ``m_c1..m_c4`` of Eqs. 22-25."""
        denom = self.wheelbase_m * self.track_m
        m = self.m_c_kg
        return (
            self.l_r_m * self.l_2_m / denom * m,
            self.l_r_m * self.l_1_m / denom * m,
            self.l_f_m * self.l_2_m / denom * m,
            self.l_f_m * self.l_1_m / denom * m,
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


PAPER = VehicleParams()

# Table 1 with a realistically loaded body. The paper's premise is sprung-mass variation,
# and 730 kg is about half a full car's body for these springs (design notes): add four
# 75 kg occupants (300 kg, over the CG: kept simple) and scale the body inertias with the
# mass (occupants spread over the cabin). Everything else is Table 1. Static tire loads
# rise from 1.5-3.2 kN to 2.0-4.2 kN (rear right the lightest in both).
LOADED_EXTRA_KG = 300.0
_LOAD_SCALE = (PAPER.m_c_kg + LOADED_EXTRA_KG) / PAPER.m_c_kg
PAPER_LOADED = dataclasses.replace(
    PAPER, name="paper-loaded", m_c_kg=PAPER.m_c_kg + LOADED_EXTRA_KG,
    I_y_kgm2=PAPER.I_y_kgm2 * _LOAD_SCALE, I_x_kgm2=PAPER.I_x_kgm2 * _LOAD_SCALE,
    I_z_kgm2=PAPER.I_z_kgm2 * _LOAD_SCALE)
PARAM_SETS: dict[str, VehicleParams] = {"paper": PAPER, "paper-loaded": PAPER_LOADED}


def params_from_dict(data: dict[str, Any], base: VehicleParams = PAPER) -> VehicleParams:
    """Return ``base`` with the entries of ``data`` overridden; unknown keys are errors."""
    known = {f.name for f in dataclasses.fields(VehicleParams)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown vehicle parameter(s): {', '.join(unknown)}")
    changes: dict[str, Any] = {}
    for key, value in data.items():
        current = getattr(base, key)
        try:
            if key == "tire":
                if not isinstance(value, dict):
                    raise ValueError("needs an object of B, C, D, E")
                tire_known = {f.name for f in dataclasses.fields(TireParams)}
                bad = sorted(set(value) - tire_known)
                if bad:
                    raise ValueError(f"unknown tire parameter(s): {', '.join(bad)}")
                changes[key] = dataclasses.replace(
                    current, **{k: float(v) for k, v in value.items()})
            elif isinstance(current, tuple):
                if not isinstance(value, list | tuple) or len(value) != 4:
                    raise ValueError("needs a list of four numbers")
                changes[key] = tuple(float(v) for v in value)
            elif isinstance(current, str):
                changes[key] = str(value)
            else:
                changes[key] = float(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"vehicle parameter {key}: {exc}") from exc
    return dataclasses.replace(base, **changes)


def load_params(path: str | Path | None) -> VehicleParams:
    """Load a parameter set: ``None`` or ``"paper"`` is Table 1, ``"paper-loaded"`` Table 1
    with four occupants (:data:`PAPER_LOADED`), else a JSON file of overrides."""
    if path is None:
        return PAPER
    if str(path) in PARAM_SETS:
        return PARAM_SETS[str(path)]
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError as exc:
        raise ValueError(f"vehicle parameter file not found: {p}") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"vehicle parameter file {p} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"vehicle parameter file {p} must hold a JSON object")
    data.setdefault("name", p.stem)
    return params_from_dict(data)


def with_payload(params: VehicleParams, payload_kg: float, *, forward_m: float | None = None,
                 left_m: float | None = None) -> VehicleParams:
    """``params`` with a point mass ``payload_kg`` (kg) rigidly added to the sprung body.

    The payload sits at ``forward_m`` ahead of and ``left_m`` to the left of the body's
    centre of gravity (m; default: the seat position, ``l_4`` forward and ``l_3`` left).
    The body mass grows by the payload, the centre of gravity moves towards it (so the
    axle and track arms ``l_f, l_r, l_1, l_2`` and the seat offsets ``l_3, l_4``, all
    measured from the CG, change; wheelbase and track do not) and the pitch, roll and
    yaw inertias about the new CG grow by the parallel-axis terms
    ``m M / (M + m) * d^2``. The seat mass ``m_p`` and everything unsprung are unchanged.
    A payload of 0 returns ``params`` itself. Negative or non-finite payloads raise
    ValueError. This is a plant-side variation: the calibrations stay tied to the
    nominal vehicle's :func:`fingerprint`.
    """
    if not (isinstance(payload_kg, float | int) and math.isfinite(payload_kg)
            and payload_kg >= 0.0):
        raise ValueError(f"payload must be a finite mass >= 0 kg, got {payload_kg!r}")
    if payload_kg == 0.0:
        return params
    a = params.l_4_m if forward_m is None else float(forward_m)
    b = params.l_3_m if left_m is None else float(left_m)
    m_body = params.m_c_kg
    m_new = m_body + payload_kg
    shift_fwd = payload_kg * a / m_new  # CG moves this far forward (m)
    shift_left = payload_kg * b / m_new  # and this far to the left (m)
    reduced = m_body * payload_kg / m_new  # kg, parallel-axis factor about the new CG
    return dataclasses.replace(
        params,
        name=f"{params.name}+{payload_kg:g}kg",
        m_c_kg=m_new,
        I_y_kgm2=params.I_y_kgm2 + reduced * a * a,
        I_x_kgm2=params.I_x_kgm2 + reduced * b * b,
        I_z_kgm2=params.I_z_kgm2 + reduced * (a * a + b * b),
        l_f_m=params.l_f_m - shift_fwd,
        l_r_m=params.l_r_m + shift_fwd,
        l_1_m=params.l_1_m + shift_left,
        l_2_m=params.l_2_m - shift_left,
        l_3_m=params.l_3_m - shift_left,
        l_4_m=params.l_4_m - shift_fwd,
    )


def fingerprint(params: VehicleParams) -> str:
    """SHA-256 of the parameter values (name excluded): ties a calibration to its vehicle."""
    import hashlib

    data = params.to_dict()
    data.pop("name", None)
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
