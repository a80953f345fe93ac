"""Discrete algebraic Riccati equations with a verified residual, and what is built on them.

Every Riccati equation of the design goes through :func:`solve_dare`: the LQ regulators
and Kalman filters of the local and centralized LQG (:mod:`design.sampled`) and both
equations of the H-infinity synthesis (:func:`hinf_controller`). The same algorithm in
pure Python (lists, no numpy) is :mod:`firmware_py.riccati`, which the online redesign
rounds run, MicroPython included; the two agree to rounding.

Conventions (all matrices float64 numpy arrays, units those of the model: ``X`` is cost
per state squared, ``K`` input per state):

* **Control form.** ``X = A'XA - (A'XB + S)(R + B'XB)^-1(B'XA + S') + Q`` with ``Q``, ``R``
  symmetric, ``R`` nonsingular and possibly indefinite (the H-infinity game). The
  *stabilizing* solution makes ``A - B K`` Schur stable, ``K = (R + B'XB)^-1 (B'XA + S')``,
  so the regulator is ``u = -K x``.
* **Filter form** (Kalman, H-infinity estimator): the dual, ``solve_dare(A', C', Qn, Rn,
  Sn)``; its ``X`` is the a-priori error covariance ``P`` and ``K'`` the predictor gain.
* **Relative residual** (:func:`dare_residual`): ``||X - rhs(X)||_F / ||X||_F``, the right
  hand side evaluated in the original (unscaled) coordinates. The design refuses a
  solution above :data:`RESIDUAL_LIMIT`.

Algorithm: the structure-preserving doubling algorithm (SDA; Chu, Fan, Lin, Wang 2004)
on the problem with the cross term removed (``A_s = A - B R^-1 S'``, ``G = B R^-1 B'``,
``H = Q - S R^-1 S'``)::

    W = I + G_k H_k
    A_k+1 = A_k W^-1 A_k
    G_k+1 = G_k + A_k W^-1 G_k A_k'
    H_k+1 = H_k + A_k' H_k W^-1 A_k          -> X (quadratically)

It needs no eigenvectors and no orthogonal factorisation, so it stays accurate on the
badly scaled mechanical models here (scipy's ``solve_discrete_are`` left relative
residuals of 1e-3 and 5e-2 on them) and it handles the indefinite H-infinity equations
unchanged. Before iterating, the problem is **scaled** by powers of two (exact in binary
floating point, so scaling adds no rounding): states ``x = D x~`` with ``d_i = (G_ii /
H_ii)^(1/4)`` (balances the diagonal of the scaled ``G`` and ``H``), inputs so that ``R``
has a unit diagonal, and the whole cost to unit size. See :func:`scaling`. A solution
whose residual is above :data:`REFINE_ABOVE` (badly conditioned equations, none of the
design's) gets one Newton step in defect form (:func:`_refined`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.riccati import grid_level_search

FloatArray = NDArray[np.float64]

RESIDUAL_LIMIT = 1e-10  # worst relative residual the design accepts
MAX_ITER = 100  # SDA converges in 10-15 iterations here; more means no stabilizing solution
SCALE_EXP_LIMIT = 60  # |log2| of a scale factor is clipped to this (no under/overflow)
# ||A_k||_F / max(||A||_F, 1) at convergence: the doubling's A_k decays like the closed
# loop's powers A_cl^(2^k) exactly when the solution is stabilizing
STABLE_DECAY = 1e-6
# iterations allowed after H_k settled for A_k to reach STABLE_DECAY (a slow closed-loop
# mode that the cost hardly weighs: H_k converges an iteration or two before A_k decays)
SETTLE_ITER = 4
PSD_REL_TOL = 1e-9  # X >= 0 test: Cholesky of X + tol * max|X_ii| * I succeeds
REFINE_ABOVE = 1e-11  # above this, one Newton step (the design's worst is 8e-13: untouched)


class RiccatiError(ArithmeticError):
    """No stabilizing solution (or the iteration broke down); the message says why."""


@dataclass(frozen=True)
class DareSolution:
    """Stabilizing solution of one DARE (control form) and its evidence."""

    X: FloatArray
    K: FloatArray  # (R + B'XB)^-1 (B'XA + S'): u = -K x
    residual: float  # relative residual, see dare_residual
    iterations: int
    closed_loop_radius: float  # spectral radius of A - B K (< 1: stabilizing)


def _sym(M: FloatArray) -> FloatArray:
    return 0.5 * (M + M.T)


def _pow2(v: FloatArray) -> FloatArray:
    """Nearest powers of two, exponent clipped to +/- SCALE_EXP_LIMIT."""
    e = np.clip(np.round(np.log2(v)), -SCALE_EXP_LIMIT, SCALE_EXP_LIMIT)
    return np.asarray(2.0**e, dtype=np.float64)


def scaling(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, S: FloatArray
            ) -> tuple[FloatArray, FloatArray, float]:
    """Power-of-two scale factors ``(d, e, c)``: states ``x = diag(d) x~``, inputs ``u =
    diag(e) u~``, cost times ``c``. Exact in floating point, so the scaled problem has the
    same solution up to these factors: ``X = c^-1 D^-1 X~ D^-1``, ``K = E K~ D^-1``."""
    Ri = np.linalg.inv(R)
    G = np.abs(np.diag(B @ Ri @ B.T))
    H = np.abs(np.diag(Q - S @ Ri @ S.T))
    ok = (G > 1e-300) & (H > 1e-300)
    ratio = np.where(ok, G / np.where(ok, H, 1.0), 1.0)
    d = _pow2(ratio**0.25)
    rd = np.abs(np.diag(R))
    e = _pow2(np.where(rd > 1e-300, rd, 1.0) ** -0.5)
    Qt = Q * d[:, None] * d[None, :]
    Rt = R * e[:, None] * e[None, :]
    size = float(np.abs(Qt).max() + np.abs(Rt).max())
    c = float(_pow2(np.array([1.0 / size]))[0]) if size > 0.0 else 1.0
    return d, e, c


def dare_residual(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
                  S: FloatArray | None, X: FloatArray) -> float:
    """``||X - (A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q)||_F / ||X||_F``."""
    S = np.zeros(B.shape) if S is None else S
    L = B.T @ X @ A + S.T
    rhs = A.T @ X @ A - L.T @ np.linalg.solve(R + B.T @ X @ B, L) + Q
    nx = float(np.linalg.norm(X))
    return float(np.linalg.norm(X - rhs)) / nx if nx > 0.0 else float(np.linalg.norm(rhs))


def sda(A: FloatArray, G: FloatArray, H: FloatArray, tol: float = 1e-15,
        max_iter: int = MAX_ITER) -> tuple[FloatArray, int]:
    """The doubling iteration on ``(A, G, H)``; returns ``(H_inf, iterations)``.

    Stops when the relative change of ``H_k`` is at most ``tol`` or stops decreasing once
    below 1e-10 (rounding level) and ``A_k`` has decayed to :data:`STABLE_DECAY`; raises
    :class:`RiccatiError` on breakdown, if it has not converged after ``max_iter``
    iterations, or if ``A_k`` has not decayed within :data:`SETTLE_ITER` iterations after
    ``H_k`` settled (no stabilizing solution).
    """
    n = A.shape[0]
    I = np.eye(n)
    Ak, Gk, Hk = A.copy(), _sym(G), _sym(H)
    a0 = max(float(np.linalg.norm(A)), 1.0)
    last = math.inf
    settle = 0
    for it in range(1, max_iter + 1):
        W = I + Gk @ Hk
        try:
            V = np.linalg.solve(W, np.hstack([Ak, Gk]))
        except np.linalg.LinAlgError as exc:
            raise RiccatiError("doubling broke down (I + G H singular)") from exc
        V1, V2 = V[:, :n], V[:, n:]
        with np.errstate(over="ignore", invalid="ignore"):  # divergence: checked below
            Hn = _sym(Hk + Ak.T @ Hk @ V1)
            Gk = _sym(Gk + Ak @ V2 @ Ak.T)
            Ak = Ak @ V1
        if not np.all(np.isfinite(Hn)):
            raise RiccatiError("doubling diverged (non-finite iterate)")
        with np.errstate(over="ignore", invalid="ignore"):
            nh = float(np.linalg.norm(Hn))
            change = float(np.linalg.norm(Hn - Hk)) / nh if nh > 0.0 else 0.0
        Hk = Hn
        if change <= tol or (change < 1e-10 and change >= last):
            if float(np.linalg.norm(Ak)) <= STABLE_DECAY * a0:
                return Hk, it
            settle += 1  # H_k settled first: A_k squares on while it decays
            if settle > SETTLE_ITER:
                raise RiccatiError("no stabilizing solution (the doubling's A_k does not "
                                   "decay)")
        last = change
    raise RiccatiError(f"doubling did not converge in {max_iter} iterations "
                       f"(last relative change {last:.2e})")


def solve_dare(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
               S: FloatArray | None = None, *, scale: bool = True,
               check_stabilizing: bool = True) -> DareSolution:
    """The stabilizing solution of the control-form DARE (module docstring), by SDA.

    Raises :class:`RiccatiError` when there is none (breakdown, no convergence, or
    ``A - B K`` not Schur stable with ``check_stabilizing``).
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    Q = _sym(np.asarray(Q, dtype=np.float64))
    R = _sym(np.asarray(R, dtype=np.float64))
    S = np.zeros(B.shape) if S is None else np.asarray(S, dtype=np.float64)
    n, m = B.shape
    d, e, c = scaling(A, B, Q, R, S) if scale else (np.ones(n), np.ones(m), 1.0)
    At = A * (1.0 / d)[:, None] * d[None, :]
    Bt = B * (1.0 / d)[:, None] * e[None, :]
    Qt = Q * (c * d)[:, None] * d[None, :]
    Rt = R * (c * e)[:, None] * e[None, :]
    St = S * (c * d)[:, None] * e[None, :]
    try:
        Ri = np.linalg.inv(Rt)
    except np.linalg.LinAlgError as exc:
        raise RiccatiError("R is singular") from exc
    As = At - Bt @ Ri @ St.T
    Xt, iters = sda(As, Bt @ Ri @ Bt.T, Qt - St @ Ri @ St.T)
    Lt = Bt.T @ Xt @ At + St.T
    try:
        Kt = np.linalg.solve(Rt + Bt.T @ Xt @ Bt, Lt)
    except np.linalg.LinAlgError as exc:
        raise RiccatiError("R + B'XB is singular at the solution") from exc
    X = _sym(Xt * (1.0 / (c * d))[:, None] * (1.0 / d)[None, :])
    K = Kt * e[:, None] * (1.0 / d)[None, :]
    res = dare_residual(A, B, Q, R, S, X)
    if res > REFINE_ABOVE:  # ill-conditioned: one Newton step in defect form
        X, K, res = _refined(A, B, Q, R, S, X, K, res)
    rho = float(max(abs(np.linalg.eigvals(A - B @ K))))
    if check_stabilizing and not rho < 1.0:
        raise RiccatiError(f"the solution is not stabilizing (spectral radius {rho:.6f})")
    return DareSolution(X, K, res, iters, rho)


