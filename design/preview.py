"""Center-layer design on the coupled car: preview feed-forward taps and the step-E loop.

The four local layers are designed one by one on their quarter cars; what the center adds
is designed here on the *coupled* full vehicle (the linear vertical model of
:mod:`design.full_vehicle`) with the four local controllers (and their step-(c)
compensation) in the loop, at the real rates: plant 1 ms, control 20 ms, zero-order hold.

* **Feed-forward** (step A/B): each corner's target is a sum of taps over the road under
  that corner at ``now + tau`` (own and opposite track; rear taps reach ``tau > 0``, the
  road ahead that the preview buys, see :mod:`firmware_py.controllers.preview`). The
  system is linear in the taps, so the cost is a quadratic in them: one batched
  simulation gives the baseline (targets zero) and the response to every tap's regressor,
  and the optimal taps solve a small least-squares problem (a Wiener preview filter). The
  cost is **the one cost** every design is stated against
  (:class:`design.full_vehicle.CentralWeights`: driver, heave, pitch and roll
  accelerations, each corner's travel and tire deflection, each actuator's force, per
  second of the design road) plus what this structure needs of its own: a weight on the
  targets' mean square (``q_target``: they travel in a CAN signal of +/- 20 m/s^2) and a
  small ridge on the taps. The design road is an ISO C realisation with its own seed
  (``design_seed``), not one of the evaluation seeds. Commands act ``delay_s`` (D_apply)
  after each control instant, as on the car.
* **Step E** (the model-reference loop): the error between the body accelerations the
  targets ask for and those rebuilt from the four reports corrects the next round's
  targets through a leaky, bounded integrator ``c+ = leak c + gain e``. The gain is
  chosen on the same simulation over a grid (the one cost); :func:`coupled_spectral_radius`
  checks the loop it closes on the coupled car (road zero, the one-round report delay,
  the step (c) compensation and the input delay included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from design.full_vehicle import CentralWeights, continuous_model, measurement_model
from design.sampled import ControllerMatrices, FloatArray, zoh
from firmware_py.controllers.preview import fold_taps
from plant_sim.params import VehicleParams
from plant_sim.roads import make_road
from plant_sim.vehicle import (
    IDX_PHI,
    IDX_THETA,
    IDX_ZC,
    IDX_ZP,
    IDX_ZU,
    N_DOF,
    linear_vertical_model,
)

RIDE = ("driver", "heave", "pitch", "roll")
CORNERS = ("FR", "FL", "RR", "RL")
# the simulated outputs, in the Gram matrix's order: the one cost's terms
OUTPUTS = (*RIDE, *(f"travel_{c}" for c in CORNERS), *(f"tire_{c}" for c in CORNERS),
           *(f"force_{c}" for c in CORNERS))


def cost_weights(cost: CentralWeights) -> FloatArray:
    """The one cost's weight of each of :data:`OUTPUTS` (SI, per second)."""
    return np.array([cost.q_driver, cost.q_heave, cost.q_pitch, cost.q_roll,
                     *[cost.q_travel] * 4, *[cost.q_tire] * 4, *[cost.r_force] * 4])


@dataclass(frozen=True)
class PreviewWeights:
    """Feed-forward and step-E design settings (SI units; taps every control period)."""

    front_past_taps: int = 10  # front taps at tau = 0, -T, ..., -10T
    rear_future_taps: int = 8  # rear taps from tau = +8T (0.16 s ahead) ...
    rear_past_taps: int = 10  # ... down to -10T
    ridge: float = 1e-4  # on the taps, relative to the cost's diagonal scale
    # on the target's mean square, per (m/s^2)^2 and per second beside the one cost: keeps
    # the targets physical and inside the CAN signal range (CenterTargetsZ: +/- 20 m/s^2)
    q_target: float = 0.007
    design_duration_s: float = 30.0
    design_seed: int = 100  # the design road (evaluation uses seeds 0, 1, 2)
    step_e_gains: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.3)  # grid searched
    step_e_leak: float = 0.8
    plant_dt_s: float = 0.001


@dataclass(frozen=True)
class LocalLoop:
    """One local layer as the design simulates it (force limits left out: linear)."""

    ctrl: ControllerMatrices
    sprung_mass_kg: float
    comp_gain: float
    comp_leak: float


