"""The split discretisation at D_apply (design.sampled.delayed_sampling and its portable
twin): the plain ZOH at D = 0, the command's effect shared between the two pieces, and
the piecewise cost equal to the integral it stands for."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

from design.sampled import delayed_sampling, sampled_cost, zoh
from firmware_py import riccati as pr

T = 0.02


def _system(n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 20.0
    return A, rng.normal(size=(n, 2)), rng.normal(size=(3, n)), rng.normal(size=(3, 2))


def test_no_delay_is_the_zoh_and_the_sampled_cost() -> None:
    A, B, Cz, Dz = _system(4, 0)
    ds = delayed_sampling(A, B, Cz, Dz, T, 0.0, r_force=0.5)
    Ad, Bd = zoh(A, B, T)
    assert np.allclose(ds.Ad, Ad, atol=1e-10 * abs(Ad).max())
    assert np.allclose(ds.B0, Bd, atol=1e-10 * abs(Bd).max()) and not ds.B1.any()
    Q, R, N = sampled_cost(A, B, Cz, Dz, T)
    Qx, Nx, Rx = ds.cost_blocks()
    assert np.allclose(Qx[:4, :4], Q, atol=1e-9 * abs(Q).max()) and not Qx[4:].any()
    assert np.allclose(Nx[:4], N, atol=1e-9 * abs(N).max())
    assert np.allclose(Rx, R + 0.5 * T * np.eye(2), atol=1e-9 * abs(R).max())
    with pytest.raises(ValueError, match="within the period"):
        delayed_sampling(A, B, Cz, Dz, T, 0.021)


@pytest.mark.parametrize("delay_s", [0.004, 0.007, 0.02])
def test_the_command_acts_from_d_on_and_the_cost_is_its_integral(delay_s: float) -> None:
    A, B, Cz, Dz = _system(3, 1)
    G = np.random.default_rng(2).normal(size=(3, 1))
    ds = delayed_sampling(A, B, Cz, Dz, T, delay_s, r_force=0.3, G=G)
    Ad, BG = zoh(A, np.hstack([B, G]), T)
    assert np.allclose(ds.B0 + ds.B1, BG[:, :2], atol=1e-10)  # the two pieces share B
    assert np.allclose(ds.Gd, BG[:, 2:], atol=1e-10)
    x0, up, u, w = np.array([0.1, -0.2, 0.3]), np.array([1.0, -2.0]), np.array([0.5, 0.4]), \
        np.array([0.7])
    # the integral by many small exact steps, the previous command until D
    n_steps = 4000
    h = T / n_steps
    Eh, Bh = zoh(A, np.hstack([B, G]), h)
    x, cost = x0.copy(), 0.0
    for i in range(n_steps):
        f = up if (i + 0.5) * h < delay_s else u
        z0 = Cz @ x + Dz @ f
        x = Eh @ x + Bh @ np.concatenate([f, w])
        z1 = Cz @ x + Dz @ f
        cost += h * (z0 @ z0 + z1 @ z1) / 2 + h * 0.3 * f @ f  # trapezoid
    e = np.concatenate([x0, up, u, w])
    assert np.allclose(ds.Ad @ x0 + ds.B1 @ up + ds.B0 @ u + ds.Gd @ w, x, atol=1e-9)
    assert e @ ds.W @ e == pytest.approx(cost, rel=1e-5)


def test_the_portable_split_is_the_design_split() -> None:
    A, B, Cz, Dz = _system(5, 3)
    CD = np.hstack([Cz, Dz])
    for delay_s in (0.0, 0.007):
        ds = delayed_sampling(A, B, Cz, Dz, T, delay_s, r_force=0.2)
        Q, N, R = ds.cost_blocks()
        got = pr.delayed_sampling(A.tolist(), B.tolist(), (CD.T @ CD).tolist(), T, delay_s,
                                  0.2)
        for mine, ref in zip(got, (ds.Ad, ds.B0, ds.B1, Q, N, R), strict=True):
            assert np.allclose(np.array(mine), ref, rtol=1e-10,
                               atol=1e-10 * max(abs(ref).max(), 1e-300))
    assert sl.norm(ds.B1) > 0.0