def _gain(A: FloatArray, B: FloatArray, R: FloatArray, S: FloatArray, X: FloatArray
          ) -> FloatArray:
    return np.asarray(np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + S.T), dtype=np.float64)


def _stein_doubling(A: FloatArray, Q: FloatArray, max_iter: int = 60) -> FloatArray | None:
    """``X = A'XA + Q`` by doubling; None unless it converges (``A`` Schur stable)."""
    X = _sym(Q)
    Ak = A.copy()
    for _ in range(max_iter):
        with np.errstate(over="ignore", invalid="ignore"):
            dX = Ak.T @ X @ Ak
            X = _sym(X + dX)
            Ak = Ak @ Ak
            nd, nx = float(np.linalg.norm(dX)), float(np.linalg.norm(X))
        if not (math.isfinite(nx) and np.all(np.isfinite(Ak))):
            return None
        if nd <= 1e-17 * nx:
            return X
    return None


def _refined(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, S: FloatArray,
             X: FloatArray, K: FloatArray, res: float
             ) -> tuple[FloatArray, FloatArray, float]:
    """One Newton step ``X + D``, ``D - Acl' D Acl = rhs(X) - X`` (``Acl = A - B K``): on a
    badly conditioned equation it takes the doubling's answer from about 1e-9 to 1e-12.
    Kept only if it lowers the residual."""
    L = B.T @ X @ A + S.T
    defect = Q + A.T @ X @ A - L.T @ np.linalg.solve(R + B.T @ X @ B, L) - X
    D = _stein_doubling(A - B @ K, defect)
    if D is None:
        return X, K, res
    X2 = _sym(X + D)
    res2 = dare_residual(A, B, Q, R, S, X2)
    if not res2 < res:
        return X, K, res
    return X2, _gain(A, B, R, S, X2), res2