def tap_times(w: PreviewWeights, period_s: float, lookahead_s: float = 0.0
              ) -> tuple[list[float], list[float]]:
    """``tau`` (s) of the front and the rear taps; a look-ahead sensor (``lookahead_s`` =
    range / speed) adds front taps into the future it sees."""
    ahead = int(lookahead_s / period_s + 1e-9)
    front = [(ahead - j) * period_s for j in range(ahead + w.front_past_taps + 1)]
    rear = [(w.rear_future_taps - j) * period_s
            for j in range(w.rear_future_taps + w.rear_past_taps + 1)]
    return front, rear


class CoupledLoop:
    """The full vehicle with the four locals, batched over columns (independent runs);
    each round's commands act ``delay_s`` after its instant (a whole number of plant
    steps), the previous round's until then."""

    def __init__(self, p: VehicleParams, loops: Sequence[LocalLoop], period_s: float,
                 plant_dt_s: float = 0.001, leak_1_s: float = 1.15,
                 delay_s: float = 0.0) -> None:
        A, B, G, Aq, Bq = continuous_model(p, leak_1_s)
        n = A.shape[0]
        A0 = A.copy()
        A0[2 * N_DOF:, 2 * N_DOF:] = 0.0  # road states integrate the given road velocity
        Ad, BG = zoh(A0, np.hstack([B, G]), plant_dt_s)
        self.Ad, self.Bu, self.Bw = Ad, BG[:, :4], BG[:, 4:]
        Cy, Dy = measurement_model(p, leak_1_s)
        self.Cy, self.Dy = Cy, Dy
        self.n = n
        self.steps = round(period_s / plant_dt_s)
        self.delay_steps = round(delay_s / plant_dt_s)
        if abs(self.delay_steps * plant_dt_s - delay_s) > 1e-12 or not (
                0 <= self.delay_steps <= self.steps):
            raise ValueError(f"input delay {delay_s} s is not a whole number of plant steps "
                             f"within the period")
        self.period_s = period_s
        self.loops = list(loops)
        travel = linear_vertical_model(p).travel_rows
        rows_x, rows_u = [], []
        for idx in (IDX_ZP, IDX_ZC, IDX_THETA, IDX_PHI):
            rows_x.append(Aq[idx])
            rows_u.append(Bq[idx])
        for i in range(4):  # suspension travel (m)
            r = np.zeros(n)
            r[:N_DOF] = travel[i]
            rows_x.append(r)
            rows_u.append(np.zeros(4))
        for i in range(4):  # tire deflection, compression + (m): dynamic load / k_u
            r = np.zeros(n)
            r[2 * N_DOF + i] = 1.0
            r[IDX_ZU[i]] = -1.0
            rows_x.append(r)
            rows_u.append(np.zeros(4))
        rows_x += [np.zeros(n)] * 4  # actuator forces (N)
        rows_u += list(np.eye(4))
        self.Cout = np.array(rows_x)
        self.Dout = np.array(rows_u)
        # step E: corner sprung accelerations -> body [z'', theta'', phi''] and back
        Tz = np.vstack([np.ones(4), np.array(p.corner_x_m), np.array(p.corner_y_m)]).T
        self.Tz = Tz
        self.reverse_z = np.linalg.pinv(Tz)

    def simulate(self, road_z0: FloatArray, road_zdot: FloatArray, targets: FloatArray,
                 e_gain: FloatArray | None = None, e_leak: float = 0.8,
                 e_ref: FloatArray | None = None) -> FloatArray:
        """Run ``K`` columns; returns the output Gram matrix ``(K, K, 8)`` (per output).

        ``road_z0`` (4, K) initial road heights, ``road_zdot`` (n_steps, 4, K) road velocity
        per plant step, ``targets`` (n_cycles, 4, K) feed-forward targets per round,
        ``e_gain`` (K,) the step-E gain per column (None: no step E), ``e_ref`` (n_cycles,
        3, K) the body accelerations the feed-forward asks for (default: reverse of it).
        """
        n_cyc, _, K = targets.shape
        x = np.zeros((self.n, K))
        x[2 * N_DOF:] = road_z0
        u = np.zeros((4, K))
        xc = [np.zeros((lp.ctrl.A.shape[0], K)) for lp in self.loops]
        comp = np.zeros((4, K))
        last_t = np.zeros((4, K))
        corr = np.zeros((3, K))
        body_prev_ref = np.zeros((3, K))
        acc_prev = None
        gram = np.zeros((len(OUTPUTS), K, K))
        for k in range(n_cyc):
            meas = self.Cy @ x + self.Dy @ u
            r = targets[k].copy()
            if e_gain is not None:
                if acc_prev is not None:
                    err = body_prev_ref - self.reverse_z @ acc_prev
                    corr = e_leak * corr + e_gain[None, :] * err
                ref_k = self.reverse_z @ targets[k] if e_ref is None else e_ref[k]
                r = r + self.Tz @ corr
                body_prev_ref = ref_k
                acc_prev = meas[0:16:4]
            u_new = np.empty((4, K))
            for i, lp in enumerate(self.loops):
                mi = meas[4 * i:4 * i + 4]
                err_c = last_t[i] - mi[0] if k > 0 else np.zeros(K)
                comp[i] = lp.comp_leak * comp[i] + lp.comp_gain * lp.sprung_mass_kg * err_c
                v = np.vstack([mi, r[i][None, :]])
                ui = lp.ctrl.C @ xc[i] + lp.ctrl.D @ v
                xc[i] = lp.ctrl.A @ xc[i] + lp.ctrl.B @ v
                u_new[i] = ui[0] + comp[i]
            last_t = r
            s0 = k * self.steps
            ys = []
            for j, f in enumerate((u, u_new)):  # the previous command until the delay
                Bu_f = self.Bu @ f
                Du_f = self.Dout @ f
                for t in (range(self.delay_steps) if j == 0
                          else range(self.delay_steps, self.steps)):
                    x = self.Ad @ x + Bu_f + self.Bw @ road_zdot[s0 + t]
                    ys.append(self.Cout @ x + Du_f)
            u = u_new
            Y = np.stack(ys)  # (steps, outputs, K)
            gram += np.einsum("tok,tol->okl", Y, Y)
        return gram

    def one_period_matrix(self, e_gain: float, e_leak: float) -> FloatArray:
        """The closed loop's map over one control period (road zero, targets from step E
        only), built column by column from the simulator's own update equations."""
        sizes = [self.n, 4] + [lp.ctrl.A.shape[0] for lp in self.loops] + [4, 4, 3, 3, 4]
        N = sum(sizes)
        E = np.eye(N)
        offs = np.cumsum([0] + sizes)

        def part(i: int) -> FloatArray:
            return E[offs[i]:offs[i + 1]]

        x, u = part(0), part(1)
        xc = [part(2 + i) for i in range(4)]
        comp, last_t, corr, ref_prev, acc_prev = (part(6 + i) for i in range(5))
        meas = self.Cy @ x + self.Dy @ u
        err = ref_prev - self.reverse_z @ acc_prev
        corr_n = e_leak * corr + e_gain * err
        r = self.Tz @ corr_n
        comp_n = np.empty_like(comp)
        u_n = np.empty_like(u)
        xc_n = []
        for i, lp in enumerate(self.loops):
            mi = meas[4 * i:4 * i + 4]
            comp_n[i] = lp.comp_leak * comp[i] + lp.comp_gain * lp.sprung_mass_kg * (
                last_t[i] - mi[0])
            v = np.vstack([mi, r[i][None, :]])
            u_n[i] = (lp.ctrl.C @ xc[i] + lp.ctrl.D @ v)[0] + comp_n[i]
            xc_n.append(lp.ctrl.A @ xc[i] + lp.ctrl.B @ v)
        Ad_T = np.linalg.matrix_power(self.Ad, self.steps)
        d = self.delay_steps
        powers = [np.linalg.matrix_power(self.Ad, j) for j in range(self.steps)]
        B_new = sum(powers[:self.steps - d], np.zeros_like(self.Ad)) @ self.Bu
        B_old = powers[self.steps - d] @ sum(powers[:d], np.zeros_like(self.Ad)) @ self.Bu \
            if d else np.zeros_like(self.Bu)
        x_n = Ad_T @ x + B_new @ u_n + B_old @ u
        ref_n = self.reverse_z @ r * 0.0  # feed-forward zero: the body reference is zero
        acc_n = meas[0:16:4]
        return np.vstack([x_n, u_n, *xc_n, comp_n, r, corr_n, ref_n, acc_n])


