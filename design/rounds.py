"""Online redesign rounds (paper Sect. 4.3) in portable Python: CPython and MicroPython.

For a new sprung-mass estimate ``m_c`` (kg) each layer redoes everything its shipped
controller needs, with the portable solver :mod:`firmware_py.riccati` (the same
algorithm as the offline design, so a round at the design mass reproduces the shipped
calibration; a test checks it):

* :func:`center_round`: the decoupled masses ``m_ci`` (Eqs. 22-25), the lateral force
  split, the lateral/yaw reference model (static tire loads, cornering stiffness,
  first-order hold) and the preview taps from the calibration's mass slope;
* :func:`local_round`: the quarter car with its ``m_ci``, ZOH with the command acting
  D_apply late, the sampled cost (piecewise) and noise (Van Loan), then the rear LQG (two
  Riccati equations) or the front H-infinity controller: its optimal level re-searched on
  the design's grid from last round's level (``state["gamma_index"]``), and the central
  controller at the design's margin;
* :func:`centralized_round`: the full 24-state model, its ZOH, sampled cost and noise and
  the full-vehicle LQG (the same work on the big model).

What a round does not redo, and why: the preview taps' least-squares fit (a 30 s
simulation of the coupled car with one column per tap, about 1e9 flops): the taps follow
the mass through the slope the design ships (``preview.taps_per_kg``, fitted at +/- 10 %;
:func:`design.online.stale_taps_ablation` compares stale, scheduled and re-fitted taps);
the 3-sigma bounds' starting sigma (a running estimate adapts it within a second); and
the design's stability checks.

The mass-independent data of each problem are plain dicts of lists made once by
:mod:`design.online` (``*_problem``). Portable subset as :mod:`firmware_py.local_core`.
"""

# ruff: noqa: B905, N812 - MicroPython's zip() has no strict=; R is the solver module
import math

try:
    from firmware_py import riccati as R
except ImportError:  # pragma: no cover - MicroPython: the modules side by side
    import riccati as R  # type: ignore[no-redef]


def _quarter_car(q, m_s):
    # type: (dict, float) -> tuple
    """``(A, B, G, Bf, Cy, Dy)`` of the quarter car (:mod:`design.quarter_car`), ``Bf`` a
    unit force on the sprung mass."""
    mu, k, c, kt, leak = q["m_u_kg"], q["k_m_N_m"], q["c_m_Ns_m"], q["k_u_N_m"], q["leak_1_s"]
    A = R.zeros(6, 6)
    A[0][1] = 1.0
    A[1] = [-k / m_s, -c / m_s, k / m_s, c / m_s, 0.0, 0.0]
    A[2][3] = 1.0
    A[3] = [k / mu, c / mu, -(k + kt) / mu, -c / mu, kt / mu, 0.0]
    A[4][4] = -leak
    B = [[0.0], [1.0 / m_s], [0.0], [-1.0 / mu], [0.0], [0.0]]
    G = [[0.0], [0.0], [0.0], [0.0], [1.0], [0.0]]
    Bf = [[0.0], [1.0 / m_s], [0.0], [0.0], [0.0], [0.0]]
    Cy = R.zeros(5, 6)
    Dy = R.zeros(5, 1)
    Cy[0], Dy[0] = list(A[1]), list(B[1])
    Cy[1], Dy[1] = list(A[3]), list(B[3])
    Cy[2][0], Cy[2][2] = 1.0, -1.0
    Cy[3][1], Cy[3][3] = 1.0, -1.0
    Cy[4][5] = 1.0
    return A, B, G, Bf, Cy, Dy