def dlqr(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
         N: FloatArray | None = None) -> DareSolution:
    """LQ regulator of ``x+ = A x + B u`` for ``sum x'Qx + 2x'Nu + u'Ru``: ``u = -K x``."""
    return solve_dare(A, B, Q, R, N)


def kalman_predictor(A: FloatArray, C: FloatArray, Qn: FloatArray, Rn: FloatArray,
                     Sn: FloatArray | None = None) -> DareSolution:
    """Kalman filter of ``x+ = A x + w``, ``y = C x + v`` (``E ww' = Qn``, ``E vv' = Rn``,
    ``E wv' = Sn``): ``X`` of the result is the a-priori covariance ``P``; the predictor
    gain is ``K'`` (``x^+ = A x^ + K'(y - C x^)``), the current-estimate gain ``P C'(C P C'
    + Rn)^-1``."""
    return solve_dare(A.T, C.T, Qn, Rn, Sn)


def solve_stein(A: FloatArray, Q: FloatArray) -> tuple[FloatArray, float]:
    """``X = A'XA + Q`` for Schur-stable ``A`` (the discrete Lyapunov/Stein equation, e.g.
    preview gains beside a Riccati solution) by doubling (Smith): ``X_k+1 = X_k + A_k' X_k
    A_k``, ``A_k+1 = A_k^2``. Returns ``(X, relative residual)``; RiccatiError if ``A`` is
    not stable or the residual exceeds :data:`RESIDUAL_LIMIT`."""
    A = np.asarray(A, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    X = _stein_doubling(A, Q)
    if X is None:
        raise RiccatiError("Stein equation: A is not Schur stable (the doubling does not "
                           "converge)")
    nx = float(np.linalg.norm(X))
    res = float(np.linalg.norm(X - A.T @ X @ A - _sym(Q))) / nx if nx > 0.0 else 0.0
    if not res <= RESIDUAL_LIMIT:
        raise RiccatiError(f"Stein equation: relative residual {res:.2e}")
    return X, res


# -- H-infinity ---------------------------------------------------------------------------

@dataclass(frozen=True)
class HinfPlant:
    """A discrete generalized plant in cost form (``D11 = 0``, ``D22 = 0``).

    ``x+ = A x + B1 w + B2 u``; the performance output's square is ``|z|^2 = x'Qx +
    2x'Nu + u'Ru`` (``R > 0``); the measurement ``y = C2 x + D21 w`` (``D21`` full row
    rank). The H-infinity norm is that of ``w -> z`` (``||z||_2 < gamma ||w||_2``).
    """

    A: FloatArray
    B1: FloatArray
    B2: FloatArray
    Q: FloatArray
    N: FloatArray
    R: FloatArray
    C2: FloatArray
    D21: FloatArray


@dataclass(frozen=True)
class HinfController:
    """The central controller ``xk+ = Ak xk + Bk y``, ``u = Ck xk + Dk y`` at level
    ``gamma``, with the two Riccati solutions it came from."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    gamma: float
    X: DareSolution  # the full-information game equation
    P: DareSolution  # the estimator equation of the transformed plant


def _pos_definite(M: FloatArray) -> bool:
    """By Cholesky, as the portable solver tests it (same decisions near the boundary)."""
    try:
        np.linalg.cholesky(_sym(M))
    except np.linalg.LinAlgError:
        return False
    return True


def _neg_definite(M: FloatArray) -> bool:
    return _pos_definite(-M)


def _pos_semidefinite(M: FloatArray, rel_tol: float = PSD_REL_TOL) -> bool:
    shift = rel_tol * max(float(np.abs(np.diag(M)).max()), 1e-300)
    return _pos_definite(M + shift * np.eye(M.shape[0]))


def hinf_controller(plant: HinfPlant, gamma: float) -> HinfController:
    """Central discrete H-infinity controller at level ``gamma`` (raises :class:`RiccatiError`
    when ``gamma`` is not achievable).

    Step 1, full information: the game equation in control form with ``B = [B1 B2]``,
    ``S = [0 N]``, ``R = diag(-gamma^2 I, R)``. Its stabilizing ``X >= 0`` with
    ``V = R + B2'XB2 > 0`` and ``Delta = -gamma^2 I + B1'XB1 - (B1'XB2) V^-1 (B2'XB1) < 0``
    gives the worst disturbance ``w* = Fw x`` and the control ``u* = Fu x``, and the
    identity ``|z|^2 - gamma^2 |w|^2 + dV = |V^1/2 (u - u_hat)|^2 - |(-Delta)^1/2 (w -
    w*)|^2`` with ``u_hat = Fu x + E (w - w*)``, ``E = -V^-1 B2'XB1``.
    Step 2, output estimation: with ``s = (-Delta)^1/2 (w - w*)`` the problem becomes
    estimating ``u_hat`` from ``y_0..y_k`` with error below ``|s|``. That is the dual of a
    full-information game (the estimator's error system transposed), so its equation is
    the filter form with ``F = A + B1 Fw``, measurement rows ``[C2 + D21 Fw; Fu]``, noise
    ``[B1; D21; E] Omega [.]'`` (``Omega = (-Delta)^-1``) and the ``u_hat`` rows weighted by
    ``-V^-1``. Its stabilizing ``P >= 0`` with ``Re_yy > 0`` and a negative definite Schur
    complement of the ``u_hat`` block gives the a-posteriori estimator gains ``K1``, ``K2``
    and the controller ``u = Fu x^ + K2 (y - Ct x^)``, ``x^+ = F x^ + B2 u + K1 (y - Ct x^)``.
    """
    A, B1, B2 = plant.A, plant.B1, plant.B2
    n, nw = B1.shape
    nu = B2.shape[1]
    ny = plant.C2.shape[0]
    g2 = gamma * gamma
    Bb = np.hstack([B1, B2])
    Rb = np.zeros((nw + nu, nw + nu))
    Rb[:nw, :nw] = -g2 * np.eye(nw)
    Rb[nw:, nw:] = plant.R
    Sb = np.hstack([np.zeros((n, nw)), plant.N])
    Xs = solve_dare(A, Bb, plant.Q, Rb, Sb)
    X = Xs.X
    if not _pos_semidefinite(X):
        raise RiccatiError(f"gamma {gamma:.6g}: X is not positive semidefinite")
    V = plant.R + B2.T @ X @ B2
    if not _pos_definite(V):
        raise RiccatiError(f"gamma {gamma:.6g}: R + B2'XB2 is not positive definite")
    Vi = np.linalg.inv(V)
    XB12 = B1.T @ X @ B2
    Delta = -g2 * np.eye(nw) + B1.T @ X @ B1 - XB12 @ Vi @ XB12.T
    if not _neg_definite(Delta):
        raise RiccatiError(f"gamma {gamma:.6g}: the disturbance block is not negative definite")
    Fw, Fu = -Xs.K[:nw], -Xs.K[nw:]
    E = -Vi @ XB12.T
    Omega = np.linalg.inv(-Delta)
    F = A + B1 @ Fw
    Ct = plant.C2 + plant.D21 @ Fw
    Hh = np.vstack([Ct, Fu])  # measurement rows, then the estimated signal
    Jh = np.vstack([plant.D21, E])
    Rp = _sym(Jh @ Omega @ Jh.T)
    Rp[ny:, ny:] -= Vi
    Ps = solve_dare(F.T, Hh.T, _sym(B1 @ Omega @ B1.T), Rp, B1 @ Omega @ Jh.T)
    P = Ps.X
    if not _pos_semidefinite(P):
        raise RiccatiError(f"gamma {gamma:.6g}: P is not positive semidefinite")
    Re = Rp + Hh @ P @ Hh.T
    Ryy = Re[:ny, :ny]
    if not _pos_definite(Ryy):
        raise RiccatiError(f"gamma {gamma:.6g}: the measurement block is not positive definite")
    Ryy_i = np.linalg.inv(Ryy)
    if not _neg_definite(Re[ny:, ny:] - Re[ny:, :ny] @ Ryy_i @ Re[:ny, ny:]):
        raise RiccatiError(f"gamma {gamma:.6g}: the estimation block is not negative definite")
    K1 = (F @ P @ Ct.T + B1 @ Omega @ plant.D21.T) @ Ryy_i
    K2 = Re[ny:, :ny] @ Ryy_i
    Ck = Fu - K2 @ Ct
    return HinfController(A=F + B2 @ Ck - K1 @ Ct, B=K1 + B2 @ K2, C=Ck, D=K2, gamma=gamma,
                          X=Xs, P=Ps)


def gamma_grid(j: int, per_decade: int) -> float:
    """The ``j``-th level of the geometric grid ``10^(j / per_decade)``."""
    return float(10.0 ** (j / per_decade))


def hinf_optimal_gamma(plant: HinfPlant, per_decade: int = 2000, j_start: int = 0
                       ) -> tuple[int, int]:
    """Smallest achievable level on the grid :func:`gamma_grid`: returns ``(j, tests)``.

    A grid instead of a continuous bisection: near the optimum the existence test is
    ill-conditioned, and a level snapped to the grid (0.115 % apart at 2000 per decade)
    is the same on every machine unless the optimum falls within rounding of a grid
    point. The search starts at ``j_start`` (online: last round's answer), walks away in
    doubling steps until the answer is bracketed, then bisects; the portable solver
    (:func:`firmware_py.riccati.hinf_optimal_gamma`) searches identically.
    """
    tests = 0

    def ok(j: int) -> bool:
        nonlocal tests
        tests += 1
        try:
            hinf_controller(plant, gamma_grid(j, per_decade))
        except RiccatiError:
            return False
        return True

    j = grid_level_search(ok, j_start, per_decade, RiccatiError)
    return j, tests