def coupled_spectral_radius(loop: CoupledLoop, gain: float, leak: float) -> float:
    """Spectral radius of the coupled car under the four locals (with their step (c)
    compensation and the loop's input delay) plus the step-E loop (``gain`` 0: none).

    The road states are integrators of the road (eigenvalue 1, not driven by the loop);
    they are left out so that the radius is that of the controlled modes.
    """
    M = loop.one_period_matrix(gain, leak)
    road = list(range(2 * N_DOF, loop.n))
    keep = [i for i in range(M.shape[0]) if i not in road]
    return float(max(abs(np.linalg.eigvals(M[np.ix_(keep, keep)]))))


def regressors(preview: FloatArray, w: PreviewWeights, p: VehicleParams, speed_m_s: float,
               period_s: float, lookahead_m: float, history: int
               ) -> tuple[FloatArray, list[tuple[str, int]]]:
    """Per-tap regressor targets ``(n_cycles, 4, n_taps)`` from the preview ``(n_cycles, 2)``
    (right, left front track), folded exactly as the firmware folds them."""
    front_tau, rear_tau = tap_times(w, period_s, lookahead_m / speed_m_s)
    lag_f = lookahead_m / speed_m_s
    lag_r = (p.wheelbase_m + lookahead_m) / speed_m_s
    n_cyc = preview.shape[0]
    cols = []
    names: list[tuple[str, int]] = []

    def shifted(track: int, k: int) -> FloatArray:
        out = np.zeros(n_cyc)
        out[k:] = preview[:n_cyc - k, track]
        return out

    for group, taus, lag0, corners in (("front", front_tau, lag_f, (0, 1)),
                                       ("rear", rear_tau, lag_r, (2, 3))):
        for side in ("own", "opp"):
            for j, tau in enumerate(taus):
                reg = np.zeros((n_cyc, 4))
                for c in corners:
                    own_track = 0 if c in (0, 2) else 1
                    g = ([1.0], [0.0]) if side == "own" else ([0.0], [1.0])
                    folded, _ = fold_taps([tau], g[0], g[1], own_track=own_track, lag0_s=lag0,
                                          period_s=period_s, history=history)
                    for track, m, wt in folded:
                        reg[:, c] += wt * shifted(track, m)
                cols.append(reg)
                names.append((f"{group}_{side}", j))
    return np.stack(cols, axis=2), names


