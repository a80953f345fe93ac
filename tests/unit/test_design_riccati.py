"""The design's Riccati solver: verified residuals on the design's own equations, agreement
with scipy and python-control (SLICOT) to 1e-8, random stabilizable equations, and the
H-infinity synthesis against SLICOT's discrete routine (SB10DD)."""

from __future__ import annotations

import contextlib

import control
import numpy as np
import pytest
import scipy.linalg as sl
from hypothesis import HealthCheck, given, settings
from riccati_cases import (
    design_equations,
    newton_refined,
    quarter,
    random_equations,
    weakly_controllable,
)

from design import riccati as ric
from design.quarter_car import LocalWeights, hinf_plant

EQS = design_equations()


@pytest.mark.parametrize("name", sorted(EQS))
def test_design_equations_have_a_verified_residual(name: str) -> None:
    A, B, Q, R, S = EQS[name]
    sol = ric.solve_dare(A, B, Q, R, S)
    assert sol.residual <= ric.RESIDUAL_LIMIT
    assert sol.residual == pytest.approx(ric.dare_residual(A, B, Q, R, S, sol.X))
    assert sol.closed_loop_radius < 1.0
    assert sol.iterations <= 20


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("name", sorted(EQS))
def test_design_equations_agree_with_scipy_and_slicot(name: str) -> None:
    """Where the reference solver is accurate it agrees to 1e-8; where it is not (the
    control equations, residual 1e-3 to 5e-2), a few Newton steps from its answer do."""
    A, B, Q, R, S = EQS[name]
    X = ric.solve_dare(A, B, Q, R, S).X
    refs = {"scipy": sl.solve_discrete_are(A, B, Q, R, s=S)}
    with contextlib.suppress(Exception):  # SLICOT gives up on the centralized control one
        refs["slicot"] = np.asarray(control.dare(A, B, Q, R, S, method="slycot")[0])
    checked = 0
    for ref in refs.values():
        if ric.dare_residual(A, B, Q, R, S, ref) > 1e-12:
            ref = newton_refined(A, B, Q, R, S, ref)  # scipy's Stein solver: ~1e-11
        if ric.dare_residual(A, B, Q, R, S, ref) <= 1e-10:
            assert np.linalg.norm(ref - X) <= 1e-8 * np.linalg.norm(X)
            checked += 1
    assert checked >= 1


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
def test_scipy_alone_leaves_large_residuals_on_the_control_equations() -> None:
    """Why the design has its own solver (the issue's measurement)."""
    worst = max(ric.dare_residual(*EQS[k], sl.solve_discrete_are(*EQS[k][:4], s=EQS[k][4]))
                for k in ("local lqr", "centralized lqr"))
    assert worst > 1e-6


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_equations(well_conditioned=False))
def test_random_stabilizable_equations_have_a_verified_residual(eq: tuple[np.ndarray, ...]
                                                                ) -> None:
    sol = ric.solve_dare(*eq)
    assert sol.residual <= ric.RESIDUAL_LIMIT
    assert sol.closed_loop_radius < 1.0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.filter_too_much])
@given(random_equations())
def test_random_stabilizable_equations_match_scipy(eq: tuple[np.ndarray, ...]) -> None:
    A, B, Q, R, S = eq
    sol = ric.solve_dare(A, B, Q, R, S)
    assert sol.residual <= ric.RESIDUAL_LIMIT
    ref = newton_refined(A, B, Q, R, S, sl.solve_discrete_are(A, B, Q, R, s=S), 2)
    assert np.linalg.norm(ref - sol.X) <= 1e-8 * np.linalg.norm(sol.X)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.filter_too_much])
@given(random_equations(indefinite=True))
def test_random_indefinite_equations_match_scipy(eq: tuple[np.ndarray, ...]) -> None:
    A, B, Q, R, S = eq
    try:
        ref = sl.solve_discrete_are(A, B, Q, R, s=S)
    except (np.linalg.LinAlgError, ValueError):
        return  # no stabilizing solution for this draw (scipy agrees there is none)
    if ric.dare_residual(A, B, Q, R, S, ref) > 1e-9:
        return  # the reference itself is not a solution
    sol = ric.solve_dare(A, B, Q, R, S)
    assert sol.residual <= ric.RESIDUAL_LIMIT
    assert np.linalg.norm(ref - sol.X) <= 1e-8 * np.linalg.norm(sol.X)


