"""Magic Formula lateral tire force (pure, per unit vertical load).

``Fy / Fz = D sin(C atan(B a - E (B a - atan(B a))))`` with the slip angle ``a`` in rad
(design notes: B = 10, C = 1.9, D = 1.0, E = 0.97 for a passenger car). The curve is odd
in ``a``, its slope at zero is ``B C D`` and its peak ``D`` is reached where
``C atan(B a - E (B a - atan(B a))) = pi / 2``.
"""

from __future__ import annotations

import math


def magic_formula(slip_rad: float, B: float, C: float, D: float, E: float) -> float:
    """Normalised lateral force ``Fy / Fz = D sin(C atan(B a - E (B a - atan(B a))))``.

    ``slip_rad`` is the slip angle ``a`` in rad; multiply by the vertical load (N) for
    the force. The result has the sign of the slip; the caller applies the force
    against the slip.
    """
    ba = B * slip_rad
    return D * math.sin(C * math.atan(ba - E * (ba - math.atan(ba))))


def magic_formula_with_slope(
    slip_rad: float, B: float, C: float, D: float, E: float
) -> tuple[float, float]:
    """``(Fy / Fz, d(Fy / Fz) / da)`` at slip angle ``a`` (rad); the slope is in 1/rad."""
    ba = B * slip_rad
    phi = ba - E * (ba - math.atan(ba))
    u = C * math.atan(phi)
    dphi = B * (1.0 - E + E / (1.0 + ba * ba))
    return D * math.sin(u), D * math.cos(u) * C / (1.0 + phi * phi) * dphi


def cornering_stiffness_per_load(B: float, C: float, D: float) -> float:
    """Slope ``d(Fy/Fz)/da`` at zero slip (1/rad): ``B C D``."""
    return B * C * D

