"""Full-vehicle model of the paper's Fig. 1, integrated by exact discretisation.

Degrees of freedom (deviations from static equilibrium, SI units):

* vertical, ``q = [z_c, theta, phi, z_u1..z_u4, z_p]``: body heave (m, up), pitch (rad,
  nose-down positive), roll (rad, right side up positive), the four unsprung masses (m)
  and the driver seat mass (m); the state is ``x = [q, q']`` (``VehicleModel.x``). Body
  corner ``i`` sits at ``z_ci = z_c + x_i theta + y_i phi`` (Eqs. 11-14) and the seat at
  ``z_seat = z_c - l_4 theta - l_3 phi`` (Eqs. 3-4; Eq. 15 is this with the overall sign
  flipped).
* lateral, ``[v_y, r]``: body lateral velocity (m/s, left positive) and yaw rate (rad/s).

Reduction of the lateral unsprung DOFs (documented choice): the wheels are laterally
rigid with the body, so the Magic Formula tire forces act directly at the body corners,
as the paper does ("the lateral forces F_iy are substituted with the lateral tire
forces"), on the body mass ``m_c`` of Eq. 2. Lateral tire slip
``a_i = (v_y + X_i r - dy_ei/dt) / v`` comes from body motion and the lateral road
excitation ``y_ei`` (a lateral track irregularity); the force is ``Fy_i = -MF(a_i) * Fz_i``
with the dynamic vertical tire load ``Fz_i``, which is how vertical motion couples into
lateral/yaw (Eqs. 2, 5). Lateral forces do not feed back into the vertical equations
(Eqs. 1, 3, 4 have no lateral terms).

Integration (``dt`` <= 1 ms, default 1 ms):

* Vertical: the model is piecewise linear. Each wheel is in one of three bump-stop
  states (free, beyond ``+travel_limit_m``, beyond ``-travel_limit_m``: an extra spring
  ``bump_stop_k_N_m`` on the excess travel) and one of two tire states (in contact, or
  lifted off: the tire spring/damper and its road input are removed, so the tire load is
  exactly zero, never negative). The state of every wheel is decided at the start of each
  step, and the step is the exact zero-order-hold discretisation (matrix exponential) of
  that piecewise-linear mode, road inputs held over the step (sample them at mid-step).
  The force is continuous at the switching surfaces, so only the switching instant is
  quantised to the step (tests check 1 ms against 0.1 ms). Every step spent in a bump
  stop or lifted off is counted per wheel (``VehicleModel.events``) and flagged in the
  outputs.
* Lifted blocks: within one mode the steps of a block are one matrix product, ``X = G
  [x0, force, 1, w_0..w_n-1]`` with the lifted operator ``G`` of the mode (powers of the
  step matrix, Toeplitz in the wheel inputs ``w``; built once per mode, lazily or by
  :meth:`VehicleModel.warm_modes`). A block is integrated in the mode of its first step;
  the mode condition is then evaluated at every step start of that trajectory, and at
  the first step whose mode differs the block is cut and continued from there in the new
  mode. So mode changes happen at the same tick as step-by-step integration, and a block
  equals step-by-step integration up to rounding (about 1e-15 relative, tests check
  1e-12). All plant-rate outputs of a block come from one product of the states with
  the output map plus the road terms.
* Lateral: linearly implicit trapezoidal rule (a second-order Rosenbrock step with the
  exact Jacobian of the Magic Formula forces), the vertical tire load taken at mid-step
  (mean of the loads at the start and the end of the step). A-stable, so the stiff
  low-speed tire lag does not blow up.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from plant_sim.params import GRAVITY_M_S2, VehicleParams

FloatArray = NDArray[np.float64]

N_DOF = 8  # vertical degrees of freedom
N_STATE = 2 * N_DOF
IDX_ZC, IDX_THETA, IDX_PHI = 0, 1, 2
IDX_ZU = (3, 4, 5, 6)
IDX_ZP = 7
MAX_BLOCK = 20  # steps of one lifted product (a 50 Hz control period at 1 kHz); longer
# requests are split
NOMINAL: tuple[int, ...] = (0,) * 8  # mode key: no bump stop, every tire in contact


@dataclass(frozen=True)
class LinearVerticalModel:
    """Continuous-time vertical model ``x' = A x + B f`` with ``x = [q, q']``.

    ``f`` (8) are generalized forces; ``S_susp`` (8x4) maps a force acting between body
    corner and wheel (up on the body, down on the wheel) and ``S_wheel`` (8x4) a force
    acting up on the wheel (the road through the tire) into ``f``.
    """

    M: FloatArray
    K: FloatArray
    C: FloatArray
    A: FloatArray
    B: FloatArray
    S_susp: FloatArray
    S_wheel: FloatArray
    travel_rows: FloatArray  # (4, 8): suspension extension d_i = z_ci - z_ui
    corner_rows: FloatArray  # (4, 8): body corner heights z_ci
    seat_row: FloatArray  # (8,): seat attachment height

    @property
    def natural_frequencies_hz(self) -> FloatArray:
        """Undamped natural frequencies (Hz), ascending."""
        from scipy.linalg import solve

        w2 = np.linalg.eigvals(solve(self.M, self.K)).real
        return np.sort(np.sqrt(np.abs(w2))) / (2.0 * math.pi)


def linear_vertical_model(p: VehicleParams) -> LinearVerticalModel:
    """Mass, stiffness and damping matrices of the vertical dynamics (independent of speed)."""
    M = np.diag([p.m_c_kg, p.I_y_kgm2, p.I_x_kgm2, *p.m_u_kg, p.m_p_kg])
    K = np.zeros((N_DOF, N_DOF))
    C = np.zeros((N_DOF, N_DOF))
    S_susp = np.zeros((N_DOF, 4))
    S_wheel = np.zeros((N_DOF, 4))
    travel_rows = np.zeros((4, N_DOF))
    corner_rows = np.zeros((4, N_DOF))
    for i in range(4):
        corner = np.zeros(N_DOF)
        corner[[IDX_ZC, IDX_THETA, IDX_PHI]] = (1.0, p.corner_x_m[i], p.corner_y_m[i])
        wheel = np.zeros(N_DOF)
        wheel[IDX_ZU[i]] = 1.0
        a = corner - wheel
        K += p.k_m_N_m[i] * np.outer(a, a) + p.k_u_N_m[i] * np.outer(wheel, wheel)
        C += p.c_m_Ns_m[i] * np.outer(a, a) + p.c_u_Ns_m[i] * np.outer(wheel, wheel)
        S_susp[:, i] = a
        S_wheel[:, i] = wheel
        travel_rows[i] = a
        corner_rows[i] = corner
    seat = np.zeros(N_DOF)
    seat[[IDX_ZC, IDX_THETA, IDX_PHI]] = (1.0, p.seat_x_m, p.seat_y_m)
    s = seat.copy()
    s[IDX_ZP] = -1.0
    K += p.k_p_N_m * np.outer(s, s)
    C += p.c_p_Ns_m * np.outer(s, s)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((N_DOF, N_DOF)), Minv])
    return LinearVerticalModel(M, K, C, A, B, S_susp, S_wheel, travel_rows, corner_rows, seat)


def static_equilibrium(p: VehicleParams) -> tuple[FloatArray, FloatArray]:
    """Static deflections ``q_s`` (m, rad) under gravity and static tire loads (N, compression +).

    ``q_s`` is measured from the unloaded springs; the tire loads carry the whole weight.
    """
    model = linear_vertical_model(p)
    weights = -GRAVITY_M_S2 * np.array([p.m_c_kg, 0.0, 0.0, *p.m_u_kg, p.m_p_kg])
    from scipy.linalg import solve

    q_s = solve(model.K, weights)
    loads = np.array([-p.k_u_N_m[i] * q_s[IDX_ZU[i]] for i in range(4)])
    return q_s, loads


def discretize(A: FloatArray, B: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation via the matrix exponential of ``[[A, B], [0, 0]]``."""
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    from scipy.linalg import expm

    e = expm(aug * dt_s)
    return e[:n, :n], e[:n, n:]