@dataclass(frozen=True)
class PreviewDesign:
    """The designed taps and step-E gain, with the design-road evidence."""

    front_tau_s: list[float]
    rear_tau_s: list[float]
    taps: dict[str, list[float]]  # front_own, front_opp, rear_own, rear_opp
    step_e_gain: float
    step_e_leak: float
    step_e_spectral_radius: float
    design_cost_ratio: dict[str, float]  # RMS ratio vs targets zero on the design road
    design_cost_ratio_step_e: dict[str, float]
    body_sigma: tuple[float, float, float]  # std of the feed-forward's body accelerations
    step_e_tried: dict[str, dict[str, float]]  # gain -> RMS ratios on the design road
    target_rms_m_s2: list[float]  # feed-forward target RMS per corner on the design road
    # the one cost per second on the design road: locals only, with the feed-forward
    design_cost: dict[str, float]


RATIO_OUTPUTS = (*RIDE, *(f"tire_{c}" for c in CORNERS))


def _ratios(gram: FloatArray, a: FloatArray, cost: CentralWeights, n_samples: int
            ) -> dict[str, float]:
    """RMS ratios against column 0 for the combination ``a`` of the columns (ride and
    dynamic tire load), and ``cost``: the one cost per second of ``a``."""
    out = {}
    for name in RATIO_OUTPUTS:
        g = gram[OUTPUTS.index(name)]
        out[name] = float(np.sqrt((a @ g @ a) / g[0, 0]))
    out["cost"] = _cost(gram, a, cost, n_samples)
    return out


def _cost(gram: FloatArray, a: FloatArray, cost: CentralWeights, n_samples: int) -> float:
    """The one cost per second of the column combination ``a``."""
    H = np.einsum("o,okl->kl", cost_weights(cost), gram) / n_samples
    return float(a @ H @ a)


@dataclass(frozen=True)
class _Fit:
    """The least-squares tap fit and what the step-E design reuses of it."""

    loop: CoupledLoop
    reg: FloatArray
    names: list[tuple[str, int]]
    h: FloatArray
    gram: FloatArray
    zdot: FloatArray
    z0: FloatArray
    n_cyc: int

    @property
    def n_samples(self) -> int:
        return self.n_cyc * self.loop.steps

    @property
    def taps(self) -> dict[str, list[float]]:
        taps: dict[str, list[float]] = {"front_own": [], "front_opp": [], "rear_own": [],
                                        "rear_opp": []}
        for (key, _), v in zip(self.names, self.h, strict=True):
            taps[key].append(float(v))
        return taps


