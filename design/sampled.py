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


def van_loan(F: FloatArray, H: FloatArray, tau_s: float) -> tuple[FloatArray, FloatArray]:
    """``(e^{F tau}, integral_0^tau e^{F' s} H e^{F s} ds)`` by one exponential (Van Loan)."""
    k = F.shape[0]
    big = np.zeros((2 * k, 2 * k))
    big[:k, :k] = -F.T
    big[:k, k:] = H
    big[k:, k:] = F
    e = expm(big * tau_s)
    W = e[k:, k:].T @ e[:k, k:]
    return e[k:, k:], 0.5 * (W + W.T)


@dataclass(frozen=True)
class DelayedSampling:
    """One control period ``T`` of ``x' = A x + B u(t) + G w`` whose command takes effect
    ``D`` after the sample: ``u(t) = u_prev`` on ``[0, D)`` and ``u`` on ``[D, T)``; ``w``
    (e.g. a road velocity) held over the whole period.

    ``x+ = Ad x + B1 u_prev + B0 u + Gd w`` with ``B0 = int_0^{T-D} e^{As} ds B`` and
    ``B1 = e^{A(T-D)} int_0^D e^{As} ds B`` (``D = 0``: ``B1 = 0``, the plain ZOH), and
    ``W``, the cost ``int_0^T |Cz x + Dz u(t)|^2 + r_force |u(t)|^2 dt`` as a quadratic
    form over ``[x; u_prev; u; w]``, integrated piecewise (Van Loan on each piece).
    """

    Ad: FloatArray
    B0: FloatArray
    B1: FloatArray
    Gd: FloatArray
    W: FloatArray
    delay_s: float

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    @property
    def m(self) -> int:
        return self.B0.shape[1]

    def cost_blocks(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(Q, N, R)`` of the cost over ``xi = [x; u_prev]`` and ``u`` (``w`` zero):
        ``xi' Q xi + 2 xi' N u + u' R u``."""
        k = self.n + self.m
        W = self.W
        return W[:k, :k], W[:k, k:k + self.m], W[k:k + self.m, k:k + self.m]


def delayed_sampling(A: FloatArray, B: FloatArray, Cz: FloatArray, Dz: FloatArray,
                     dt_s: float, delay_s: float, r_force: float = 0.0,
                     G: FloatArray | None = None) -> DelayedSampling:
    """:class:`DelayedSampling` of ``(A, B, G)`` with performance ``z = Cz x + Dz u(t)``
    and force weight ``r_force`` per N^2 per s; ValueError unless ``0 <= D <= T``."""
    if not 0.0 <= delay_s <= dt_s:
        raise ValueError(f"input delay {delay_s} s must be within the period {dt_s} s")
    n, m = B.shape
    G = np.zeros((n, 0)) if G is None else G
    g = G.shape[1]
    k = n + 2 * m + g  # e = [x; u_prev; u; w], constant but for x
    cz = Cz.shape[0]

    def piece(col: int) -> tuple[FloatArray, FloatArray]:
        """``(F, H)`` of the piece where the command block at column ``col`` acts."""
        F = np.zeros((k, k))
        F[:n, :n] = A
        F[:n, col:col + m] = B
        F[:n, n + 2 * m:] = G
        Cbar = np.zeros((cz + m, k))
        Cbar[:cz, :n] = Cz
        Cbar[:cz, col:col + m] = Dz
        Cbar[cz:, col:col + m] = np.sqrt(r_force) * np.eye(m)
        return F, Cbar.T @ Cbar

    E1, W1 = van_loan(*piece(n), delay_s)  # [0, D): the previous command
    E2, W2 = van_loan(*piece(n + m), dt_s - delay_s)  # [D, T): this period's
    E = E2 @ E1
    W = W1 + E1.T @ W2 @ E1
    W = 0.5 * (W + W.T)
    return DelayedSampling(E[:n, :n], E[:n, n + m:n + 2 * m], E[:n, n:n + m],
                           E[:n, n + 2 * m:], W, delay_s)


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
    _, W = van_loan(F, Cbar.T @ Cbar, dt_s)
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
    """A discrete plant whose previous command is a state of the design model.

    States ``x``; a command ``u`` takes effect ``delay_s`` after its sample:
    ``x+ = Ad x + Bprev u_prev + Bd u`` (``Bprev = 0`` without delay). Measurements at a
    sample see the command still acting there, the previous one: ``y_k = Cy x_k + Dy
    u_{k-1}``. The cost is over ``xi = [x; u_prev]`` and ``u``: ``xi' Q xi + 2 xi' N u +
    u' R u`` per period (``Q`` (n+m, n+m), ``N`` (n+m, m)).
    """

    Ad: FloatArray
    Bd: FloatArray
    Bprev: FloatArray
    Q: FloatArray
    R: FloatArray
    N: FloatArray
    Qn: FloatArray  # process noise covariance per sample
    Cy: FloatArray
    Dy: FloatArray
    Rn: FloatArray  # measurement noise covariance
    delay_s: float = 0.0
    # the Kalman filter's prescribed degree of stability: its error decays at least as
    # filter_decay^k (exponential data weighting, a fading-memory filter; 1: the plain one)
    filter_decay: float = 1.0

    def augmented(self) -> tuple[FloatArray, FloatArray]:
        """``(A, B)`` of ``xi = [x; u_prev]``: ``xi+ = A xi + B u``."""
        n, m = self.Bd.shape
        A = np.zeros((n + m, n + m))
        A[:n, :n] = self.Ad
        A[:n, n:] = self.Bprev
        return A, np.vstack([self.Bd, np.eye(m)])


def lqg_problem_of(ds: DelayedSampling, Qn: FloatArray, Cy: FloatArray, Dy: FloatArray,
                   Rn: FloatArray, filter_decay: float = 1.0) -> DiscreteLQGProblem:
    """The :class:`DiscreteLQGProblem` of a delayed sampling and its noise model."""
    Q, N, R = ds.cost_blocks()
    return DiscreteLQGProblem(ds.Ad, ds.B0, ds.B1, Q, R, N, Qn, Cy, Dy, Rn, ds.delay_s,
                              filter_decay)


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

    The plant is augmented with the previous command so the acceleration measurements'
    feedthrough and the input delay are modelled exactly. Controller input ``v = y``. The two
    residuals are named ``lqr`` and ``kalman``.
    """
    n, m = prob.Bd.shape
    A, B = prob.augmented()
    lq = checked(dlqr(A, B, prob.Q, prob.R, prob.N), "LQ regulator")
    K = lq.K
    Cy = np.hstack([prob.Cy, prob.Dy])
    Qn = np.zeros((n + m, n + m))
    Qn[:n, :n] = prob.Qn
    Qn[n:, n:] = 1e-12 * np.eye(m)  # the held command is known exactly
    kf = checked(kalman_predictor(A / prob.filter_decay, Cy, Qn, prob.Rn), "Kalman filter")
    P = kf.X  # a-priori covariance (of the weighted model with filter_decay < 1)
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
                       ctrl: ControllerMatrices, Bprev: FloatArray | None = None) -> float:
    """Spectral radius of plant + controller (plant measurement sees the held command;
    ``Bprev``: the previous command's share of the period, an input delay)."""
    n, m = Bd.shape
    nc = ctrl.A.shape[0]
    Bp = np.zeros((n, m)) if Bprev is None else Bprev
    # states [x, u_prev, xc]; u = Cc xc + Dc (Cy x + Dy u_prev)
    Ku_x = ctrl.D @ Cy
    Ku_u = ctrl.D @ Dy
    Ku_c = ctrl.C
    top = np.hstack([Ad + Bd @ Ku_x, Bp + Bd @ Ku_u, Bd @ Ku_c])
    mid = np.hstack([Ku_x, Ku_u, Ku_c])
    bot = np.hstack([ctrl.B @ Cy, ctrl.B @ Dy, ctrl.A])
    Acl = np.vstack([top, mid, bot])
    assert Acl.shape == (n + m + nc, n + m + nc)
    return float(max(abs(np.linalg.eigvals(Acl))))


def stable_lqg(prob: DiscreteLQGProblem, dt_s: float, what: str) -> ControllerMatrices:
    """:func:`lqg_controller` with the closed loop on the plant checked stable."""
    ctrl = lqg_controller(prob, dt_s)
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, ctrl, prob.Bprev)
    if rho >= 1.0:
        raise RuntimeError(f"{what} closed loop unstable (spectral radius {rho:.4f})")
    return ControllerMatrices(ctrl.A, ctrl.B, ctrl.C, ctrl.D, dt_s, rho, ctrl.residuals)