def local_model(q, m_s, coupling_noise_N=0.0):
    # type: (dict, float, float) -> dict
    """The sampled LQG problem of one corner (:func:`design.quarter_car.lqg_problem`, the
    command acting ``q["delay_s"]`` after the sample; ``coupling_noise_N`` the coupling
    force's std in the process noise) plus the ZOH of a unit body force: keys Ad, Bd,
    Bprev, Bf, Q, R, N (cost over ``[x; u_prev]``), Qn, Cy, Dy, Rn."""
    dt = q["dt_s"]
    A, B, G, Bf, Cy, Dy = _quarter_car(q, m_s)
    _, Bfd = R.zoh(A, Bf, dt)
    sa, st, sk = math.sqrt(q["q_acc"]), math.sqrt(q["q_travel"]), math.sqrt(q["q_tire"])
    Cz = R.zeros(3, 6)
    Dz = R.zeros(3, 1)
    Cz[0] = [a * sa for a in A[1]]
    Cz[0][5] = -sa
    Dz[0][0] = B[1][0] * sa
    Cz[1][0], Cz[1][2] = st, -st
    Cz[2][2], Cz[2][4] = sk, -sk
    CD = R.hstack(Cz, Dz)
    Ad, B0, B1, Q, N, Rc = R.delayed_sampling(A, B, R.matmul_tn(CD, CD), dt, q["delay_s"],
                                              q["r_force"])
    Ad[5][5] = q["ref_markov"]
    GWG = [[g[0] * h[0] * q["road_intensity_m2_s"] for h in G] for g in G]
    Qn = R.van_loan_noise(A, GWG, dt)
    Qn[5][5] += q["ref_noise_m_s2"] ** 2
    for i in range(6):
        Qn[i][i] += 1e-14
    if coupling_noise_N > 0.0:
        v = coupling_noise_N ** 2
        Qn = R.add(Qn, [[v * a[0] * b[0] for b in Bfd] for a in Bfd])
    Rn = R.diag(q["meas_noise_var"])
    return {"Ad": Ad, "Bd": B0, "Bprev": B1, "Bf": Bfd, "Q": Q, "R": Rc, "N": N, "Qn": Qn,
            "Cy": Cy, "Dy": Dy, "Rn": Rn}


def hinf_plant(m, coupling_force_N):
    # type: (dict, float) -> tuple
    """``(A, B1, B2, Q, N, R, C2, D21)`` of :func:`design.quarter_car.hinf_plant`."""
    n = len(m["Ad"])
    A = R.zeros(n + 1, n + 1)
    R.put(A, 0, 0, m["Ad"])
    R.put(A, 0, n, m["Bprev"])
    B2 = m["Bd"] + [[1.0]]
    Lq = R.cholesky([[m["Qn"][i][j] + (1e-12 if i == j else 0.0) for j in range(n)]
                     for i in range(n)])
    C2 = R.hstack(m["Cy"], m["Dy"])
    ny = len(C2)
    B1 = R.zeros(n + 1, n + 1 + ny)
    R.put(B1, 0, 0, Lq)
    for i in range(n):
        B1[i][n] = m["Bf"][i][0] * coupling_force_N
    D21 = R.zeros(ny, n + 1 + ny)
    for i in range(ny):
        D21[i][n + 1 + i] = math.sqrt(m["Rn"][i][i])
    return A, B1, B2, m["Q"], m["N"], m["R"], C2, D21


def local_round(q, m_s, state):
    # type: (dict, float, dict) -> dict
    """One corner's redesign for the sprung mass ``m_s`` (kg): ``{"A", "B", "C", "D"}``
    (the controller block the calibration ships), ``residuals`` and, at the front,
    ``gamma`` and ``gamma_tests``; ``state["gamma_index"]`` carries the level between
    rounds (start it from the calibration's)."""
    lqg = q["strategy"] == "lqg"
    m = local_model(q, m_s, q["coupling_force_N"] if lqg else 0.0)
    out = {}
    if lqg:
        Ac, Bc, Cc, Dc, res = R.lqg_controller(m["Ad"], m["Bd"], m["Bprev"], m["Q"], m["R"],
                                               m["N"], m["Qn"], m["Cy"], m["Dy"], m["Rn"])
    else:
        plant = hinf_plant(m, q["coupling_force_N"])
        per = q["gamma_per_decade"]
        j, tests = R.hinf_optimal_gamma(plant, per, state.get("gamma_index", 0))
        state["gamma_index"] = j
        gamma = q["gamma_margin"] * R.gamma_grid(j, per)
        Ac, Bc, Cc, Dc, res = R.hinf_controller(plant, gamma)
        R.check_residual(res[0], "H-infinity game equation")
        R.check_residual(res[1], "H-infinity estimator equation")
        out["gamma"] = gamma
        out["gamma_tests"] = tests
    out.update(A=Ac, B=Bc, C=Cc, D=Dc, residuals=list(res))
    return out