@dataclass(frozen=True)
class _Road:
    """A design or evaluation road on the coupled loop's grid."""

    zdot: FloatArray  # mid-step road velocity (n, 4)
    z0: FloatArray  # road heights at the start (4,)
    reg: FloatArray  # per-tap regressor targets (n_cycles, 4, n_taps)
    names: list[tuple[str, int]]
    n_cyc: int


def _road(p: VehicleParams, loop: CoupledLoop, w: PreviewWeights, speed_m_s: float,
          period_s: float, lookahead_m: float, history: int, seed: int, duration_s: float
          ) -> _Road:
    n_cyc = int(round(duration_s / period_s))
    steps = loop.steps
    road = make_road("c-road", speed_kmh=speed_m_s * 3.6, duration_s=duration_s, seed=seed,
                     params=p)
    n = n_cyc * steps
    half = road.sample(0.5 * w.plant_dt_s, 2 * n + 1)
    preview = half.z_m[0:2 * n:2 * steps, :2]  # at the control instants (n_cyc, 2)
    if lookahead_m > 0.0:  # the sensor sees the front road that far ahead
        preview = road.heights(half.t_s[0:2 * n:2 * steps] + lookahead_m / speed_m_s)[:, :2]
    reg, names = regressors(preview, w, p, speed_m_s, period_s, lookahead_m, history)
    return _Road(half.zdot_m_s[1::2], half.z_m[0], reg, names, n_cyc)


def _fit_taps(p: VehicleParams, loops: Sequence[LocalLoop], w: PreviewWeights,
              speed_m_s: float, period_s: float, lookahead_m: float, history: int,
              cost: CentralWeights, delay_s: float) -> _Fit:
    loop = CoupledLoop(p, loops, period_s, w.plant_dt_s, delay_s=delay_s)
    rd = _road(p, loop, w, speed_m_s, period_s, lookahead_m, history, w.design_seed,
               w.design_duration_s)
    reg, n_cyc = rd.reg, rd.n_cyc
    n_taps = reg.shape[2]
    K = 1 + n_taps
    targets = np.zeros((n_cyc, 4, K))
    targets[:, :, 1:] = reg
    road_zdot = np.zeros((len(rd.zdot), 4, K))
    road_zdot[:, :, 0] = rd.zdot
    z0 = np.zeros((4, K))
    z0[:, 0] = rd.z0
    gram = loop.simulate(z0, road_zdot, targets)
    # the one cost per second, a quadratic in [1; taps]
    H = np.einsum("o,okl->kl", cost_weights(cost), gram) / (n_cyc * loop.steps)
    Rg = np.einsum("kit,kis->ts", reg, reg) / (n_cyc * 4)  # target mean square per tap pair
    Hhh = H[1:, 1:] + w.q_target * Rg
    ridge = w.ridge * float(np.mean(np.diag(Hhh)))
    h = -np.linalg.solve(Hhh + ridge * np.eye(n_taps), H[1:, 0])
    return _Fit(loop, reg, rd.names, h, gram, rd.zdot, rd.z0, n_cyc)


def fitted_cost(p: VehicleParams, loops: Sequence[LocalLoop], w: PreviewWeights,
                speed_m_s: float, period_s: float, lookahead_m: float, history: int, *,
                cost: CentralWeights | None = None, delay_s: float = 0.0) -> float:
    """The one cost per second on the design road with the taps fitted for ``loops``."""
    cost = cost or CentralWeights()
    fit = _fit_taps(p, loops, w, speed_m_s, period_s, lookahead_m, history, cost, delay_s)
    return _cost(fit.gram, np.concatenate([[1.0], fit.h]), cost, fit.n_samples)


def fit_taps(p: VehicleParams, loops: Sequence[LocalLoop], w: PreviewWeights,
             speed_m_s: float, period_s: float, lookahead_m: float, history: int, *,
             cost: CentralWeights | None = None, delay_s: float = 0.0
             ) -> dict[str, list[float]]:
    """Only the least-squares feed-forward taps of :func:`design_preview` (no step E)."""
    return _fit_taps(p, loops, w, speed_m_s, period_s, lookahead_m, history,
                     cost or CentralWeights(), delay_s).taps


