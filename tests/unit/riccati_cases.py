"""Shared cases of the Riccati tests: the design's own equations, a Newton refinement of
a reference solution, and random stabilizable equations (hypothesis)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl
from hypothesis import assume
from hypothesis import strategies as st

from design.calibrate import DesignSettings
from design.full_vehicle import CentralWeights
from design.full_vehicle import lqg_problem as central_problem
from design.quarter_car import LocalWeights, QuarterCar, lqg_problem
from design.sampled import DiscreteLQGProblem
from firmware_py.calibration import DEFAULT_APPLY_DELAY_S
from plant_sim.params import PAPER


def _augmented(prob: DiscreteLQGProblem) -> dict[str, tuple[np.ndarray, ...]]:
    """The two equations of :func:`design.sampled.lqg_controller` (previous command state,
    the filter on the model weighted by its prescribed degree of stability)."""
    n, m = prob.Bd.shape
    A, B = prob.augmented()
    C = np.hstack([prob.Cy, prob.Dy])
    Qn = np.zeros((n + m, n + m))
    Qn[:n, :n] = prob.Qn
    Qn[n:, n:] = 1e-12 * np.eye(m)
    return {"lqr": (A, B, prob.Q, prob.R, prob.N),
            "kalman": ((A / prob.filter_decay).T, C.T, Qn, prob.Rn,
                       np.zeros((n + m, C.shape[0])))}


def quarter(i: int) -> QuarterCar:
    p = PAPER
    return QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                      p.k_u_N_m[i])


def design_equations() -> dict[str, tuple[np.ndarray, ...]]:
    """Every Riccati equation of the shipped design (H-infinity at the shipped level)."""
    eqs = {}
    d = DEFAULT_APPLY_DELAY_S
    rear = lqg_problem(quarter(2), LocalWeights(), 0.02, d, DesignSettings().coupling_force_N)
    for name, eq in _augmented(rear).items():
        eqs[f"local {name}"] = eq
    for name, eq in _augmented(central_problem(PAPER, CentralWeights(), 0.02, d)).items():
        eqs[f"centralized {name}"] = eq
    return eqs


def newton_refined(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                   S: np.ndarray, X: np.ndarray, steps: int = 4) -> np.ndarray:
    """Hewer's Newton iteration (Stein equations by scipy) started from ``X``."""
    for _ in range(steps):
        K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + S.T)
        Ak = A - B @ K
        X = sl.solve_discrete_lyapunov(Ak.T, Q - S @ K - K.T @ S.T + K.T @ R @ K)
        X = 0.5 * (X + X.T)
    return X


def _random_eq(draw: st.DrawFn, indefinite: bool) -> tuple[np.ndarray, ...]:
    n = draw(st.integers(2, 8))
    m = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= draw(st.floats(0.3, 1.6)) / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q = C.T @ C + 1e-3 * np.eye(n)
    D = rng.normal(size=(m, m))
    R = D.T @ D + np.eye(m)
    S = 0.1 * rng.normal(size=(n, m))
    if indefinite:  # a game: an extra disturbance column with -gamma^2
        B = np.hstack([B, 0.3 * rng.normal(size=(n, 1))])
        R = sl.block_diag(R, -25.0 * np.eye(1))
        S = np.hstack([S, np.zeros((n, 1))])
    return A, B, Q, R, S


def controllability_ratio(A: np.ndarray, B: np.ndarray) -> float:
    """Smallest over largest singular value of ``[B, AB, ..., A^(n-1) B]``."""
    n = A.shape[0]
    sv = np.linalg.svd(np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)]),
                       compute_uv=False)
    return float(sv[-1] / sv[0])


@st.composite
def random_equations(draw: st.DrawFn, indefinite: bool = False,
                     well_conditioned: bool = True) -> tuple[np.ndarray, ...]:
    """Random stabilizable equations. ``well_conditioned``: the controllability ratio is at
    least 1e-2; below it the solution itself is ill-determined (residuals of 1e-12 with
    solutions 1e-6 apart, any solver), so only residuals can be compared there."""
    eq = _random_eq(draw, indefinite)
    if well_conditioned:
        assume(controllability_ratio(eq[0], eq[1]) >= 1e-2)
    return eq


def weakly_controllable() -> tuple[np.ndarray, ...]:
    """An 8-state equation with a controllability ratio of 1.2e-3 on which the doubling
    alone leaves a residual of 1.6e-10 (found by search over seeds)."""
    rng = np.random.default_rng(1015)
    A = rng.normal(size=(8, 8))
    A *= 1.5 / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(8, 1))
    C = rng.normal(size=(8, 8))
    return A, B, C.T @ C + 1e-3 * np.eye(8), np.array([[11.0]]), 0.1 * rng.normal(size=(8, 1))
