"""The portable solver (firmware_py.riccati): the design's equations and random
stabilizable ones against scipy and python-control to 1e-8, its building blocks against
scipy, its flop counts, and the MicroPython subset it is written in."""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest
import scipy.linalg as sl
from hypothesis import HealthCheck, given, settings
from riccati_cases import (
    design_equations,
    newton_refined,
    random_equations,
    weakly_controllable,
)
from scipy.signal import cont2discrete

from design import riccati as ric
from design.quarter_car import LocalWeights, QuarterCar, hinf_plant
from design.sampled import sampled_cost, sampled_noise
from firmware_py import riccati as pr
from plant_sim.params import PAPER

EQS = design_equations()


def lists(M: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.atleast_2d(M)]


def arr(M: list[list[float]]) -> np.ndarray:
    return np.array(M, dtype=float)


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("name", sorted(EQS))
def test_design_equations_match_the_numpy_solver_scipy_and_slicot(name: str) -> None:
    A, B, Q, R, S = EQS[name]
    sol = pr.solve_dare(lists(A), lists(B), lists(Q), lists(R), lists(S))
    assert sol.residual <= pr.RESIDUAL_LIMIT
    X = arr(sol.X)
    ref = ric.solve_dare(A, B, Q, R, S)
    assert np.linalg.norm(X - ref.X) <= 1e-9 * np.linalg.norm(ref.X)
    assert np.linalg.norm(arr(sol.K) - ref.K) <= 1e-8 * np.linalg.norm(ref.K)
    scipy_ref = newton_refined(A, B, Q, R, S, sl.solve_discrete_are(A, B, Q, R, s=S))
    assert np.linalg.norm(X - scipy_ref) <= 1e-8 * np.linalg.norm(X)
    if name.startswith("local"):  # SLICOT solves the quarter car's equations
        import control

        slicot = np.asarray(control.dare(A, B, Q, R, S, method="slycot")[0])
        assert np.linalg.norm(X - slicot) <= 1e-8 * np.linalg.norm(X)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.filter_too_much])
@given(random_equations())
def test_random_stabilizable_equations_match_scipy(eq: tuple[np.ndarray, ...]) -> None:
    A, B, Q, R, S = eq
    sol = pr.solve_dare(lists(A), lists(B), lists(Q), lists(R), lists(S))
    assert sol.residual <= pr.RESIDUAL_LIMIT
    ref = newton_refined(A, B, Q, R, S, sl.solve_discrete_are(A, B, Q, R, s=S), 2)
    assert np.linalg.norm(arr(sol.X) - ref) <= 1e-8 * np.linalg.norm(ref)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.filter_too_much])
@given(random_equations(indefinite=True))
def test_random_indefinite_equations_match_the_numpy_solver(eq: tuple[np.ndarray, ...]
                                                            ) -> None:
    A, B, Q, R, S = eq
    try:
        ref = ric.solve_dare(A, B, Q, R, S)
    except ric.RiccatiError:
        with pytest.raises(pr.RiccatiError):
            pr.solve_dare(lists(A), lists(B), lists(Q), lists(R), lists(S))
        return
    sol = pr.solve_dare(lists(A), lists(B), lists(Q), lists(R), lists(S))
    assert np.linalg.norm(arr(sol.X) - ref.X) <= 1e-8 * np.linalg.norm(ref.X)


def test_a_badly_conditioned_equation_gets_a_newton_step() -> None:
    sol = pr.solve_dare(*(lists(M) for M in weakly_controllable()))
    assert sol.residual <= 1e-11


def test_no_stabilizing_solution_is_refused() -> None:
    with pytest.raises(pr.RiccatiError):
        pr.solve_dare([[1.2, 0.0], [0.0, 0.5]], [[0.0], [1.0]], pr.eye(2), [[1.0]])


def test_hinf_controller_matches_the_numpy_synthesis() -> None:
    p = PAPER
    qc = QuarterCar(p.decoupled_masses_kg[0], p.m_u_kg[0], p.k_m_N_m[0], p.c_m_Ns_m[0],
                    p.k_u_N_m[0])
    plant = hinf_plant(qc, LocalWeights(), 0.02)
    j, _ = ric.hinf_optimal_gamma(plant)
    portable = tuple(lists(M) for M in (plant.A, plant.B1, plant.B2, plant.Q, plant.N, plant.R,
                                    plant.C2, plant.D21))
    assert pr.hinf_optimal_gamma(portable, 2000, j + 7)[0] == j
    gamma = 1.5 * ric.gamma_grid(j, 2000)
    ref = ric.hinf_controller(plant, gamma)
    Ak, Bk, Ck, Dk, res = pr.hinf_controller(portable, gamma)
    for mine, theirs in zip((Ak, Bk, Ck, Dk), (ref.A, ref.B, ref.C, ref.D), strict=True):
        assert np.abs(arr(mine) - theirs).max() <= 1e-8 * np.abs(theirs).max()
    assert max(res) <= pr.RESIDUAL_LIMIT
    with pytest.raises(pr.RiccatiError):
        pr.hinf_controller(portable, ric.gamma_grid(j - 1, 2000))