def design_preview(p: VehicleParams, loops: Sequence[LocalLoop], w: PreviewWeights,
                   speed_m_s: float, period_s: float, lookahead_m: float, history: int, *,
                   cost: CentralWeights | None = None, delay_s: float = 0.0
                   ) -> PreviewDesign:
    """Least-squares feed-forward taps for the one cost ``cost`` with commands acting
    ``delay_s`` after each instant, then the step-E gain over ``w.step_e_gains``."""
    cost = cost or CentralWeights()
    fit = _fit_taps(p, loops, w, speed_m_s, period_s, lookahead_m, history, cost, delay_s)
    loop, reg, h, gram, zdot = fit.loop, fit.reg, fit.h, fit.gram, fit.zdot
    a = np.concatenate([[1.0], h])
    ff_ratio = _ratios(gram, a, cost, fit.n_samples)
    e0 = np.zeros_like(a)
    e0[0] = 1.0
    design_cost = {"locals_only": _cost(gram, e0, cost, fit.n_samples),
                   "feedforward": ff_ratio["cost"]}
    taps = fit.taps
    # step E: one column per gain, with the feed-forward on
    gains = np.array(w.step_e_gains, dtype=np.float64)
    Kg = len(gains) + 1
    ff = reg @ h  # (n_cyc, 4)
    target_rms = [float(np.sqrt(np.mean(ff[:, i] ** 2))) for i in range(4)]
    body = ff @ loop.reverse_z.T
    body_sigma = (float(body[:, 0].std()), float(body[:, 1].std()), float(body[:, 2].std()))
    t2 = np.repeat(ff[:, :, None], Kg, axis=2)
    t2[:, :, 0] = 0.0  # column 0: locals only, for normalisation
    zd2 = np.repeat(zdot[:, :, None], Kg, axis=2)
    z02 = np.repeat(fit.z0[:, None], Kg, axis=1)
    g_col = np.concatenate([[0.0], gains])
    gram2 = loop.simulate(z02, zd2, t2, e_gain=g_col, e_leak=w.step_e_leak)
    best_cost, best = np.inf, 0
    tried = []
    for c in range(1, Kg):
        e = np.zeros(Kg)
        e[c] = 1.0
        r = _ratios(gram2, e, cost, fit.n_samples)
        tried.append(r)
        rho = coupled_spectral_radius(loop, float(g_col[c]), w.step_e_leak)
        if rho < 1.0 and r["cost"] < best_cost:
            best_cost, best = r["cost"], c
    gain = float(g_col[best])
    rho = coupled_spectral_radius(loop, gain, w.step_e_leak)
    front_tau, rear_tau = tap_times(w, period_s, lookahead_m / speed_m_s)
    return PreviewDesign(front_tau, rear_tau, taps, gain, w.step_e_leak, rho, ff_ratio,
                         tried[best - 1], body_sigma,
                         {f"{g:g}": r for g, r in zip(gains, tried, strict=True)}, target_rms,
                         design_cost)


def evaluate_taps(p: VehicleParams, loops: Sequence[LocalLoop], w: PreviewWeights,
                  speed_m_s: float, period_s: float, lookahead_m: float, history: int,
                  tap_sets: Sequence[dict[str, list[float]]], seed: int, duration_s: float,
                  *, cost: CentralWeights | None = None, delay_s: float = 0.0
                  ) -> list[dict[str, float]]:
    """Each tap set's ride on an ISO C road (``seed``) with the four ``loops``: RMS ratios
    against zero targets (the locals alone) per output, and ``cost``, the one cost per
    second (the fit's objective without the target term)."""
    cost = cost or CentralWeights()
    loop = CoupledLoop(p, loops, period_s, w.plant_dt_s, delay_s=delay_s)
    rd = _road(p, loop, w, speed_m_s, period_s, lookahead_m, history, seed, duration_s)
    K = 1 + len(tap_sets)
    targets = np.zeros((rd.n_cyc, 4, K))
    for c, taps in enumerate(tap_sets, start=1):
        h = np.array([taps[key][j] for key, j in rd.names])
        targets[:, :, c] = rd.reg @ h
    gram = loop.simulate(np.repeat(rd.z0[:, None], K, axis=1),
                         np.repeat(rd.zdot[:, :, None], K, axis=2), targets)
    out = []
    for c in range(1, K):
        e = np.zeros(K)
        e[c] = 1.0
        out.append(_ratios(gram, e, cost, rd.n_cyc * loop.steps))
    return out