def test_a_badly_conditioned_equation_gets_a_newton_step(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    eq = weakly_controllable()
    refined = ric.solve_dare(*eq)
    assert refined.residual <= 1e-11
    monkeypatch.setattr(ric, "REFINE_ABOVE", 1.0)  # the doubling alone
    assert ric.solve_dare(*eq).residual > ric.RESIDUAL_LIMIT


def test_no_stabilizing_solution_is_refused() -> None:
    A = np.diag([1.2, 0.5])  # the unstable mode is not controllable
    B = np.array([[0.0], [1.0]])
    with pytest.raises(ric.RiccatiError):
        ric.solve_dare(A, B, np.eye(2), np.eye(1))


def test_stein_equation_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    Q = rng.normal(size=(6, 6))
    Q = Q @ Q.T
    X, res = ric.solve_stein(A, Q)
    assert res <= ric.RESIDUAL_LIMIT
    ref = sl.solve_discrete_lyapunov(A.T, Q)
    assert np.linalg.norm(X - ref) <= 1e-8 * np.linalg.norm(ref)
    with pytest.raises(ric.RiccatiError):
        ric.solve_stein(1.01 * np.eye(2), np.eye(2))


def test_scaling_is_by_powers_of_two() -> None:
    d, e, c = ric.scaling(*EQS["centralized lqr"])
    for v in [*d, *e, c]:
        assert np.log2(v) == round(np.log2(v))


# -- H-infinity ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def front() -> tuple[ric.HinfPlant, int]:
    plant = hinf_plant(quarter(0), LocalWeights(), 0.02)
    j, _ = ric.hinf_optimal_gamma(plant)
    return plant, j


def _factor(plant: ric.HinfPlant) -> tuple[np.ndarray, np.ndarray]:
    """``[Cz Dz]`` with ``[Cz Dz]'[Cz Dz]`` the plant's cost (for SLICOT, which wants z)."""
    H = np.block([[plant.Q, plant.N], [plant.N.T, plant.R]])
    ev, V = np.linalg.eigh(0.5 * (H + H.T))
    keep = ev > 1e-14 * ev.max()
    Z = (V[:, keep] * np.sqrt(ev[keep])).T
    n = plant.A.shape[0]
    return Z[:, :n], Z[:, n:]


def _closed_loop(plant: ric.HinfPlant, K: tuple[np.ndarray, ...]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    Cz, Dz = _factor(plant)
    Ak, Bk, Ck, Dk = K
    A = np.block([[plant.A + plant.B2 @ Dk @ plant.C2, plant.B2 @ Ck],
                  [Bk @ plant.C2, Ak]])
    B = np.vstack([plant.B1 + plant.B2 @ Dk @ plant.D21, Bk @ plant.D21])
    C = np.hstack([Cz + Dz @ Dk @ plant.C2, Dz @ Ck])
    D = Dz @ Dk @ plant.D21
    return A, B, C, D


def _hinf_norm_on_grid(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> float:
    I = np.eye(A.shape[0])
    w = np.concatenate([np.linspace(0.0, np.pi, 1500), np.logspace(-5, np.log10(np.pi), 1500)])
    return max(np.linalg.svd(C @ np.linalg.solve(np.exp(1j * x) * I - A, B) + D,
                             compute_uv=False)[0] for x in w)


def test_hinf_closed_loop_is_stable_and_below_gamma(front: tuple[ric.HinfPlant, int]) -> None:
    plant, j = front
    gamma = 1.5 * ric.gamma_grid(j, 2000)
    K = ric.hinf_controller(plant, gamma)
    assert max(K.X.residual, K.P.residual) <= ric.RESIDUAL_LIMIT
    A, B, C, D = _closed_loop(plant, (K.A, K.B, K.C, K.D))
    assert max(abs(np.linalg.eigvals(A))) < 1.0
    norm = _hinf_norm_on_grid(A, B, C, D)
    assert ric.gamma_grid(j - 2, 2000) < norm < gamma


def test_hinf_central_controller_equals_slicot_sb10dd(front: tuple[ric.HinfPlant, int]) -> None:
    from slycot import sb10dd

    plant, j = front
    gamma = 1.5 * ric.gamma_grid(j, 2000)
    K = ric.hinf_controller(plant, gamma)
    Cz, Dz = _factor(plant)
    n, nw = plant.B1.shape
    ny = plant.C2.shape[0]
    Bf = np.hstack([plant.B1, plant.B2])
    Cf = np.vstack([Cz, plant.C2])
    Df = np.block([[np.zeros((Cz.shape[0], nw)), Dz], [plant.D21, np.zeros((ny, 1))]])
    out = sb10dd(n, Bf.shape[1], Cf.shape[0], 1, ny, gamma, plant.A, Bf, Cf, Df)
    Ak, Bk, Ck, Dk = out[1:5]
    for x in (1e-3, 0.1, 1.0, 2.0, 3.0):
        z = np.exp(1j * x)
        mine = K.C @ np.linalg.solve(z * np.eye(n) - K.A, K.B) + K.D
        theirs = Ck @ np.linalg.solve(z * np.eye(Ak.shape[0]) - Ak, Bk) + Dk
        assert np.abs(mine - theirs).max() <= 1e-6 * np.abs(theirs).max()


def test_hinf_optimal_level_is_where_slicot_stops(front: tuple[ric.HinfPlant, int]) -> None:
    """The grid optimum is achievable and two grid steps (0.23 %) below it is not, by our
    existence test and by SLICOT's."""
    from slycot import sb10dd

    plant, j = front
    Cz, Dz = _factor(plant)
    n, nw = plant.B1.shape
    ny = plant.C2.shape[0]
    Bf = np.hstack([plant.B1, plant.B2])
    Cf = np.vstack([Cz, plant.C2])
    Df = np.block([[np.zeros((Cz.shape[0], nw)), Dz], [plant.D21, np.zeros((ny, 1))]])

    def slicot_ok(g: float) -> bool:
        try:
            sb10dd(n, Bf.shape[1], Cf.shape[0], 1, ny, g, plant.A, Bf, Cf, Df)
        except Exception:  # slycot raises when no admissible controller exists
            return False
        return True

    with pytest.raises(ric.RiccatiError):
        ric.hinf_controller(plant, ric.gamma_grid(j - 1, 2000))
    assert slicot_ok(ric.gamma_grid(j + 1, 2000))
    assert not slicot_ok(ric.gamma_grid(j - 2, 2000))


def test_hinf_search_finds_the_same_level_from_any_start(front: tuple[ric.HinfPlant, int]
                                                         ) -> None:
    plant, j = front
    for start in (j, j + 1, j - 5, j + 300, -4000):
        assert ric.hinf_optimal_gamma(plant, 2000, start)[0] == j
