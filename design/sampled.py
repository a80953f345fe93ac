"""Sampled-data design helpers: cost and noise discretisation, LQG as one LTI block.

Everything here runs offline (design time). The result of a design is a discrete
state-space controller ``x+ = Ac x + Bc v, u = Cc x + Dc v`` that the firmware runs
with plain matrix-vector products. Riccati equations go through :mod:`design.riccati`
(residual-verified); python-control only builds and samples models.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from design.riccati import RESIDUAL_LIMIT, DareSolution, dlqr, kalman_predictor

FloatArray = NDArray[np.float64]


def zoh(A: FloatArray, B: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold discretisation with python-control's ``sample_system``."""
    n, m = B.shape
    sysc = control.ss(A, B, np.zeros((1, n)), np.zeros((1, m)))
    sysd = control.sample_system(sysc, dt_s, method="zoh")
    return np.asarray(sysd.A), np.asarray(sysd.B)


def sampled_cost(A: FloatArray, B: FloatArray, Cz: FloatArray, Dz: FloatArray,
                 dt_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Discrete ``(Q, R, N)`` equal to the integral of ``|Cz x + Dz u|^2`` over a ZOH period.

    Van Loan's method on ``F = [[A, B], [0, 0]]``: the cost between samples is
    penalised too, which matters for modes near the Nyquist frequency (the wheel hop).
    """
    n, m = B.shape
    F = np.zeros((n + m, n + m))
    F[:n, :n] = A
    F[:n, n:] = B
    Cbar = np.hstack([Cz, Dz])
    Qbar = Cbar.T @ Cbar
    big = np.zeros((2 * (n + m), 2 * (n + m)))
    big[: n + m, : n + m] = -F.T
    big[: n + m, n + m:] = Qbar
    big[n + m:, n + m:] = F
    e = expm(big * dt_s)
    W = e[n + m:, n + m:].T @ e[: n + m, n + m:]
    W = 0.5 * (W + W.T)
    return W[:n, :n], W[n:, n:], W[:n, n:]


def sampled_noise(A: FloatArray, G: FloatArray, W: FloatArray, dt_s: float) -> FloatArray:
    """Covariance over one period of the state response to white noise of intensity ``W``."""
    n = A.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -A
    big[:n, n:] = G @ W @ G.T
    big[n:, n:] = A.T
    e = expm(big * dt_s)
    Q = e[n:, n:].T @ e[:n, n:]
    return 0.5 * (Q + Q.T)


@dataclass(frozen=True)
class DiscreteLQGProblem:
    """A discrete plant with the previous command held in its measurement model.

    States ``x``; command ``u`` acts over the next period; measurements at a sample see
    the command applied during the previous period: ``y_k = Cy x_k + Dy u_{k-1}``.
    """

    Ad: FloatArray
    Bd: FloatArray
    Q: FloatArray
    R: FloatArray
    N: FloatArray
    Qn: FloatArray  # process noise covariance per sample
    Cy: FloatArray
    Dy: FloatArray
    Rn: FloatArray  # measurement noise covariance


@dataclass(frozen=True)
class ControllerMatrices:
    """A designed controller as discrete state-space matrices from ``v`` to ``u``."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    dt_s: float
    closed_loop_spectral_radius: float
    # (equation name, relative residual) of every Riccati solution behind it
    residuals: tuple[tuple[str, float], ...] = ()


def checked(sol: DareSolution, what: str) -> DareSolution:
    """``sol`` if its relative residual is within :data:`RESIDUAL_LIMIT`, else RuntimeError."""
    if not sol.residual <= RESIDUAL_LIMIT:
        raise RuntimeError(f"{what}: Riccati relative residual {sol.residual:.2e} above "
                           f"{RESIDUAL_LIMIT:g}")
    return sol


def lqg_controller(prob: DiscreteLQGProblem, dt_s: float) -> ControllerMatrices:
    """LQR plus a current-estimate Kalman filter (:mod:`design.riccati`), merged into one
    block.

    The plant is augmented with the held previous command so the acceleration
    measurements' feedthrough is modelled exactly. Controller input ``v = y``. The two
    residuals are named ``lqr`` and ``kalman``.
    """
    n, m = prob.Bd.shape
    A = np.zeros((n + m, n + m))
    A[:n, :n] = prob.Ad
    B = np.vstack([prob.Bd, np.eye(m)])
    Q = np.zeros((n + m, n + m))
    Q[:n, :n] = prob.Q
    N = np.vstack([prob.N, np.zeros((m, m))])
    lq = checked(dlqr(A, B, Q, prob.R, N), "LQ regulator")
    K = lq.K
    Cy = np.hstack([prob.Cy, prob.Dy])
    Qn = np.zeros((n + m, n + m))
    Qn[:n, :n] = prob.Qn
    Qn[n:, n:] = 1e-12 * np.eye(m)  # the held command is known exactly
    kf = checked(kalman_predictor(A, Cy, Qn, prob.Rn), "Kalman filter")
    P = kf.X  # a-priori covariance
    Mk = P @ Cy.T @ np.linalg.inv(Cy @ P @ Cy.T + prob.Rn)
    IminusMC = np.eye(n + m) - Mk @ Cy
    ABK = A - B @ K
    Ac = ABK @ IminusMC
    Bc = ABK @ Mk
    Cc = -K @ IminusMC
    Dc = -K @ Mk
    rho = float(max(abs(np.linalg.eigvals(A - B @ K))))
    return ControllerMatrices(Ac, Bc, Cc, Dc, dt_s, rho,
                              (("lqr", lq.residual), ("kalman", kf.residual)))


def closed_loop_radius(Ad: FloatArray, Bd: FloatArray, Cy: FloatArray, Dy: FloatArray,
                       ctrl: ControllerMatrices) -> float:
    """Spectral radius of plant + controller (plant measurement sees the held command)."""
    n, m = Bd.shape
    nc = ctrl.A.shape[0]
    # states [x, u_prev, xc]; u = Cc xc + Dc (Cy x + Dy u_prev)
    Ku_x = ctrl.D @ Cy
    Ku_u = ctrl.D @ Dy
    Ku_c = ctrl.C
    top = np.hstack([Ad + Bd @ Ku_x, Bd @ Ku_u, Bd @ Ku_c])
    mid = np.hstack([Ku_x, Ku_u, Ku_c])
    bot = np.hstack([ctrl.B @ Cy, ctrl.B @ Dy, ctrl.A])
    Acl = np.vstack([top, mid, bot])
    assert Acl.shape == (n + m + nc, n + m + nc)
    return float(max(abs(np.linalg.eigvals(Acl))))


def stable_lqg(prob: DiscreteLQGProblem, dt_s: float, what: str) -> ControllerMatrices:
    """:func:`lqg_controller` with the closed loop on the plant checked stable."""
    ctrl = lqg_controller(prob, dt_s)
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, ctrl)
    if rho >= 1.0:
        raise RuntimeError(f"{what} closed loop unstable (spectral radius {rho:.4f})")
    return ControllerMatrices(ctrl.A, ctrl.B, ctrl.C, ctrl.D, dt_s, rho, ctrl.residuals)
