"""Portable Riccati solver and the syntheses built on it (CPython and MicroPython alike).

The same algorithm as :mod:`design.riccati` (structure-preserving doubling, power-of-two
scaling, relative residual), in pure Python on lists of row lists of floats, so that an
ECU (or MicroPython) can redesign its own controller when the sprung-mass estimate
changes. :func:`lqg_controller` and :func:`hinf_controller` build the same controller
blocks as the offline design (:mod:`design.sampled`, :mod:`design.riccati`) from the
discrete model; :func:`expm`, :func:`zoh`, :func:`foh`, :func:`van_loan_cost`,
:func:`delayed_sampling` (a command acting part of the period late) and
:func:`van_loan_noise` build that model from the continuous one.

Conventions (see :mod:`design.riccati` for the derivations):

* control-form DARE ``X = A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q``, stabilizing
  solution, ``K = (R + B'XB)^-1 (B'XA + S')``, ``u = -K x``; ``R`` may be indefinite;
* relative residual ``||X - rhs(X)||_F / ||X||_F`` in the original coordinates;
* floating-point operations are counted (``flops()``: a multiply-add is 2, a division
  or square root 1) by every routine here, so a round's arithmetic can be compared
  across architectures independently of the interpreter.

Portable subset (as :mod:`firmware_py.local_core`): no dataclasses, enums, f-strings or
runtime typing, only ``math``; errors are :class:`RiccatiError` (an ``ArithmeticError``).
Not for the 50 Hz control step: a redesign is milliseconds to seconds of arithmetic.
"""

# ruff: noqa: B905, UP031 - MicroPython's zip() has no strict=, and no f-strings here
import math

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing
    from typing import Any  # noqa: F401
except ImportError:  # pragma: no cover
    pass

try:  # noqa: SIM105 - MicroPython may lack operator
    from operator import mul as _mul
except ImportError:  # pragma: no cover
    def _mul(a, b):
        return a * b

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing
    from typing import Optional  # noqa: F401
except ImportError:  # pragma: no cover
    pass

RESIDUAL_LIMIT = 1e-10
MAX_ITER = 100
SCALE_EXP_LIMIT = 60
STABLE_DECAY = 1e-6  # ||A_k|| of the doubling at convergence, relative: a stabilizing solution
SETTLE_ITER = 4  # iterations after H_k settled for A_k to decay (design.riccati.SETTLE_ITER)
PSD_REL_TOL = 1e-9  # X >= 0 test: Cholesky of X + tol * max|X_ii| * I
REFINE_ABOVE = 1e-11  # above this, one Newton step (the design's worst is 8e-13: untouched)
_FLOPS = [0]


class RiccatiError(ArithmeticError):
    """No stabilizing solution, or a breakdown; the message says why."""


def flops():
    # type: () -> int
    """Floating-point operations counted since the last :func:`reset_flops`."""
    return _FLOPS[0]


def reset_flops():
    # type: () -> None
    _FLOPS[0] = 0


def _count(n):
    # type: (int) -> None
    _FLOPS[0] += n


# -- matrices: lists of row lists ------------------------------------------------------

def zeros(n, m):
    # type: (int, int) -> list
    return [[0.0] * m for _ in range(n)]


def eye(n):
    # type: (int) -> list
    out = zeros(n, n)
    for i in range(n):
        out[i][i] = 1.0
    return out


def diag(v):
    # type: (list) -> list
    out = zeros(len(v), len(v))
    for i, x in enumerate(v):
        out[i][i] = float(x)
    return out


def copy(A):
    # type: (list) -> list
    return [list(r) for r in A]


def transpose(A):
    # type: (list) -> list
    return [list(c) for c in zip(*A)]


def add(A, B):
    # type: (list, list) -> list
    _count(len(A) * len(A[0]) if A else 0)
    return [[a + b for a, b in zip(ra, rb)] for ra, rb in zip(A, B)]


def sub(A, B):
    # type: (list, list) -> list
    _count(len(A) * len(A[0]) if A else 0)
    return [[a - b for a, b in zip(ra, rb)] for ra, rb in zip(A, B)]