@dataclass
class EventCounters:
    """Steps spent beyond the travel limit (bump stop) or with the tire lifted, per wheel."""

    bump_stop_steps: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    lift_off_steps: list[int] = field(default_factory=lambda: [0, 0, 0, 0])

    def reset(self) -> None:
        self.bump_stop_steps = [0, 0, 0, 0]
        self.lift_off_steps = [0, 0, 0, 0]


@dataclass(frozen=True)
class StepOutputs:
    """Signals of each of ``n`` steps (rows).

    Vertical signals are at the end of the step, from the state there and the step's road
    sample (accelerations include the bump-stop and lift-off forces at that state, so
    ``M q'' = generalized forces`` holds row by row). ``lateral`` (``sum Fy / m_c``, m/s^2)
    and ``yaw`` (rad/s^2) are mid-step values (time ``t_k + dt / 2``), because the lateral
    excitation, sampled at mid-step, enters the tire force directly. Accelerations are
    absolute, in m/s^2 and rad/s^2 (``driver`` is the seat mass ``z_p''``). ``travel_m``
    is the suspension extension ``z_ci - z_ui`` and ``tire_deflection_m`` the tire
    compression ``z_ei - z_ui``, both relative to static equilibrium; ``tire_load_N`` is the
    total vertical tire load, 0 while lifted off. ``bump_stop`` / ``lift_off`` flag the
    wheels whose step was integrated in that state (decided at the step start).
    """

    heave: FloatArray
    pitch: FloatArray
    roll: FloatArray
    lateral: FloatArray
    yaw: FloatArray
    driver: FloatArray
    corner_sprung_acc: FloatArray  # (n, 4)
    unsprung_acc: FloatArray  # (n, 4)
    travel_m: FloatArray  # (n, 4)
    travel_rate_m_s: FloatArray  # (n, 4)
    tire_deflection_m: FloatArray  # (n, 4)
    tire_load_N: FloatArray  # noqa: N815 (n, 4), >= 0
    force_N: FloatArray  # noqa: N815 (n, 4) actuator force applied during the step
    bump_stop: NDArray[np.bool_]  # (n, 4)
    lift_off: NDArray[np.bool_]  # (n, 4)
    # (n, 4) lateral acceleration at each body corner: ``lateral + X_i yaw`` (m/s^2, the
    # yaw term at the corner's longitudinal position X_i), what a corner sensor measures
    corner_lateral: FloatArray