def center_round(c, m_c):
    # type: (dict, float) -> dict
    """The center's mass-dependent calibration: ``masses_kg``, ``force_split_y`` and the
    lateral reference ``{"A", "B", "C", "D"}`` (:func:`design.calibrate.center_calibration`)."""
    s = m_c / c["m_c_kg"]
    masses = [f * m_c for f in c["mass_fractions"]]
    I_z = c["I_z_kgm2"] * s
    X = c["corner_long_m"]
    # weighted least-norm split W G'(G W G')^-1 diag(m_c, I_z), G = [1; X]
    G = [[1.0] * 4, list(X)]
    WGt = [[masses[i] * G[r][i] for r in range(2)] for i in range(4)]
    split = R.matmul(R.matmul(WGt, R.inv(R.matmul(G, WGt))), R.diag([m_c, I_z]))
    # static tire loads: K q_s = weights (the vertical stiffness matrix does not hold m_c)
    weights = [w * (m_c if i == 0 else 1.0) for i, w in enumerate(c["weights_per_mass"])]
    q_s = R.solve(c["K"], [[w] for w in weights])
    loads = [-c["k_u_N_m"][i] * q_s[c["idx_zu"][i]][0] for i in range(4)]
    ca = [c["bcd"] * ld for ld in loads]
    v = c["speed_m_s"]
    sca = sum(ca)
    scx = sum(a * x for a, x in zip(ca, X))
    scxx = sum(a * x * x for a, x in zip(ca, X))
    A = [[-sca / (m_c * v), -v - scx / (m_c * v)], [-scx / (I_z * v), -scxx / (I_z * v)]]
    B = [[a / (m_c * v) for a in ca], [a * x / (I_z * v) for a, x in zip(ca, X)]]
    C = [[A[0][0], A[0][1] + v], list(A[1])]
    D = [list(B[0]), list(B[1])]
    R._count(40)
    Ad, Bd, Cd, Dd = R.foh(A, B, C, D, c["dt_s"])
    out = {"masses_kg": masses, "force_split_y": split,
           "lateral_reference": {"A": Ad, "B": Bd, "C": Cd, "D": Dd}}
    pv = c.get("preview")
    if pv is not None and "taps_per_kg" in pv:  # the taps' mass schedule (linear)
        dm = m_c - pv["taps_mass_kg"]
        out["taps"] = {k: [h + dm * d for h, d in zip(pv[k], pv["taps_per_kg"][k])]
                       for k in ("front_own", "front_opp", "rear_own", "rear_opp")}
        R._count(2 * sum(len(pv[k]) for k in out["taps"]))
    return out