def scale(A, s):
    # type: (list, float) -> list
    _count(len(A) * len(A[0]) if A else 0)
    return [[a * s for a in r] for r in A]


def matmul(A, B):
    # type: (list, list) -> list
    """``A @ B``."""
    if not A or not B:
        return [[] for _ in A]
    BT = list(zip(*B))
    _count(2 * len(A) * len(B) * len(BT))
    return [[sum(map(_mul, r, c)) for c in BT] for r in A]


def matmul_tn(A, B):
    # type: (list, list) -> list
    """``A' @ B`` without forming ``A'``."""
    return matmul(transpose(A), B)


def sym(A):
    # type: (list) -> list
    n = len(A)
    _count(n * n)
    return [[0.5 * (A[i][j] + A[j][i]) for j in range(n)] for i in range(n)]


def hstack(A, B):
    # type: (list, list) -> list
    return [ra + rb for ra, rb in zip(A, B)]


def vstack(A, B):
    # type: (list, list) -> list
    return [list(r) for r in A] + [list(r) for r in B]


def block(r0, r1, c0, c1, A):
    # type: (int, int, int, int, list) -> list
    """``A[r0:r1, c0:c1]``."""
    return [row[c0:c1] for row in A[r0:r1]]


def put(A, r0, c0, B):
    # type: (list, int, int, list) -> None
    """``A[r0:, c0:] = B`` in place."""
    for i, row in enumerate(B):
        A[r0 + i][c0:c0 + len(row)] = row


def norm_fro(A):
    # type: (list) -> float
    _count(2 * len(A) * (len(A[0]) if A else 0))
    return math.sqrt(sum(x * x for r in A for x in r))


def max_abs(A):
    # type: (list) -> float
    return max([abs(x) for r in A for x in r] or [0.0])


def is_finite(A):
    # type: (list) -> bool
    return math.isfinite(sum(x for r in A for x in r))


def lu(A):
    # type: (list) -> tuple
    """LU factorisation with partial pivoting: ``(LU, perm)``; RiccatiError if singular."""
    n = len(A)
    M = copy(A)
    perm = list(range(n))
    for k in range(n):
        p = k
        big = abs(M[k][k])
        for i in range(k + 1, n):
            v = abs(M[i][k])
            if v > big:
                big, p = v, i
        if big == 0.0 or not math.isfinite(big):
            raise RiccatiError("singular matrix in LU")
        if p != k:
            M[k], M[p] = M[p], M[k]
            perm[k], perm[p] = perm[p], perm[k]
        rk = M[k]
        piv = rk[k]
        tail = rk[k + 1:]
        for i in range(k + 1, n):
            ri = M[i]
            f = ri[k] / piv
            ri[k] = f
            if f != 0.0:
                ri[k + 1:] = [a - f * b for a, b in zip(ri[k + 1:], tail)]
        m = n - k - 1
        _count(m + 2 * m * m)
    return M, perm


def lu_solve(LU, perm, B):
    # type: (list, list, list) -> list
    """Solve ``A X = B`` from :func:`lu` (``B`` a matrix of one or more columns)."""
    n = len(LU)
    X = [list(B[p]) for p in perm]
    ncol = len(B[0]) if B else 0
    for i in range(n):  # forward, unit lower
        ri = LU[i]
        xi = X[i]
        for k in range(i):
            f = ri[k]
            if f != 0.0:
                xk = X[k]
                xi = [a - f * b for a, b in zip(xi, xk)]
        X[i] = xi
    for i in range(n - 1, -1, -1):  # backward
        ri = LU[i]
        xi = X[i]
        for k in range(i + 1, n):
            f = ri[k]
            if f != 0.0:
                xk = X[k]
                xi = [a - f * b for a, b in zip(xi, xk)]
        d = ri[i]
        X[i] = [a / d for a in xi]
    _count(2 * n * n * ncol)
    return X


def solve(A, B):
    # type: (list, list) -> list
    """``A^-1 B``."""
    LU, perm = lu(A)
    return lu_solve(LU, perm, B)