MAX_DT_S = 0.001  # 1 ms or finer: the wheel hop near 11-12 Hz needs it (design notes)


class VehicleModel:
    """The simulated vehicle: ``advance(force, road block)`` integrates ``n`` steps of ``dt``.

    ``speed_m_s`` is the constant forward speed (needed for tire slip) and ``dt_s`` the
    plant step (s, at most 1 ms). State is held here (``x``: vertical state ``[q, q']``
    as deviations from static equilibrium, ``lat``: ``[v_y, r]``); ``reset()`` returns to
    static equilibrium at rest and clears the event counters.
    """

    def __init__(self, params: VehicleParams, *, speed_m_s: float, dt_s: float = 0.001) -> None:
        if not (speed_m_s > 0.0 and math.isfinite(speed_m_s)):
            raise ValueError(f"vehicle speed must be > 0 m/s, got {speed_m_s}")
        if not (0.0 < dt_s <= MAX_DT_S):
            raise ValueError(
                f"plant step must be in (0, 1] ms for the 11-12 Hz wheel hop, got {dt_s} s")
        self.params = params
        self.speed_m_s = float(speed_m_s)
        self.dt_s = float(dt_s)
        self.model = linear_vertical_model(params)
        self.static_q, self.static_load_N = static_equilibrium(params)
        if np.any(self.static_load_N <= 0.0):
            raise ValueError(f"static tire loads must be > 0 N, got {self.static_load_N}")
        self.Ad, self.Bd = discretize(self.model.A, self.model.B, dt_s)
        self._k_u = np.array(params.k_u_N_m)
        self._c_u = np.array(params.c_u_Ns_m)
        self._k_bs = params.bump_stop_k_N_m
        self._travel_limit = params.travel_limit_m
        self._Minv = np.linalg.inv(self.model.M)
        m = self.model
        # outputs of the states at the instants of a block (rows of ``_state_out``):
        # travel (4), travel rate (4), z_u (4), k_u z_u + c_u z_u' (4, the state's part of
        # the tire load), and the accelerations [q'' (8), corner accelerations (4)] as far
        # as they follow from the state (12); the road and force parts come separately
        zero = np.zeros((4, N_DOF))
        wheel_rows = m.S_wheel.T
        out = np.vstack([np.eye(N_DOF), m.corner_rows])  # (12, 8) over q''
        self._acc_x = out @ m.A[N_DOF:]
        self._acc_u = out @ self._Minv @ m.S_susp
        self._acc_w = out @ self._Minv @ m.S_wheel
        self._state_out = np.vstack([
            np.hstack([m.travel_rows, zero]), np.hstack([zero, m.travel_rows]),
            np.hstack([wheel_rows, zero]),
            np.hstack([self._k_u[:, None] * wheel_rows, self._c_u[:, None] * wheel_rows]),
            self._acc_x]).T  # (16, 28)
        # inputs of a step [z (4), z' (4), actuator force (4)] -> the road force on each
        # wheel (4) and the accelerations of the road and actuator forces (12)
        gain = np.vstack([np.diag(self._k_u), np.diag(self._c_u)])  # (8, 4)
        self._input_out = np.vstack([np.hstack([gain, gain @ self._acc_w.T]),
                                     np.hstack([np.zeros((4, 4)), self._acc_u.T])])  # (12, 16)
        self._modes: dict[tuple[int, ...], tuple[FloatArray, FloatArray, FloatArray,
                                                 FloatArray]] = {}
        self._lifted: dict[tuple[int, ...], FloatArray] = {}
        self._key = NOMINAL  # mode of the last integrated step
        # lateral: v_y' = -v r + sum(Fy)/m_c, r' = sum(X_i Fy_i)/I_z (Eqs. 2, 5)
        self._X = tuple(float(x) for x in params.corner_long_m)
        self._X_row = np.array(self._X)[None, :]
        self.events = EventCounters()
        self.x = np.zeros(N_STATE)
        self.lat = [0.0, 0.0]

    def reset(self) -> None:
        """Back to static equilibrium at rest; event counters cleared."""
        self.x = np.zeros(N_STATE)
        self.lat = [0.0, 0.0]
        self._key = NOMINAL
        self.events.reset()

    def warm_modes(self) -> None:
        """Discretise and lift every lift-off and bump-stop mode now (cached), not at first
        use.

        A mode met for the first time costs an ``expm`` (5-8 ms here) and its lifted
        operator, which would stall a real-time 1 ms tick.
        """
        for lifted in itertools.product((0, 1), repeat=4):
            self._lifted_operator((0, 0, 0, 0, *lifted))
        for side in itertools.product((-1, 0, 1), repeat=4):
            self._lifted_operator((*side, 0, 0, 0, 0))

    def _lifted_operator(self, key: tuple[int, ...]) -> FloatArray:
        """``G`` (``MAX_BLOCK * 16`` rows) of mode ``key``: the states after steps
        ``0..n-1`` are ``G[:16 n, :21 + 4 n] @ [x0, force, 1, w_0, .., w_n-1]`` with the
        road force ``w_k`` on each wheel (N) held over step ``k`` (cached).

        Columns: ``A^(k+1)`` (x0), ``sum_i<=k A^i B_susp`` (force), the same sums over the
        mode's constant inputs (bump-stop preload, the weight a lifted wheel no longer
        has on its tire), and the lower-triangular Toeplitz blocks ``A^(k-j) B_wheel`` with
        the columns of lifted wheels zero; block row ``k`` depends on ``k`` only, so the
        leading rows and columns serve any shorter block.
        """
        G = self._lifted.get(key)
        if G is not None:
            return G
        Ad, Bs, Bw, const = self._mode(key)
        up = np.array(key[4:], dtype=bool)
        v_const = Bs @ const + Bw @ np.where(up, -self.static_load_N, 0.0)
        Bw = np.where(up[None, :], 0.0, Bw)
        n = MAX_BLOCK
        powers = [np.eye(N_STATE)]  # A^0 .. A^n
        for _ in range(n):
            powers.append(Ad @ powers[-1])
        pw = np.array(powers)
        G = np.zeros((n * N_STATE, 21 + 4 * n))
        G[:, :16] = pw[1:].reshape(n * N_STATE, N_STATE)
        G[:, 16:20] = np.cumsum(pw[:-1] @ Bs, axis=0).reshape(n * N_STATE, 4)
        G[:, 20] = np.cumsum(pw[:-1] @ v_const, axis=0).reshape(n * N_STATE)
        impulse = np.concatenate([pw[:-1] @ Bw, np.zeros((1, N_STATE, 4))])  # A^i B_wheel
        lag = np.subtract.outer(np.arange(n), np.arange(n))  # k - j
        lag[lag < 0] = n  # the zero block
        G[:, 21:] = impulse[lag].transpose(0, 2, 1, 3).reshape(n * N_STATE, 4 * n)
        self._lifted[key] = G
        return G

    def _mode(self, key: tuple[int, ...]) -> tuple[FloatArray, FloatArray, FloatArray,
                                                   FloatArray]:
        """Discrete operators of one piecewise-linear mode (cached).

        ``key[:4]`` is the bump-stop state per wheel (+1 beyond +limit, -1 beyond -limit,
        0 free), ``key[4:]`` 1 if the tire is lifted off. Returns ``(Ad, Bd_susp, Bd_wheel,
        susp_const)``: ``x+ = Ad x + Bd_susp (u + susp_const) + Bd_wheel w`` with the
        actuator force ``u`` and the wheel input ``w`` (road force, or ``-static load`` on
        a lifted wheel whose weight the tire no longer carries).
        """
        cached = self._modes.get(key)
        if cached is not None:
            return cached
        m = self.model
        K = m.K.copy()
        C = m.C.copy()
        const = np.zeros(4)
        for i in range(4):
            if key[i]:
                a = m.travel_rows[i]
                K += self._k_bs * np.outer(a, a)
                # bump force -k_bs (d - sign * limit) = -k_bs d + sign k_bs limit
                const[i] = key[i] * self._k_bs * self._travel_limit
            if key[4 + i]:
                w = m.S_wheel[:, i]
                K -= self._k_u[i] * np.outer(w, w)
                C -= self._c_u[i] * np.outer(w, w)
        A = np.block([[np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)],
                      [-self._Minv @ K, -self._Minv @ C]])
        Ad, Bd = discretize(A, m.B, self.dt_s)
        entry = (Ad, Bd @ m.S_susp, Bd @ m.S_wheel, const)
        self._modes[key] = entry
        return entry

    def advance(
        self,
        force_N: FloatArray,
        road_z_m: FloatArray,
        road_zdot_m_s: FloatArray,
        road_ydot_m_s: FloatArray,
    ) -> StepOutputs:
        """Integrate ``n = len(road_z_m)`` steps with actuator forces ``force_N`` (4,) held.

        Road arrays are ``(n, 4)`` in wheel order, ``n >= 1``: height (m), its rate (m/s)
        and the lateral excitation rate (m/s) under each wheel, best sampled at mid-step
        (they are held over the step). Non-finite or mis-shaped inputs raise ValueError.
        """
        force = np.asarray(force_N, dtype=float)
        if force.shape != (4,) or not np.isfinite(force).all():
            raise ValueError(f"actuator force must be 4 finite values (N), got {force_N!r}")
        roads = [np.asarray(r, dtype=float) for r in (road_z_m, road_zdot_m_s, road_ydot_m_s)]
        n = roads[0].shape[0] if roads[0].ndim == 2 else 0
        for name, r in zip(("road_z_m", "road_zdot_m_s", "road_ydot_m_s"), roads, strict=True):
            if r.ndim != 2 or r.shape != (n, 4) or n < 1:
                raise ValueError(f"{name} must have shape (n >= 1, 4) like road_z_m, "
                                 f"got {r.shape}")
            if not np.isfinite(r).all():
                raise ValueError(f"{name} is not finite")
        z, zdot, ydot = roads
        parts = [
            self._advance_block(force, z[s:s + MAX_BLOCK], zdot[s:s + MAX_BLOCK],
                                ydot[s:s + MAX_BLOCK])
            for s in range(0, n, MAX_BLOCK)
        ]
        if len(parts) == 1:
            return parts[0]
        return StepOutputs(*(np.concatenate([getattr(p, f) for p in parts])
                             for f in StepOutputs.__dataclass_fields__))

    def _advance_block(self, force: FloatArray, z: FloatArray, zdot: FloatArray,
                       ydot: FloatArray) -> StepOutputs:
        n = z.shape[0]
        limit = self._travel_limit
        forces = np.empty((n, 4))
        forces[:] = force
        road = np.concatenate((z, zdot, forces), axis=1) @ self._input_out  # (n, 16)
        road_force = road[:, :4]  # up on each wheel through the tire (N)
        road_load = road_force + self.static_load_N  # tire load of a wheel at rest
        X = np.empty((n + 1, N_STATE))  # the states at the n + 1 instants of the block
        X[0] = self.x
        w = road_force.ravel()
        head = np.concatenate((force, (1.0,)))
        s, key = 0, self._key
        bump = lifted = None  # (n, 4) flags, only once a step is outside the nominal mode
        while True:
            m = n - s
            G = self._lifted_operator(key)
            X[s + 1:] = (G[:N_STATE * m, :21 + 4 * m]
                         @ np.concatenate((X[s], head, w[4 * s:]))).reshape(m, N_STATE)
            Y = X[s:] @ self._state_out  # (m + 1, 28) from step s's start on
            travel0 = Y[:-1, 0:4]
            load0 = road_load[s:] - Y[:-1, 12:16]
            if key == NOMINAL and np.abs(travel0).max() <= limit and load0.min() >= 0.0:
                break  # the whole stretch in the nominal mode
            # the mode of every step, decided at its start on this trajectory
            modes = np.concatenate(((travel0 > limit).astype(np.int8) - (travel0 < -limit),
                                    load0 < 0.0), axis=1)
            change = (modes != np.array(key, dtype=np.int8)).any(axis=1)
            if change[0]:  # the block starts in another mode than the last step's
                key = tuple(int(v) for v in modes[0])
                continue
            cut = int(change.argmax()) if change.any() else m
            if key != NOMINAL:
                if bump is None or lifted is None:
                    bump, lifted = np.zeros((n, 4), dtype=bool), np.zeros((n, 4), dtype=bool)
                bump[s:s + cut] = np.array(key[:4]) != 0
                lifted[s:s + cut] = np.array(key[4:], dtype=bool)
                for i in range(4):
                    self.events.bump_stop_steps[i] += cut * (key[i] != 0)
                    self.events.lift_off_steps[i] += cut * key[4 + i]
            if cut == m:
                break
            s += cut
            key = tuple(int(v) for v in modes[cut])
        self._key = key
        self.x = X[-1].copy()
        if s:  # the stretch was cut: the outputs over the whole block
            Y = X @ self._state_out
            load0 = road_load - Y[:-1, 12:16]
        if bump is None or lifted is None:
            bump, lifted = np.zeros((n, 4), dtype=bool), np.zeros((n, 4), dtype=bool)
        # accelerations at the end of each step from the nonlinear forces at that state
        travel = Y[1:, 0:4]
        raw_end = road_load - Y[1:, 12:16]
        acc = Y[1:, 16:] + road[:, 4:]
        if raw_end.min() < 0.0:  # a tire that would pull: its load is zero
            end_load = np.maximum(raw_end, 0.0)
            acc += (end_load - raw_end) @ self._acc_w.T
        else:
            end_load = raw_end
        if np.abs(travel).max() > limit:
            excess = np.maximum(travel - limit, 0.0) + np.minimum(travel + limit, 0.0)
            acc -= self._k_bs * excess @ self._acc_u.T
        mid = (0.5 * (np.maximum(load0, 0.0) + end_load)).tolist()
        lateral, yaw, corner = self._advance_lateral(mid, ydot)
        return StepOutputs(
            heave=acc[:, IDX_ZC],
            pitch=acc[:, IDX_THETA],
            roll=acc[:, IDX_PHI],
            lateral=lateral,
            yaw=yaw,
            driver=acc[:, IDX_ZP],
            corner_sprung_acc=acc[:, 8:12],
            unsprung_acc=acc[:, 3:7],
            travel_m=travel,
            travel_rate_m_s=Y[1:, 4:8],
            tire_deflection_m=z - Y[1:, 8:12],
            tire_load_N=end_load,
            force_N=forces,
            bump_stop=bump,
            lift_off=lifted,
            corner_lateral=corner,
        )

    def _advance_lateral(self, mid_load: list[list[float]], ydot: FloatArray
                         ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lateral/yaw steps; returns the accelerations at mid-step of each step and the
        corner lateral accelerations ``lateral + X_i yaw`` (n, 4).

        ``mid_load``: the vertical tire load of each wheel at mid-step (N, per step).
        Lateral: ``a_y = sum(Fy) / m_c`` (body-frame lateral acceleration,
        ``v_y' + v r``); yaw: ``r' = sum(X_i Fy_i) / I_z``. The Magic Formula is inlined
        (the test oracle: ``tests/unit/test_vehicle_tire.py``): this loop is the plant's cost.
        It stays a scalar loop: each step starts from the state the previous one left
        (the slip, hence the nonlinear tire force and its Jacobian, depends on it), so the
        steps of a block cannot be lifted into one product, and numpy over the four
        wheels of one step costs more in calls than the unrolled arithmetic.
        """
        tire = self.params.tire
        B, Cc, D, E = tire.B, tire.C, tire.D, tire.E
        v = self.speed_m_s
        h = self.dt_s
        # left and right wheels of an axle share their longitudinal position
        Xf, Xr = self._X[0], self._X[2]
        Xf2, Xr2 = Xf * Xf, Xr * Xr
        m = self.params.m_c_kg
        iz = self.params.I_z_kgm2
        vy, r = self.lat
        n = len(mid_load)
        if vy == 0.0 and r == 0.0 and not ydot.any():
            zero = np.zeros(n)  # at rest and not excited: Fy = 0 exactly
            return zero, zero.copy(), np.zeros((n, 4))
        lat_acc: list[float] = []
        yaw_acc: list[float] = []
        atan, sin, cos = math.atan, math.sin, math.cos
        one_e = 1.0 - E
        inv_v = 1.0 / v
        neg_d = -D
        hh = 0.5 * h
        # dFy/dv_y = c_g cos(u) / (1 + phi^2) (1 - E + E / (1 + ba^2)) Fz
        c_g = -D * Cc * B / v
        for (l0, l1, l2, l3), (y0, y1, y2, y3) in zip(mid_load, ydot.tolist(), strict=True):
            # forces Fy_i and slopes g_i = dFy_i/dv_y at the step start, mid-step load
            # (unrolled over the four wheels for speed)
            front = vy + Xf * r
            rear = vy + Xr * r
            ba = B * (front - y0) * inv_v
            phi = ba - E * (ba - atan(ba))
            u = Cc * atan(phi)
            fy0 = neg_d * sin(u) * l0
            g0 = c_g * cos(u) / (1.0 + phi * phi) * (one_e + E / (1.0 + ba * ba)) * l0
            ba = B * (front - y1) * inv_v
            phi = ba - E * (ba - atan(ba))
            u = Cc * atan(phi)
            fy1 = neg_d * sin(u) * l1
            g1 = c_g * cos(u) / (1.0 + phi * phi) * (one_e + E / (1.0 + ba * ba)) * l1
            ba = B * (rear - y2) * inv_v
            phi = ba - E * (ba - atan(ba))
            u = Cc * atan(phi)
            fy2 = neg_d * sin(u) * l2
            g2 = c_g * cos(u) / (1.0 + phi * phi) * (one_e + E / (1.0 + ba * ba)) * l2
            ba = B * (rear - y3) * inv_v
            phi = ba - E * (ba - atan(ba))
            u = Cc * atan(phi)
            fy3 = neg_d * sin(u) * l3
            g3 = c_g * cos(u) / (1.0 + phi * phi) * (one_e + E / (1.0 + ba * ba)) * l3
            # axle sums: sum Fy, sum X Fy, sum g, sum X g, sum X^2 g
            ff, fr, gf, gr = fy0 + fy1, fy2 + fy3, g0 + g1, g2 + g3
            sf = ff + fr
            sxf = Xf * ff + Xr * fr
            sg = gf + gr
            sxg = Xf * gf + Xr * gr
            sxxg = Xf2 * gf + Xr2 * gr
            f0 = -v * r + sf / m
            f1 = sxf / iz
            # (I - h/2 J) delta = h f, J = d(f0, f1)/d(v_y, r)
            a00 = 1.0 - hh * sg / m
            a01 = -hh * (-v + sxg / m)
            a10 = -hh * sxg / iz
            a11 = 1.0 - hh * sxxg / iz
            det = a00 * a11 - a01 * a10
            d0 = h * (a11 * f0 - a01 * f1) / det
            d1 = h * (a00 * f1 - a10 * f0) / det
            vy += d0
            r += d1
            # mid-step forces, linearised: Fy_i + g_i (d0 + X_i d1) / 2 (error O(dt^2))
            la = (sf + 0.5 * (sg * d0 + sxg * d1)) / m
            ya = (sxf + 0.5 * (sxg * d0 + sxxg * d1)) / iz
            lat_acc.append(la)
            yaw_acc.append(ya)
        self.lat = [vy, r]
        lateral, yaw = np.array((lat_acc, yaw_acc))
        return lateral, yaw, lateral[:, None] + yaw[:, None] * self._X_row