@pytest.mark.parametrize("n", [1, 3, 8, 14])
def test_expm_zoh_foh_and_van_loan_match_scipy(n: int) -> None:
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n)) * 20.0
    B = rng.normal(size=(n, 2))
    C = rng.normal(size=(2, n))
    D = rng.normal(size=(2, 2))
    E = sl.expm(A * 0.02)
    assert np.abs(arr(pr.expm(lists(A * 0.02))) - E).max() <= 1e-12 * np.abs(E).max()
    Ad, Bd = pr.zoh(lists(A), lists(B), 0.02)
    ref = cont2discrete((A, B, C, D), 0.02, method="zoh")
    assert np.allclose(arr(Ad), ref[0], rtol=1e-12, atol=1e-12 * np.abs(ref[0]).max())
    assert np.allclose(arr(Bd), ref[1], rtol=1e-12, atol=1e-12 * np.abs(ref[1]).max())
    f = pr.foh(lists(A), lists(B), lists(C), lists(D), 0.02)
    ref = cont2discrete((A, B, C, D), 0.02, method="foh")
    for mine, theirs in zip(f, ref[:4], strict=True):
        assert np.allclose(arr(mine), theirs, rtol=1e-11, atol=1e-11 * np.abs(theirs).max())
    Cz = rng.normal(size=(3, n))
    Dz = rng.normal(size=(3, 2))
    CD = np.hstack([Cz, Dz])
    Q, R, N = pr.van_loan_cost(lists(A), lists(B), lists(CD.T @ CD), 0.02)
    for mine, theirs in zip((Q, R, N), sampled_cost(A, B, Cz, Dz, 0.02), strict=True):
        assert np.allclose(arr(mine), theirs, rtol=1e-10, atol=1e-10 * np.abs(theirs).max())
    G = rng.normal(size=(n, 1))
    W = sampled_noise(A, G, np.array([[0.3]]), 0.02)
    mine = arr(pr.van_loan_noise(lists(A), lists(G @ G.T * 0.3), 0.02))
    assert np.allclose(mine, W, rtol=1e-10, atol=1e-10 * np.abs(W).max())


def test_lu_solve_and_cholesky() -> None:
    rng = np.random.default_rng(1)
    M = rng.normal(size=(7, 7))
    b = rng.normal(size=(7, 3))
    assert np.allclose(arr(pr.solve(lists(M), lists(b))), np.linalg.solve(M, b), rtol=1e-12)
    S = M @ M.T + np.eye(7)
    assert np.allclose(arr(pr.cholesky(lists(S))), np.linalg.cholesky(S), rtol=1e-12)
    assert pr.positive_definite(lists(S)) and not pr.positive_definite(lists(-S))
    with pytest.raises(pr.RiccatiError):
        pr.solve([[1.0, 2.0], [2.0, 4.0]], [[1.0], [1.0]])


def test_flops_are_counted() -> None:
    n = 6
    pr.reset_flops()
    pr.matmul(pr.eye(n), pr.eye(n))
    assert pr.flops() == 2 * n**3
    pr.reset_flops()
    pr.solve_dare(*(lists(M) for M in EQS["local lqr"]))
    small = pr.flops()
    pr.reset_flops()
    pr.solve_dare(*(lists(M) for M in EQS["centralized lqr"]))
    big = pr.flops()
    assert 1e4 < small < big and big / small > 10.0  # 28 states against 7


def test_module_is_in_the_micropython_subset() -> None:
    """No dataclasses, enums, runtime typing, f-strings or __future__ imports: it runs
    unchanged in MicroPython (a process test runs it there)."""
    for mod in (pr,):
        tree = ast.parse(inspect.getsource(mod))
        imports = {a.name.split(".")[0] for node in ast.walk(tree)
                   if isinstance(node, ast.Import | ast.ImportFrom)
                   for a in (node.names if isinstance(node, ast.Import) else
                             [ast.alias(node.module or "")])}
        assert imports <= {"math", "operator", "typing"}, imports
        assert not any(isinstance(node, ast.JoinedStr) for node in ast.walk(tree))
        assert not any(isinstance(node, ast.AnnAssign) or (
            isinstance(node, ast.FunctionDef) and (node.returns or any(
                a.annotation for a in node.args.args))) for node in ast.walk(tree))
