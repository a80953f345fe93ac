"""4WICS center control layer (paper Sect. 3, steps A-E), pure.

Per round (every control period):

A. Road excitations under the four wheels: the front ones from the preview sensor, the
   rear ones the front preview delayed by wheelbase / speed. The reference model turns
   them into the five pre-estimated body accelerations, each bounded by the 3-sigma
   rule ``|a| <= max(|sigma_k| / 3, floor_k)`` with ``sigma_1..5`` of Eqs. 69-73
   (``t_s`` = the control period; the floor keeps the bound from collapsing to zero
   when the road height crosses zero).
B. Pre-estimated corner forces (Eqs. 6-10 in the small-angle case: a geometric split,
   the weighted least-norm solution of Eqs. 1-5), corner accelerations (Eqs. 11-14,
   28-31 with the yaw typo corrected and no roll term at mount height), the decoupling
   terms (Eqs. 36, 43-45, 48-51 with ``cos g = 1``), giving each quarter mass's target
   ``a_i = a_ci + Delta_i = (a_ci + F_i / m_ci) / 2``.
C. Targets go to the local layers (the caller sends them).
D/E. The locals' actual-motion reports are mapped back to the body's five
   accelerations (least squares over Eqs. 11-14 and 28-31): the reverse process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.calibration import CenterCalibration
from firmware_py.linalg import Vector, is_finite, matvec
from firmware_py.signals import LocalReport, RoadPreview


@dataclass(frozen=True, slots=True)
class CenterInputs:
    """Preview (``None`` when stale) and the latest report per wheel (``None`` when missing)."""

    preview: RoadPreview | None
    reports: tuple[LocalReport | None, LocalReport | None, LocalReport | None, LocalReport | None]


@dataclass(frozen=True, slots=True)
class CenterOutputs:
    target_z_m_s2: Vector  # per wheel, vertical sprung acceleration targets
    target_y_m_s2: Vector  # per wheel, lateral targets
    body_reference: Vector  # [z'', theta'', phi'', y'', psi''] pre-estimated (bounded)
    body_actual: Vector  # same, rebuilt from the reports (step E)
    road_z_m: Vector  # excitations used, per wheel
    bounded_mask: int  # bit k set: pre-estimate k was clipped by its 3-sigma bound
    missing_reports_mask: int  # bit i set: no fresh report from wheel i
    preview_valid: bool


@dataclass
class CenterState:
    reference_x: Vector = ()
    history_t_ns: list[int] = field(default_factory=list)
    history_z: list[tuple[float, float]] = field(default_factory=list)
    history_y: list[tuple[float, float]] = field(default_factory=list)
    last_preview: RoadPreview | None = None
    last_rear_y: tuple[float, float] = (0.0, 0.0)
    last_front_y: tuple[float, float] = (0.0, 0.0)
    last_t_ns: int | None = None
    body_actual: Vector = (0.0, 0.0, 0.0, 0.0, 0.0)


class CenterLayer:
    """The center layer over explicit :class:`CenterState`; ``speed_m_s`` sets the rear delay."""

    def __init__(self, cal: CenterCalibration, speed_m_s: float, period_s: float) -> None:
        if not (speed_m_s > 0.0 and math.isfinite(speed_m_s)):
            raise ValueError(f"vehicle speed must be > 0 m/s, got {speed_m_s}")
        self.cal = cal
        self.speed_m_s = speed_m_s
        self.period_s = period_s
        self.delay_ns = round(cal.wheelbase_m / speed_m_s * 1e9)
        # the rear excitation is the front preview delayed: the history must span the delay,
        # or the rear wheels would silently see a flat road
        history_s = (cal.preview_history - 1) * period_s
        if self.delay_ns * 1e-9 > history_s:
            raise ValueError(
                f"vehicle speed {speed_m_s:.3g} m/s is too low for the calibration: the rear "
                f"delay {self.delay_ns * 1e-9:.3f} s exceeds the preview history "
                f"{history_s:.3f} s")
        self.state = CenterState()
        self.reset()

    def reset(self) -> None:
        self.state = CenterState(reference_x=self.cal.reference.zero_state())

    def _rear_excitation(self, now_ns: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """Front preview at ``now - wheelbase/speed``, interpolated (0 before the start)."""
        s = self.state
        t_want = now_ns - self.delay_ns
        ts = s.history_t_ns
        if not ts or t_want < ts[0]:
            return (0.0, 0.0), (0.0, 0.0)
        for k in range(len(ts) - 1, -1, -1):
            if ts[k] <= t_want:
                if k == len(ts) - 1:
                    return s.history_z[k], s.history_y[k]
                w = (t_want - ts[k]) / (ts[k + 1] - ts[k])
                z0, z1 = s.history_z[k], s.history_z[k + 1]
                y0, y1 = s.history_y[k], s.history_y[k + 1]
                return ((z0[0] + w * (z1[0] - z0[0]), z0[1] + w * (z1[1] - z0[1])),
                        (y0[0] + w * (y1[0] - y0[0]), y0[1] + w * (y1[1] - y0[1])))
        return s.history_z[0], s.history_y[0]

    def _bounds(self, ze: Vector, ye: Vector) -> Vector:
        """``|sigma_k| / 3`` of Eqs. 64-73, at least the calibrated floor, in the order of
        the reference outputs ``[z'', theta'', phi'', y'', psi'']``."""
        c = self.cal
        ts2 = self.period_s**2
        lf, lr, l1, l2 = c.l_f_m, c.l_r_m, c.l_1_m, c.l_2_m
        s1 = 0.6 * (ze[0] + ze[1] + ze[2] + ze[3]) / (4.0 * ts2)
        s2 = 0.6 * (ye[0] + ye[1] + ye[2] + ye[3]) / (4.0 * ts2)
        s3 = 0.6 * math.atan(((ze[2] + ze[3]) - (ze[0] + ze[1])) / (2.0 * (lf + lr))) / ts2
        # Eq. 72 with the paper's wheel numbering: 1 FR, 2 FL, 3 RR, 4 RL
        s4 = 0.6 * math.atan((lf * (ze[3] - ze[2]) + lr * (ze[1] - ze[0]))
                             / ((lf + lr) * (l1 + l2))) / ts2
        s5 = 0.6 * math.atan(((ye[1] - ye[0]) - (ye[3] - ye[2])) / (lf + lr)) / ts2
        # sigma_1..5 belong to z'', y'', theta'', phi'', psi'' (Eqs. 64-68); the reference
        # and the floors are ordered z'', theta'', phi'', y'', psi''
        return tuple(max(abs(s) / 3.0, f) for s, f in zip((s1, s3, s4, s2, s5), c.bound_floor,
                                                           strict=True))

    def update(self, inp: CenterInputs, now_ns: int) -> CenterOutputs:
        s = self.state
        c = self.cal
        preview = inp.preview
        valid = preview is not None and is_finite(
            (preview.z_fr_m, preview.z_fl_m, preview.y_fr_m, preview.y_fl_m))
        if not valid:
            preview = s.last_preview or RoadPreview(0.0, 0.0, 0.0, 0.0)
        assert preview is not None
        s.last_preview = preview
        front_z = (preview.z_fr_m, preview.z_fl_m)
        front_y = (preview.y_fr_m, preview.y_fl_m)
        s.history_t_ns.append(now_ns)
        s.history_z.append(front_z)
        s.history_y.append(front_y)
        if len(s.history_t_ns) > c.preview_history:
            del s.history_t_ns[0], s.history_z[0], s.history_y[0]
        rear_z, rear_y = self._rear_excitation(now_ns)
        ze = (front_z[0], front_z[1], rear_z[0], rear_z[1])
        ye = (front_y[0], front_y[1], rear_y[0], rear_y[1])
        if s.last_t_ns is None:
            ydot: Vector = (0.0, 0.0, 0.0, 0.0)
        else:
            dt = max((now_ns - s.last_t_ns) * 1e-9, 1e-6)
            ydot = ((front_y[0] - s.last_front_y[0]) / dt, (front_y[1] - s.last_front_y[1]) / dt,
                    (rear_y[0] - s.last_rear_y[0]) / dt, (rear_y[1] - s.last_rear_y[1]) / dt)
        s.last_t_ns, s.last_front_y, s.last_rear_y = now_ns, front_y, rear_y

        # (A) pre-estimated body accelerations, bounded
        s.reference_x, raw = c.reference.step(s.reference_x, ze + ydot)
        bounds = self._bounds(ze, ye)
        mask = 0
        ref = []
        for k, (a, b) in enumerate(zip(raw, bounds, strict=True)):
            if abs(a) > b:
                mask |= 1 << k
                a = math.copysign(b, a)
            ref.append(a)
        body_ref = tuple(ref)
        # (B) force split and corner targets
        fz = matvec(c.force_split_z, body_ref[0:3])
        fy = matvec(c.force_split_y, body_ref[3:5])
        tz = []
        ty = []
        for i in range(4):
            a_ci = body_ref[0] + c.corner_x_m[i] * body_ref[1] + c.corner_y_m[i] * body_ref[2]
            ay_ci = body_ref[3] + c.corner_long_m[i] * body_ref[4]
            m = c.masses_kg[i]
            tz.append(0.5 * (a_ci + fz[i] / m))
            ty.append(0.5 * (ay_ci + fy[i] / m))
        # (D, E) reverse process from the reports
        missing = 0
        az = []
        ay = []
        for i, rep in enumerate(inp.reports):
            if rep is None or not is_finite((rep.actual_acc_z_m_s2, rep.actual_acc_y_m_s2)):
                missing |= 1 << i
                az.append(0.0)
                ay.append(0.0)
            else:
                az.append(rep.actual_acc_z_m_s2)
                ay.append(rep.actual_acc_y_m_s2)
        if missing == 0:
            s.body_actual = matvec(c.reverse_z, az) + matvec(c.reverse_y, ay)
        return CenterOutputs(
            target_z_m_s2=tuple(tz),
            target_y_m_s2=tuple(ty),
            body_reference=body_ref,
            body_actual=s.body_actual,
            road_z_m=ze,
            bounded_mask=mask,
            missing_reports_mask=missing,
            preview_valid=valid,
        )