def centralized_model(f, m_c):
    # type: (dict, float) -> dict
    """The full-vehicle LQG problem (:func:`design.full_vehicle.lqg_problem`) for the body
    mass ``m_c`` (inertias scaled with it)."""
    nd = f["n_dof"]
    nr = 4
    n = 2 * nd + nr
    s = m_c / f["m_c_kg"]
    mass = [m_c, f["I_y_kgm2"] * s, f["I_x_kgm2"] * s] + list(f["other_masses_kg"])
    K, Cm = f["K"], f["C"]
    A = R.zeros(n, n)
    for i in range(nd):
        A[i][nd + i] = 1.0
        mi = 1.0 / mass[i]
        A[nd + i][:nd] = [-k * mi for k in K[i]]
        A[nd + i][nd:2 * nd] = [-c * mi for c in Cm[i]]
        A[nd + i][2 * nd:] = [sw * ku * mi for sw, ku in zip(f["S_wheel"][i], f["k_u_N_m"])]
    for j in range(nr):
        A[2 * nd + j][2 * nd + j] = -f["leak_1_s"]
    B = R.zeros(n, 4)
    for i in range(nd):
        B[nd + i] = [x / mass[i] for x in f["S_susp"][i]]
    R._count(4 * nd * n)
    Aq = A[nd:2 * nd]
    Bq = B[nd:2 * nd]
    # measurements: per wheel [sprung acc, unsprung acc, defl, defl rate], then the body
    Cy = R.zeros(20, n)
    Dy = R.zeros(20, 4)
    for i in range(4):
        r = 4 * i
        Cy[r], Dy[r] = R.matmul([f["corner_rows"][i]], Aq)[0], R.matmul([f["corner_rows"][i]],
                                                                         Bq)[0]
        zu = f["idx_zu"][i]
        Cy[r + 1], Dy[r + 1] = list(Aq[zu]), list(Bq[zu])
        Cy[r + 2][:nd] = list(f["travel_rows"][i])
        Cy[r + 3][nd:2 * nd] = list(f["travel_rows"][i])
    for j, idx in enumerate(f["idx_body"]):
        Cy[16 + j], Dy[16 + j] = list(Aq[idx]), list(Bq[idx])
    # performance outputs (the cost's square root)
    rows_x, rows_u = [], []
    for w, idx in zip(f["q_body"], f["idx_cost"]):
        sw = math.sqrt(w)
        rows_x.append([sw * a for a in Aq[idx]])
        rows_u.append([sw * b for b in Bq[idx]])
    st, sk = math.sqrt(f["q_travel"]), math.sqrt(f["q_tire"])
    for i in range(4):
        tr = [0.0] * n
        tr[:nd] = [st * t for t in f["travel_rows"][i]]
        rows_x.append(tr)
        rows_u.append([0.0] * 4)
        ti = [0.0] * n
        ti[f["idx_zu"][i]] = sk
        ti[2 * nd + i] = -sk
        rows_x.append(ti)
        rows_u.append([0.0] * 4)
    CD = R.hstack(rows_x, rows_u)
    dt = f["dt_s"]
    Ad, B0, B1, Q, N, Rc = R.delayed_sampling(A, B, R.matmul_tn(CD, CD), dt, f["delay_s"],
                                              f["r_force"])
    GWG = R.zeros(n, n)
    for j in range(nr):
        GWG[2 * nd + j][2 * nd + j] = f["road_intensity_m2_s"]
    Qn = R.van_loan_noise(A, GWG, dt)
    for i in range(n):
        Qn[i][i] += 1e-14
    return {"Ad": Ad, "Bd": B0, "Bprev": B1, "Q": Q, "R": Rc, "N": N, "Qn": Qn, "Cy": Cy,
            "Dy": Dy, "Rn": R.diag(f["meas_noise_var"])}


def centralized_round(f, m_c):
    # type: (dict, float) -> dict
    """The centralized LQG redesigned for the body mass ``m_c``: ``{"A", "B", "C", "D",
    "residuals"}``."""
    m = centralized_model(f, m_c)
    Ac, Bc, Cc, Dc, res = R.lqg_controller(m["Ad"], m["Bd"], m["Bprev"], m["Q"], m["R"],
                                           m["N"], m["Qn"], m["Cy"], m["Dy"], m["Rn"],
                                           f["filter_decay"])
    return {"A": Ac, "B": Bc, "C": Cc, "D": Dc, "residuals": list(res)}
