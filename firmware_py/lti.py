"""Discrete linear controller block ``x+ = A x + B v``, ``y = C x + D v`` (pure).

Every gain designed offline (LQG, H-infinity, reference models) is stored as one of
these in a calibration file, so the firmware only runs matrix-vector products.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_py.linalg import Matrix, Vector, as_matrix, hstack, matvec, shape


@dataclass(frozen=True)
class DiscreteLTI:
    """Matrices of a discrete state-space block with sample period ``dt_s``."""

    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix
    dt_s: float
    # [A | B] and [C | D], so one product over [x, v] gives each result
    _AB: Matrix = field(init=False, repr=False, compare=False)
    _CD: Matrix = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n, n2 = shape(self.A)
        nb, m = shape(self.B)
        p, nc = shape(self.C)
        pd, md = shape(self.D)
        if n != n2 or nb != n or nc != n or pd != p or md != m:
            raise ValueError(
                f"inconsistent state-space shapes A{n}x{n2} B{nb}x{m} C{p}x{nc} D{pd}x{md}")
        if not self.dt_s > 0.0:
            raise ValueError(f"sample period must be > 0 s, got {self.dt_s}")
        object.__setattr__(self, "_AB", hstack(self.A, self.B))
        object.__setattr__(self, "_CD", hstack(self.C, self.D))

    @property
    def n_states(self) -> int:
        return len(self.A)

    @property
    def n_inputs(self) -> int:
        return len(self.B[0]) if self.B else len(self.D[0])

    @property
    def n_outputs(self) -> int:
        return len(self.C) if self.C else len(self.D)

    def zero_state(self) -> Vector:
        return (0.0,) * self.n_states

    def step(self, x: Sequence[float], v: Sequence[float]) -> tuple[Vector, Vector]:
        """One sample: returns ``(x_next, y)``."""
        if len(x) != len(self.A) or len(v) != len(self.B[0]):
            raise ValueError(f"state-space step needs {len(self.A)} states and "
                             f"{len(self.B[0])} inputs, got {len(x)} and {len(v)}")
        z = (*x, *v)
        return matvec(self._AB, z), matvec(self._CD, z)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], name: str = "lti") -> DiscreteLTI:
        try:
            return cls(
                A=as_matrix(data["A"], f"{name}.A"),
                B=as_matrix(data["B"], f"{name}.B"),
                C=as_matrix(data["C"], f"{name}.C"),
                D=as_matrix(data["D"], f"{name}.D"),
                dt_s=float(data["dt_s"]),
            )
        except KeyError as exc:
            raise ValueError(f"{name} lacks matrix {exc.args[0]}") from exc

    def to_dict(self) -> dict[str, Any]:
        return {"A": [list(r) for r in self.A], "B": [list(r) for r in self.B],
                "C": [list(r) for r in self.C], "D": [list(r) for r in self.D], "dt_s": self.dt_s}