def inv(A):
    # type: (list) -> list
    return solve(A, eye(len(A)))


def cholesky(A):
    # type: (list) -> list
    """Lower ``L`` with ``L L' = A``; RiccatiError unless ``A`` is positive definite."""
    n = len(A)
    L = zeros(n, n)
    for j in range(n):
        Lj = L[j]
        s = A[j][j] - sum(x * x for x in Lj[:j])
        if not s > 0.0:
            raise RiccatiError("matrix is not positive definite")
        d = math.sqrt(s)
        Lj[j] = d
        for i in range(j + 1, n):
            Li = L[i]
            Li[j] = (A[i][j] - sum(map(_mul, Li[:j], Lj[:j]))) / d
    _count(n * n * n // 3 + 2 * n * n)
    return L


def positive_definite(A):
    # type: (list) -> bool
    try:
        cholesky(A)
    except RiccatiError:
        return False
    return True


def positive_semidefinite(A, rel_tol=PSD_REL_TOL):
    # type: (list, float) -> bool
    """``A + tol * max|A_ii| * I`` positive definite (``A`` symmetric)."""
    n = len(A)
    shift = rel_tol * max([abs(A[i][i]) for i in range(n)] + [1e-300])
    return positive_definite([[A[i][j] + (shift if i == j else 0.0) for j in range(n)]
                              for i in range(n)])


def expm(A):
    # type: (list) -> list
    """Matrix exponential: scaling and squaring with the diagonal (6, 6) Pade approximant,
    the scaled matrix's 1-norm at most 0.5 (truncation error below 1e-16)."""
    n = len(A)
    norm1 = max([sum(abs(A[i][j]) for i in range(n)) for j in range(n)] or [0.0])
    s = 0
    if norm1 > 0.5:
        s = int(math.ceil(math.log(norm1 / 0.5) / math.log(2.0)))
    As = scale(A, 2.0 ** -s) if s > 0 else copy(A)
    c = [1.0, 0.5, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665280.0]
    A2 = matmul(As, As)
    A4 = matmul(A2, A2)
    A6 = matmul(A4, A2)
    I = eye(n)
    # U = A (c1 I + c3 A2 + c5 A4), V = c0 I + c2 A2 + c4 A4 + c6 A6
    inner = [[c[1] * I[i][j] + c[3] * A2[i][j] + c[5] * A4[i][j] for j in range(n)]
             for i in range(n)]
    U = matmul(As, inner)
    V = [[c[0] * I[i][j] + c[2] * A2[i][j] + c[4] * A4[i][j] + c[6] * A6[i][j]
          for j in range(n)] for i in range(n)]
    _count(12 * n * n)
    E = solve(sub(V, U), add(V, U))
    for _ in range(s):
        E = matmul(E, E)
    return E


def zoh(A, B, dt_s):
    # type: (list, list, float) -> tuple
    """Zero-order-hold ``(Ad, Bd)`` from ``expm([[A, B], [0, 0]] dt)``."""
    n, m = len(A), len(B[0])
    M = zeros(n + m, n + m)
    put(M, 0, 0, scale(A, dt_s))
    put(M, 0, n, scale(B, dt_s))
    E = expm(M)
    return block(0, n, 0, n, E), block(0, n, n, n + m, E)


def foh(A, B, C, D, dt_s):
    # type: (list, list, list, list, float) -> tuple
    """First-order-hold ``(Ad, Bd, Cd, Dd)`` (the triangle hold, as scipy's ``foh``)."""
    n, m = len(A), len(B[0])
    M = zeros(n + 2 * m, n + 2 * m)
    put(M, 0, 0, scale(A, dt_s))
    put(M, 0, n, scale(B, dt_s))
    put(M, n, n + m, eye(m))
    E = expm(M)
    E11 = block(0, n, 0, n, E)
    E12 = block(0, n, n, n + m, E)
    E13 = block(0, n, n + m, n + 2 * m, E)
    return E11, add(sub(E12, E13), matmul(E11, E13)), copy(C), add(D, matmul(C, E13))


def van_loan_cost(A, B, H, dt_s):
    # type: (list, list, list, float) -> tuple
    """``(Q, R, N)`` of the cost ``[x; u]' H [x; u]`` integrated over one ZOH period
    (as :func:`design.sampled.sampled_cost`, ``H = [Cz Dz]' [Cz Dz]``)."""
    n, m = len(A), len(B[0])
    k = n + m
    M = zeros(2 * k, 2 * k)
    for i in range(n):
        for j in range(n):
            M[i][j] = -A[j][i] * dt_s
        for j in range(m):
            M[n + j][i] = -B[i][j] * dt_s
    put(M, 0, k, scale(H, dt_s))
    put(M, k, k, scale(hstack(A, B), dt_s))
    E = expm(M)
    W = sym(matmul_tn(block(k, 2 * k, k, 2 * k, E), block(0, k, k, 2 * k, E)))
    return block(0, n, 0, n, W), block(n, k, n, k, W), block(0, n, n, k, W)


def _van_loan(F, H, tau_s):
    # type: (list, list, float) -> tuple
    """``(e^{F tau}, int_0^tau e^{F's} H e^{Fs} ds)`` (:func:`design.sampled.van_loan`)."""
    k = len(F)
    M = zeros(2 * k, 2 * k)
    for i in range(k):
        for j in range(k):
            M[i][j] = -F[j][i] * tau_s
    put(M, 0, k, scale(H, tau_s))
    put(M, k, k, scale(F, tau_s))
    E = expm(M)
    Ef = block(k, 2 * k, k, 2 * k, E)
    return Ef, sym(matmul_tn(Ef, block(0, k, k, 2 * k, E)))


def delayed_sampling(A, B, H, dt_s, delay_s, r_force):
    # type: (list, list, list, float, float, float) -> tuple
    """One period whose command acts from ``delay_s`` on, the previous one before
    (:func:`design.sampled.delayed_sampling`): ``(Ad, B0, B1, Q, N, R)`` with ``x+ = Ad x
    + B1 u_prev + B0 u`` and the cost ``[x; u]' H [x; u] + r_force |u|^2`` integrated
    piecewise, as ``xi' Q xi + 2 xi' N u + u' R u`` over ``xi = [x; u_prev]``."""
    n, m = len(A), len(B[0])
    k = n + 2 * m

    def piece(col):
        # type: (int) -> tuple
        F = zeros(k, k)
        put(F, 0, 0, A)
        put(F, 0, col, B)
        idx = list(range(n)) + list(range(col, col + m))
        Hk = zeros(k, k)
        for a, i in enumerate(idx):
            for b, j in enumerate(idx):
                Hk[i][j] = H[a][b]
        for j in range(col, col + m):
            Hk[j][j] += r_force
        return F, Hk

    F1, H1 = piece(n)
    F2, H2 = piece(n + m)
    E1, W1 = _van_loan(F1, H1, delay_s)
    E2, W2 = _van_loan(F2, H2, dt_s - delay_s)
    E = matmul(E2, E1)
    W = sym(add(W1, matmul_tn(E1, matmul(W2, E1))))
    j = n + m
    return (block(0, n, 0, n, E), block(0, n, j, k, E), block(0, n, n, j, E),
            block(0, j, 0, j, W), block(0, j, j, k, W), block(j, k, j, k, W))


def van_loan_noise(A, GWG, dt_s):
    # type: (list, list, float) -> list
    """Covariance over one period of the response to white noise ``G W G'``
    (:func:`design.sampled.sampled_noise`)."""
    n = len(A)
    M = zeros(2 * n, 2 * n)
    put(M, 0, 0, scale(A, -dt_s))
    put(M, 0, n, scale(GWG, dt_s))
    put(M, n, n, scale(transpose(A), dt_s))
    E = expm(M)
    return sym(matmul_tn(block(n, 2 * n, n, 2 * n, E), block(0, n, n, 2 * n, E)))


# -- the Riccati equation ----------------------------------------------------------------

class DareSolution:
    """``X``, ``K`` (``u = -K x``), relative ``residual``, ``iterations``."""

    def __init__(self, X, K, residual, iterations):
        # type: (list, list, float, int) -> None
        self.X = X
        self.K = K
        self.residual = residual
        self.iterations = iterations


def _pow2(v):
    # type: (float) -> float
    e = int(round(math.log(v) / math.log(2.0)))
    e = max(-SCALE_EXP_LIMIT, min(SCALE_EXP_LIMIT, e))
    return 2.0 ** e


def scaling(A, B, Q, R, S):
    # type: (list, list, list, list, list) -> tuple
    """Power-of-two scale factors ``(d, e, c)`` (:func:`design.riccati.scaling`)."""
    n, m = len(A), len(B[0])
    Ri = inv(R)
    BRi = matmul(B, Ri)
    SRi = matmul(S, Ri)
    d = []
    for i in range(n):
        g = abs(sum(map(_mul, BRi[i], B[i])))
        h = abs(Q[i][i] - sum(map(_mul, SRi[i], S[i])))
        d.append(_pow2((g / h) ** 0.25) if (g > 1e-300 and h > 1e-300) else 1.0)
    e = []
    for j in range(m):
        r = abs(R[j][j])
        e.append(_pow2(r ** -0.5) if r > 1e-300 else 1.0)
    size = max_abs([[Q[i][j] * d[i] * d[j] for j in range(n)] for i in range(n)]) + max_abs(
        [[R[i][j] * e[i] * e[j] for j in range(m)] for i in range(m)])
    c = _pow2(1.0 / size) if size > 0.0 else 1.0
    _count(4 * n * m + 4 * (n * n + m * m))
    return d, e, c


def dare_residual(A, B, Q, R, S, X):
    # type: (list, list, list, list, list, list) -> float
    """``||X - (A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q)||_F / ||X||_F``."""
    XA = matmul(X, A)
    XB = matmul(X, B)
    L = add(matmul_tn(B, XA), transpose(S))
    T = matmul_tn(L, solve(add(R, matmul_tn(B, XB)), L))
    rhs = add(sub(matmul_tn(A, XA), T), Q)
    nx = norm_fro(X)
    r = norm_fro(sub(X, rhs))
    return r / nx if nx > 0.0 else r


def sda(A, G, H, tol=1e-15, max_iter=MAX_ITER):
    # type: (list, list, list, float, int) -> tuple
    """The doubling iteration (:func:`design.riccati.sda`): ``(H_inf, iterations)``;
    RiccatiError on breakdown, divergence, no convergence, or when ``A_k`` does not decay
    (no stabilizing solution)."""
    n = len(A)
    Ak, Gk, Hk = copy(A), sym(G), sym(H)
    a0 = max(norm_fro(A), 1.0)
    last = float("inf")
    settle = 0
    for it in range(1, max_iter + 1):
        W = matmul(Gk, Hk)
        for i in range(n):
            W[i][i] += 1.0
        V = solve(W, hstack(Ak, Gk))
        V1 = [r[:n] for r in V]
        V2 = [r[n:] for r in V]
        Hn = sym(add(Hk, matmul_tn(Ak, matmul(Hk, V1))))
        Gk = sym(add(Gk, matmul(matmul(Ak, V2), transpose(Ak))))
        Ak = matmul(Ak, V1)
        if not is_finite(Hn):
            raise RiccatiError("doubling diverged (non-finite iterate)")
        nh = norm_fro(Hn)
        change = norm_fro(sub(Hn, Hk)) / nh if nh > 0.0 else 0.0
        Hk = Hn
        if change <= tol or (change < 1e-10 and change >= last):
            if norm_fro(Ak) <= STABLE_DECAY * a0:
                return Hk, it
            settle += 1  # H_k settled first: A_k squares on while it decays
            if settle > SETTLE_ITER:
                raise RiccatiError("no stabilizing solution (the doubling's A_k does not "
                                   "decay)")
        last = change
    raise RiccatiError("doubling did not converge in %d iterations" % max_iter)


def solve_dare(A, B, Q, R, S=None, scale_problem=True):
    # type: (list, list, list, list, Optional[list], bool) -> DareSolution
    """Stabilizing solution of the control-form DARE by scaled SDA."""
    n, m = len(A), len(B[0])
    if S is None:
        S = zeros(n, m)
    Q, R = sym(Q), sym(R)
    if scale_problem:
        d, e, c = scaling(A, B, Q, R, S)
    else:
        d, e, c = [1.0] * n, [1.0] * m, 1.0
    At = [[A[i][j] / d[i] * d[j] for j in range(n)] for i in range(n)]
    Bt = [[B[i][j] / d[i] * e[j] for j in range(m)] for i in range(n)]
    Qt = [[Q[i][j] * c * d[i] * d[j] for j in range(n)] for i in range(n)]
    Rt = [[R[i][j] * c * e[i] * e[j] for j in range(m)] for i in range(m)]
    St = [[S[i][j] * c * d[i] * e[j] for j in range(m)] for i in range(n)]
    _count(3 * (2 * n * n + m * m + 2 * n * m))
    Ri = inv(Rt)
    BRi = matmul(Bt, Ri)
    As = sub(At, matmul(BRi, transpose(St)))
    G = matmul(BRi, transpose(Bt))
    H = sub(Qt, matmul(matmul(St, Ri), transpose(St)))
    Xt, iters = sda(As, G, H)
    Lt = add(matmul_tn(Bt, matmul(Xt, At)), transpose(St))
    Kt = solve(add(Rt, matmul_tn(Bt, matmul(Xt, Bt))), Lt)
    X = sym([[Xt[i][j] / (c * d[i] * d[j]) for j in range(n)] for i in range(n)])
    K = [[Kt[i][j] * e[i] / d[j] for j in range(n)] for i in range(m)]
    _count(2 * n * n + 2 * m * n)
    res = dare_residual(A, B, Q, R, S, X)
    if res > REFINE_ABOVE:  # ill-conditioned: one Newton step in defect form
        X, K, res = _refined(A, B, Q, R, S, X, K, res)
    return DareSolution(X, K, res, iters)


def stein_doubling(A, Q, max_iter=60):
    # type: (list, list, int) -> Optional[list]
    """``X = A'XA + Q`` by doubling (Smith); None unless it converges (``A`` stable)."""
    X = sym(Q)
    Ak = copy(A)
    for _ in range(max_iter):
        dX = matmul_tn(Ak, matmul(X, Ak))
        X = sym(add(X, dX))
        Ak = matmul(Ak, Ak)
        if not (is_finite(X) and is_finite(Ak)):
            return None
        nx = norm_fro(X)
        if not math.isfinite(nx):
            return None
        if norm_fro(dX) <= 1e-17 * nx:
            return X
    return None


def _refined(A, B, Q, R, S, X, K, res):
    # type: (list, list, list, list, list, list, list, float) -> tuple
    """One Newton step (:func:`design.riccati._refined`), kept if it lowers the residual."""
    XA = matmul(X, A)
    L = add(matmul_tn(B, XA), transpose(S))
    T = matmul_tn(L, solve(add(R, matmul_tn(B, matmul(X, B))), L))
    defect = sub(add(sub(matmul_tn(A, XA), T), Q), X)
    D = stein_doubling(sub(A, matmul(B, K)), defect)
    if D is None:
        return X, K, res
    X2 = sym(add(X, D))
    res2 = dare_residual(A, B, Q, R, S, X2)
    if not res2 < res:
        return X, K, res
    K2 = solve(add(R, matmul_tn(B, matmul(X2, B))), add(matmul_tn(B, matmul(X2, A)),
                                                        transpose(S)))
    return X2, K2, res2


def check_residual(residual, what):
    # type: (float, str) -> float
    """``residual`` if it is within RESIDUAL_LIMIT, else RiccatiError."""
    if not residual <= RESIDUAL_LIMIT:
        raise RiccatiError("%s: relative residual %.2e above %g"
                           % (what, residual, RESIDUAL_LIMIT))
    return residual


def checked(sol, what):
    # type: (DareSolution, str) -> DareSolution
    """``sol`` if its residual is within RESIDUAL_LIMIT, else RiccatiError."""
    check_residual(sol.residual, what)
    return sol


# -- syntheses ---------------------------------------------------------------------------

def lqg_controller(Ad, Bd, Bprev, Q, R, N, Qn, Cy, Dy, Rn, filter_decay=1.0):
    # type: (list, list, list, list, list, list, list, list, list, list, float) -> tuple
    """LQ regulator + current-estimate Kalman filter merged into one block, on the plant
    augmented with the previous command (:func:`design.sampled.lqg_controller`; ``Q``,
    ``N`` over ``[x; u_prev]``, ``Bprev`` its share of the period, ``filter_decay`` the
    filter's prescribed degree of stability). Returns ``(Ac, Bc, Cc, Dc, (lqr residual,
    kalman residual))``; input ``v = y``."""
    n, m = len(Bd), len(Bd[0])
    k = n + m
    A = zeros(k, k)
    put(A, 0, 0, Ad)
    put(A, 0, n, Bprev)
    B = vstack(Bd, eye(m))
    lq = checked(solve_dare(A, B, Q, R, N), "LQ regulator")
    C = hstack(Cy, Dy)
    Qna = zeros(k, k)
    put(Qna, 0, 0, Qn)
    for i in range(n, k):
        Qna[i][i] = 1e-12  # the held command is known exactly
    Aw = A if filter_decay == 1.0 else scale(A, 1.0 / filter_decay)
    kf = checked(solve_dare(transpose(Aw), transpose(C), Qna, Rn), "Kalman filter")
    P = kf.X
    PC = matmul(P, transpose(C))
    Mk = transpose(solve(add(matmul(C, PC), Rn), transpose(PC)))  # P C'(C P C' + Rn)^-1
    IMC = sub(eye(k), matmul(Mk, C))
    ABK = sub(A, matmul(B, lq.K))
    Ac = matmul(ABK, IMC)
    Bc = matmul(ABK, Mk)
    Cc = scale(matmul(lq.K, IMC), -1.0)
    Dc = scale(matmul(lq.K, Mk), -1.0)
    return Ac, Bc, Cc, Dc, (lq.residual, kf.residual)


def hinf_controller(plant, gamma):
    # type: (tuple, float) -> tuple
    """Central discrete H-infinity controller at ``gamma`` for ``plant = (A, B1, B2, Q, N,
    R, C2, D21)`` in cost form (:class:`design.riccati.HinfPlant`,
    :func:`design.riccati.hinf_controller`). Returns ``(Ak, Bk, Ck, Dk, (X residual,
    P residual))``; RiccatiError when ``gamma`` is not achievable."""
    A, B1, B2, Q, N, R, C2, D21 = plant
    n, nw = len(B1), len(B1[0])
    nu = len(B2[0])
    ny = len(C2)
    g2 = gamma * gamma
    Bb = hstack(B1, B2)
    Rb = zeros(nw + nu, nw + nu)
    for i in range(nw):
        Rb[i][i] = -g2
    put(Rb, nw, nw, R)
    Sb = hstack(zeros(n, nw), N)
    xs = solve_dare(A, Bb, Q, Rb, Sb)
    X = xs.X
    if not positive_semidefinite(X):
        raise RiccatiError("gamma %.6g: X is not positive semidefinite" % gamma)
    XB2 = matmul(X, B2)
    V = sym(add(R, matmul_tn(B2, XB2)))
    if not positive_definite(V):
        raise RiccatiError("gamma %.6g: R + B2'XB2 is not positive definite" % gamma)
    Vi = inv(V)
    XB12 = matmul_tn(B1, XB2)  # B1' X B2
    negD = sym(sub(matmul(matmul(XB12, Vi), transpose(XB12)), matmul_tn(B1, matmul(X, B1))))
    for i in range(nw):
        negD[i][i] += g2
    if not positive_definite(negD):
        raise RiccatiError("gamma %.6g: the disturbance block is not negative definite"
                           % gamma)
    Fw = scale(xs.K[:nw], -1.0)
    Fu = scale(xs.K[nw:], -1.0)
    E = scale(matmul(Vi, transpose(XB12)), -1.0)
    Omega = inv(negD)
    F = add(A, matmul(B1, Fw))
    Ct = add(C2, matmul(D21, Fw))
    Hh = vstack(Ct, Fu)
    Jh = vstack(D21, E)
    JO = matmul(Jh, Omega)
    Rp = sym(matmul(JO, transpose(Jh)))
    for i in range(nu):
        for j in range(nu):
            Rp[ny + i][ny + j] -= Vi[i][j]
    B1O = matmul(B1, Omega)
    ps = solve_dare(transpose(F), transpose(Hh), sym(matmul(B1O, transpose(B1))), Rp,
                    matmul(B1O, transpose(Jh)))
    P = ps.X
    if not positive_semidefinite(P):
        raise RiccatiError("gamma %.6g: P is not positive semidefinite" % gamma)
    Re = add(Rp, matmul(matmul(Hh, P), transpose(Hh)))
    Ryy = sym(block(0, ny, 0, ny, Re))
    if not positive_definite(Ryy):
        raise RiccatiError("gamma %.6g: the measurement block is not positive definite"
                           % gamma)
    Ryy_i = inv(Ryy)
    Rqy = block(ny, ny + nu, 0, ny, Re)
    schur = sym(sub(matmul(matmul(Rqy, Ryy_i), transpose(Rqy)),
                    block(ny, ny + nu, ny, ny + nu, Re)))
    if not positive_definite(schur):
        raise RiccatiError("gamma %.6g: the estimation block is not negative definite"
                           % gamma)
    K1 = matmul(add(matmul(matmul(F, P), transpose(Ct)), matmul(B1O, transpose(D21))), Ryy_i)
    K2 = matmul(Rqy, Ryy_i)
    Ck = sub(Fu, matmul(K2, Ct))
    Ak = sub(add(F, matmul(B2, Ck)), matmul(K1, Ct))
    Bk = add(K1, matmul(B2, K2))
    return Ak, Bk, Ck, K2, (xs.residual, ps.residual)


def gamma_grid(j, per_decade):
    # type: (int, int) -> float
    return 10.0 ** (j / per_decade)


def hinf_feasible(plant, j, per_decade):
    # type: (tuple, int, int) -> bool
    """Whether the level ``gamma_grid(j)`` is achievable for ``plant`` = ``(A, B1, B2, Q,
    N, R, C2, D21)``."""
    try:
        hinf_controller(plant, gamma_grid(j, per_decade))
    except RiccatiError:
        return False
    return True


def grid_level_search(ok, j_start=0, per_decade=2000, error=None):
    # type: (Any, int, int, Any) -> int
    """The smallest grid level ``j`` with ``ok(j)`` (``ok`` monotone: false below the
    optimum, true above). From ``j_start`` it walks away in doubling steps until the
    answer is bracketed, then bisects; the design (:mod:`design.riccati`) and the
    portable rounds search with this one function. An unbounded search raises
    ``error`` (default :class:`RiccatiError`)."""
    error = error or RiccatiError
    if ok(j_start):
        hi, step = j_start, 1
        while ok(hi - step):
            hi -= step
            step *= 2
            if hi < -30 * per_decade:
                raise error("the H-infinity level is not bounded below")
        lo = hi - step
    else:
        lo, step = j_start, 1
        while not ok(lo + step):
            lo += step
            step *= 2
            if lo > 30 * per_decade:
                raise error("no H-infinity controller exists for this plant")
        hi = lo + step
    while hi - lo > 1:  # ok(hi), not ok(lo)
        mid = (hi + lo) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def hinf_optimal_gamma(plant, per_decade=2000, j_start=0):
    # type: (tuple, int, int) -> tuple
    """Smallest achievable grid level (:func:`design.riccati.hinf_optimal_gamma`):
    ``(j, tests)`` (:func:`grid_level_search`)."""
    tests = [0]

    def ok(j):
        tests[0] += 1
        return hinf_feasible(plant, j, per_decade)

    return grid_level_search(ok, j_start, per_decade), tests[0]
