"""Centralized LQG with wheelbase preview: the fair baseline of 4WICS.

It gets what the 4WICS center layer gets: ``BodyPreview``, the road heights at the two
front contact points (``lookahead_m`` ahead of the front axle), and therefore the road the
rear wheels meet ``wheelbase / speed`` later. Plant model, measurements, noise levels and
cost are those of the centralized LQG (:mod:`design.full_vehicle`, one
:class:`~design.full_vehicle.CentralWeights` cost); only the road information differs.

Design model (an augmented delay chain, exact between samples):

* ``x`` (16): the vertical vehicle's ``q, q'``; ``u_prev`` (4): the command held during
  the last period (the accelerations sampled at ``t_k`` see it, as in the centralized
  design).
* Two road chains of (right, left) heights: ``F_j`` the front road at ``now + j T``
  (``j = 0..Na``, ``Na = lookahead / (v T)``) and ``R_j`` the rear road at ``now + j T``
  (``j = 0..P``, ``P = (wheelbase + lookahead) / (v T)`` at the design speed). Each chain
  shifts by one sample per period; its far end continues as a leaky random walk (the
  centralized design's road model), the road not yet seen. The firmware reads every chain
  sample from the front preview history at that speed's delays, so the gains hold for
  any speed whose rear delay covers the chain (beyond it, samples read the newest).
* The road moves linearly between samples (its velocity, a ZOH input, is the chain
  difference), so the design model integrates the plant exactly like the plant does.

The stage cost is the continuous cost of the centralized design integrated over the
period (Van Loan, piecewise: :func:`design.sampled.delayed_sampling`, on the plant with
the road velocity as a second held input); the unknown velocity at the chains' ends
drops out in expectation. A command takes effect ``delay_s`` (D_apply) after its sample,
the previous one acting until then, exactly as in the centralized design. LQ on the
augmented state (the residual-verified DARE of :mod:`design.riccati`) gives ``u = -K_x x
- K_p [F; R]``: ``K_p`` are the preview gains. A current-estimate Kalman filter estimates
``x`` from the 20 measurements with the road chains as known inputs. Controller input
``v = [y (20); F; R]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from design.full_vehicle import CentralWeights, continuous_model, lqg_problem, performance_outputs
from design.riccati import dlqr, kalman_predictor
from design.sampled import (
    ControllerMatrices,
    FloatArray,
    checked,
    closed_loop_radius,
    delayed_sampling,
)
from plant_sim.params import VehicleParams
from plant_sim.vehicle import N_DOF

N_X = 2 * N_DOF  # plant states q, q'
N_U = 4
N_Y = 20


@dataclass(frozen=True)
class PreviewChainSettings:
    """What the preview design adds to the centralized one (SI units)."""

    # unmodelled force per actuator in the Kalman filter (N, white per period): the road
    # under the wheels is known, this keeps the estimator from trusting the model alone
    force_noise_N: float = 100.0
    # rear chain length beyond ``now`` (samples); None: as far as the wheelbase delay at
    # the design speed reaches
    rear_horizon: int | None = None


@dataclass(frozen=True)
class CentralPreviewDesign:
    """The designed controller with its preview layout and evidence."""

    ctrl: ControllerMatrices  # v = [y (20); F (2 n_front); R (2 n_rear)] -> u (4)
    n_front: int  # front chain samples: tau = 0, T, .., (n_front - 1) T
    n_rear: int  # rear chain samples
    preview_gains: FloatArray  # K_p (4, 2 n_front + 2 n_rear), N per m, u = -K_p rho - ..
    lq_spectral_radius: float
    delay_s: float = 0.0  # the input delay designed for (s)


def chain_lengths(p: VehicleParams, speed_m_s: float, period_s: float, lookahead_m: float,
                  rear_horizon: int | None = None) -> tuple[int, int]:
    """``(n_front, n_rear)``: samples of the front and rear road chains."""
    n_front = 1 + int(lookahead_m / speed_m_s / period_s + 1e-9)
    reach = int((p.wheelbase_m + lookahead_m) / speed_m_s / period_s + 1e-9)
    n_rear = 1 + (reach if rear_horizon is None else min(rear_horizon, reach))
    return n_front, n_rear


def _chain(n: int, a: float, period_s: float) -> tuple[FloatArray, FloatArray, FloatArray,
                                                      FloatArray]:
    """One axle's chain ``[c_0 (right, left), .., c_{n-1}]``: ``(Phi, Lam, Wc, Ww)`` with
    ``c+ = Phi c + Lam omega`` and the road velocity over the period ``Wc c + Ww omega``
    (``omega``: the two tracks' velocity at the chain's far end, m/s)."""
    m = 2 * n
    Phi = np.zeros((m, m))
    for j in range(n - 1):
        Phi[2 * j:2 * j + 2, 2 * j + 2:2 * j + 4] = np.eye(2)
    Phi[m - 2:, m - 2:] = a * np.eye(2)
    Lam = np.zeros((m, 2))
    Lam[m - 2:] = period_s * np.eye(2)
    Wc = np.zeros((2, m))
    Ww = np.zeros((2, 2))
    if n >= 2:
        Wc[:, 2:4] = np.eye(2) / period_s
        Wc[:, 0:2] = -np.eye(2) / period_s
    else:
        Wc[:, 0:2] = (a - 1.0) / period_s * np.eye(2)
        Ww[:] = np.eye(2)
    return Phi, Lam, Wc, Ww


class AugmentedModel:
    """The design model over ``xi = [x (16), u_prev (4), F, R]`` (see the module doc)."""

    def __init__(self, p: VehicleParams, w: CentralWeights, dt_s: float, n_front: int,
                 n_rear: int, delay_s: float = 0.0) -> None:
        A, B, _, Aq, Bq = continuous_model(p, w.road_leak_1_s)
        A20 = A.copy()
        A20[N_X:, N_X:] = 0.0  # road heights integrate the (held) road velocity
        G = np.zeros((A.shape[0], 4))
        G[N_X:] = np.eye(4)
        Cz, Dz = performance_outputs(p, w, Aq, Bq)
        ds = delayed_sampling(A20, B, Cz, Dz, dt_s, delay_s, w.r_force, G)
        self.Ad, self.Bu, self.Bprev, self.Bw = ds.Ad, ds.B0, ds.B1, ds.Gd
        self.W = ds.W  # the period's cost over [x20; u_prev; u; w]
        self.dt_s = dt_s
        self.delay_s = delay_s
        self.n_front, self.n_rear = n_front, n_rear
        a = math.exp(-w.road_leak_1_s * dt_s)
        pf = _chain(n_front, a, dt_s)
        pr = _chain(n_rear, a, dt_s)
        nf, nr = 2 * n_front, 2 * n_rear
        self.n_rho = n_rho = nf + nr
        self.n = n = N_X + N_U + n_rho
        o = N_X + N_U  # offset of the chains in xi
        # road heights under FR, FL, RR, RL now, and road velocities, from xi
        Mx = np.zeros((N_X + 4, n))
        Mx[:N_X, :N_X] = np.eye(N_X)
        Mx[N_X:N_X + 2, o:o + 2] = np.eye(2)
        Mx[N_X + 2:, o + nf:o + nf + 2] = np.eye(2)
        Mu = np.zeros((N_U, n))
        Mu[:, N_X:o] = np.eye(N_U)
        Mw = np.zeros((4, n))
        Mw[:2, o:o + nf] = pf[2]
        Mw[2:, o + nf:] = pr[2]
        Ww = np.zeros((4, 4))
        Ww[:2, :2] = pf[3]
        Ww[2:, 2:] = pr[3]
        self.Mx, self.Mw, self.Ww = Mx, Mw, Ww
        Phi = np.zeros((n, n))
        Phi[:N_X] = (self.Ad[:N_X] @ Mx + self.Bw[:N_X] @ Mw + self.Bprev[:N_X] @ Mu)
        Phi[o:o + nf, o:o + nf] = pf[0]
        Phi[o + nf:, o + nf:] = pr[0]
        Gam = np.zeros((n, N_U))
        Gam[:N_X] = self.Bu[:N_X]
        Gam[N_X:N_X + N_U] = np.eye(N_U)
        Lam = np.zeros((n, 4))
        Lam[:N_X] = self.Bw[:N_X] @ Ww
        Lam[o:o + nf, :2] = pf[1]
        Lam[o + nf:, 2:] = pr[1]
        self.Phi, self.Gam, self.Lam = Phi, Gam, Lam
        # stage cost of c = [x20; u_prev; u; w] = P xi + S u (+ the unknown far-end velocity,
        # dropped: zero mean) -> of (xi, u)
        P = np.vstack([Mx, Mu, np.zeros((N_U, n)), Mw])
        S = np.vstack([np.zeros((N_X + 4 + N_U, N_U)), np.eye(N_U), np.zeros((4, N_U))])
        Q = P.T @ self.W @ P
        self.Q = 0.5 * (Q + Q.T)
        self.N = P.T @ self.W @ S
        self.R = S.T @ self.W @ S

    def stage_cost(self, x20: FloatArray, u_prev: FloatArray, u: FloatArray, w: FloatArray
                   ) -> float:
        """The integrated cost of one period from plant-and-road state ``x20``, the
        previous and this command and road velocity ``w`` (what the design minimises on
        average)."""
        c = np.concatenate([x20, u_prev, u, w])
        return float(c @ self.W @ c)


def design_central_preview(p: VehicleParams, w: CentralWeights, dt_s: float, speed_m_s: float,
                           lookahead_m: float = 0.0,
                           s: PreviewChainSettings | None = None,
                           delay_s: float = 0.0) -> CentralPreviewDesign:
    """LQ with wheelbase preview plus a Kalman filter, one block from ``[y; F; R]`` to ``u``
    (commands acting ``delay_s`` after their sample)."""
    s = s or PreviewChainSettings()
    n_front, n_rear = chain_lengths(p, speed_m_s, dt_s, lookahead_m, s.rear_horizon)
    m = AugmentedModel(p, w, dt_s, n_front, n_rear, delay_s)
    lq = checked(dlqr(m.Phi, m.Gam, m.Q, m.R, m.N), "preview LQ regulator")
    K = lq.K
    ns = N_X + N_U  # estimator state [x; u_prev]
    Ks, Kp = K[:, :ns], K[:, ns:]
    As, Bs, Es = m.Phi[:ns, :ns], m.Gam[:ns], m.Phi[:ns, ns:]
    prob = lqg_problem(p, w, dt_s, delay_s)  # the centralized design's measurements, noise
    Cy20, Dy = prob.Cy, prob.Dy
    Cs = np.hstack([Cy20[:, :N_X], Dy])
    Fy = Cy20[:, N_X:] @ m.Mx[N_X:, ns:]  # measurements' dependence on the road chains
    sig_w2 = w.road_intensity_m2_s / dt_s  # far-end velocity, held over a period
    Qn = np.zeros((ns, ns))
    Lx = m.Lam[:N_X]
    Bf = m.Bu[:N_X] + m.Bprev[:N_X]  # a force held over the whole period
    Qn[:N_X, :N_X] = (sig_w2 * Lx @ Lx.T + s.force_noise_N**2 * Bf @ Bf.T
                      + 1e-14 * np.eye(N_X))
    Qn[N_X:, N_X:] = 1e-12 * np.eye(N_U)  # the held command is known exactly
    kf = checked(kalman_predictor(As / prob.filter_decay, Cs, Qn, prob.Rn),
                 "preview Kalman filter")
    P = kf.X
    M = P @ Cs.T @ np.linalg.inv(Cs @ P @ Cs.T + prob.Rn)
    IMC = np.eye(ns) - M @ Cs
    ABK = As - Bs @ Ks
    Ac = ABK @ IMC
    Bc = np.hstack([ABK @ M, -ABK @ M @ Fy - Bs @ Kp + Es])
    Cc = -Ks @ IMC
    Dc = np.hstack([-Ks @ M, Ks @ M @ Fy - Kp])
    rho = closed_loop_radius(m.Ad[:N_X, :N_X], m.Bu[:N_X], Cy20[:, :N_X], Dy,
                             ControllerMatrices(Ac, Bc[:, :N_Y], Cc, Dc[:, :N_Y], dt_s, 0.0),
                             m.Bprev[:N_X])
    if rho >= 1.0:
        raise RuntimeError(f"centralized preview LQG closed loop unstable (spectral radius "
                           f"{rho:.4f})")
    ctrl = ControllerMatrices(Ac, Bc, Cc, Dc, dt_s, rho,
                              (("lqr", lq.residual), ("kalman", kf.residual)))
    return CentralPreviewDesign(ctrl, n_front, n_rear, Kp, lq.closed_loop_radius, delay_s)


def chain_samples(heights: FloatArray, k: int, n_front: int, n_rear: int) -> FloatArray:
    """The chains ``[F; R]`` at period ``k`` from the corner road heights ``heights (n, 4)``
    (one row per period; the last row continues beyond the end)."""
    last = len(heights) - 1
    front = [heights[min(k + j, last), :2] for j in range(n_front)]
    rear = [heights[min(k + j, last), 2:] for j in range(n_rear)]
    return np.concatenate(front + rear)


def linear_cost(p: VehicleParams, w: CentralWeights, d: CentralPreviewDesign,
                heights: FloatArray, blind_future: bool = False) -> float:
    """Mean integrated cost per period of controller ``d`` on the linear design model over
    corner road heights ``heights (n + 1, 4)`` (one row per period, FR FL RR RL), noise
    free. ``blind_future``: chain samples ahead of now read the road now (no preview)."""
    m = AugmentedModel(p, w, d.ctrl.dt_s, d.n_front, d.n_rear, d.delay_s)
    prob = lqg_problem(p, w, d.ctrl.dt_s, d.delay_s)
    x = np.zeros(N_X + 4)
    x[N_X:] = heights[0]
    u_prev = np.zeros(N_U)
    xc = np.zeros(d.ctrl.A.shape[0])
    total = 0.0
    n = len(heights) - 1
    for k in range(n):
        y = prob.Cy @ x + prob.Dy @ u_prev
        if blind_future:
            rho = np.concatenate([np.tile(heights[k, :2], d.n_front),
                                  np.tile(heights[k, 2:], d.n_rear)])
        else:
            rho = chain_samples(heights, k, d.n_front, d.n_rear)
        v = np.concatenate([y, rho])
        u = d.ctrl.C @ xc + d.ctrl.D @ v
        xc = d.ctrl.A @ xc + d.ctrl.B @ v
        wv = (heights[k + 1] - heights[k]) / d.ctrl.dt_s
        total += m.stage_cost(x, u_prev, u, wv)
        x = m.Ad @ x + m.Bu @ u + m.Bprev @ u_prev + m.Bw @ wv
        u_prev = u
    return total / n
