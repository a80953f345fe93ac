"""4WICS center control layer (paper Sect. 3, steps A-E), pure.

Per round (every control period):

A. Road excitations under the four wheels come from the preview sensor: the front road
   now (or ``lookahead_m`` ahead, as a real preview sensor sees it) and, delayed by
   wheelbase / speed, the road the rear wheels are about to meet. The pre-estimated
   corner accelerations are a feed-forward of that road (:mod:`.preview`: taps over the
   road under each corner at ``now + tau``, own and opposite track, rear taps up to
   0.16 s ahead), designed on the coupled car (:mod:`design.preview`). The five
   pre-estimated body accelerations ``[z'', theta'', phi'', y'', psi'']`` are the
   least-squares body motion of those corner targets (vertical) and a single-track
   reference model driven by the lateral road excitation (lateral, yaw).
   Each is bounded by the 3-sigma rule of Eqs. 64-73 with ``sigma`` a running estimate
   (exponential, time constant from the calibration, started at the calibrated design
   value, updated with the bounded value so one spike does not widen its own bound); the
   fraction of clipped rounds per channel is kept (:attr:`CenterState.clipped`).
B. Corner targets: vertical, the feed-forward plus the corner motion of the clipped part
   and of the step-E correction (Eqs. 11-14); lateral, ``(a_ci + F_i / m_ci) / 2`` of
   Eqs. 28-31, 36, 43-45 with the weighted least-norm force split.
C. Targets go to the local layers (the caller sends them).
D/E. The locals' reports (corner vertical and lateral accelerations, the lateral one
   including the yaw term at that corner) are mapped back to the body's five
   accelerations (least squares over Eqs. 11-14 and 28-31, which recovers yaw from the
   four lateral reports). The error between last round's reference and this rebuilt
   motion drives a leaky, bounded integrator that corrects the next round's targets:
   the paper's model-reference mechanism, its gain and stability checked on the coupled
   car at design time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from math import isfinite
from operator import mul

from firmware_py.calibration import CenterCalibration
from firmware_py.controllers.preview import Folded, fold_taps, folded_rows, window_length
from firmware_py.linalg import Vector
from firmware_py.signals import LocalReport, RoadPreview

N_BODY = 5  # [z'', theta'', phi'', y'', psi'']


@dataclass(frozen=True, slots=True)
class CenterInputs:
    """Preview (``None`` when stale) and the latest report per wheel (``None`` when missing)."""

    preview: RoadPreview | None
    reports: tuple[LocalReport | None, LocalReport | None, LocalReport | None, LocalReport | None]


@dataclass(slots=True)  # a fresh object per round (not frozen: 5x cheaper to build)
class CenterOutputs:
    target_z_m_s2: Vector  # per wheel, vertical sprung acceleration targets
    target_y_m_s2: Vector  # per wheel, lateral targets
    body_reference: Vector  # [z'', theta'', phi'', y'', psi''] pre-estimated (bounded)
    body_actual: Vector  # same, rebuilt from the reports (step E)
    road_z_m: Vector  # excitations under the wheels now, per wheel
    bounded_mask: int  # bit k set: pre-estimate k was clipped by its 3-sigma bound
    missing_reports_mask: int  # bit i set: no fresh report from wheel i
    preview_valid: bool


@dataclass
class CenterState:
    lateral_x: Vector = ()
    hist_z_right: list[float] = field(default_factory=list)  # front preview, newest last
    hist_z_left: list[float] = field(default_factory=list)
    last_preview: RoadPreview | None = None
    hist_y_right: list[float] = field(default_factory=list)
    hist_y_left: list[float] = field(default_factory=list)
    started: bool = False
    sigma2: list[float] = field(default_factory=list)  # running variance per channel
    last_reference: Vector = (0.0,) * N_BODY
    correction: list[float] = field(default_factory=lambda: [0.0] * N_BODY)
    body_actual: Vector = (0.0,) * N_BODY
    rounds: int = 0
    clipped: list[int] = field(default_factory=lambda: [0] * N_BODY)  # rounds clipped


class CenterLayer:
    """The center layer over explicit :class:`CenterState`; ``speed_m_s`` sets the rear delay.

    ``lookahead_m`` (default: the calibration's, 0 = the paper) is how far ahead of the
    front axle the preview sensor sees.
    """

    def __init__(self, cal: CenterCalibration, speed_m_s: float, period_s: float,
                 lookahead_m: float | None = None) -> None:
        if not (speed_m_s > 0.0 and math.isfinite(speed_m_s)):
            raise ValueError(f"vehicle speed must be > 0 m/s, got {speed_m_s}")
        self.cal = cal
        self.speed_m_s = speed_m_s
        self.period_s = period_s
        pv = cal.preview
        la = pv.lookahead_m if lookahead_m is None else lookahead_m
        if not (la >= 0.0 and math.isfinite(la)):
            raise ValueError(f"preview look-ahead must be >= 0 m, got {la}")
        self.lookahead_m = la
        lag_f = la / speed_m_s
        self.rear_lag_s = (cal.wheelbase_m + la) / speed_m_s
        folded: list[Folded] = []
        clamped = 0.0
        try:
            for i in range(4):
                front = i < 2
                f, c = fold_taps(pv.front_tau_s if front else pv.rear_tau_s,
                                 pv.front_own if front else pv.rear_own,
                                 pv.front_opp if front else pv.rear_opp,
                                 own_track=0 if i in (0, 2) else 1,
                                 lag0_s=lag_f if front else self.rear_lag_s,
                                 period_s=period_s, history=cal.preview_history)
                folded.append(f)
                clamped = max(clamped, c)
        except ValueError as exc:
            raise ValueError(
                f"vehicle speed {speed_m_s:.3g} m/s is too low for the calibration: the rear "
                f"delay {self.rear_lag_s:.3f} s exceeds the preview history "
                f"{(cal.preview_history - 1) * period_s:.3f} s ({exc})") from exc
        # the rear rows read the whole window, the front ones only its newest part
        self.window = max(window_length(folded), int(self.rear_lag_s / period_s) + 2)
        self.front_window = window_length(folded[:2])
        self.W_front = folded_rows(folded[:2], self.front_window)
        self.W_rear = folded_rows(folded[2:], self.window)
        # the lateral reference's input: the excitation rates, front now and rear delayed
        # (interpolated between history samples k, k + 1 rounds ago with weight frac)
        self.rear_index = self.rear_lag_s / period_s
        self.y_window = int(self.rear_index) + 3
        self.y_k = int(self.rear_index)
        self.y_frac = self.rear_index - self.y_k
        self.inv_period = 1.0 / period_s
        lat = cal.lateral_reference
        self.lat_AB = tuple(a + b for a, b in zip(lat.A, lat.B, strict=True))
        self.lat_CD = tuple(a + b for a, b in zip(lat.C, lat.D, strict=True))
        cl = cal.corner_long_m
        sy = cal.force_split_y
        # lateral targets (a_ci + F_iy / m_ci) / 2 as rows over [y'', psi'']
        self.ty_rows = tuple((0.5 + 0.5 * sy[i][0] / cal.masses_kg[i],
                              0.5 * cl[i] + 0.5 * sy[i][1] / cal.masses_kg[i])
                             for i in range(4))
        self.floor2 = tuple(f * f for f in cal.bounds.floor)

        # share of rear tap weight that needs road beyond what the sensor has seen (speed
        # above the design range): those taps read the newest sample instead
        self.clamped_tap_fraction = clamped
        alpha = period_s / cal.bounds.time_constant_s
        self.alpha = min(max(alpha, 0.0), 1.0)
        self.state = CenterState()
        self.reset()

    def reset(self) -> None:
        n_y = self.y_window
        # the road before the start is flat: histories start as zeros
        self.state = CenterState(lateral_x=self.cal.lateral_reference.zero_state(),
                                 sigma2=[s * s for s in self.cal.bounds.sigma0],
                                 hist_z_right=[0.0] * self.window,
                                 hist_z_left=[0.0] * self.window,
                                 hist_y_right=[0.0] * n_y, hist_y_left=[0.0] * n_y)

    def clipped_fraction(self) -> Vector:
        """Fraction of rounds in which each pre-estimate was clipped (0..1)."""
        s = self.state
        return tuple(c / s.rounds if s.rounds else 0.0 for c in s.clipped)

    def _delayed(self, hist: list[float]) -> float:
        """History sample ``rear_index`` rounds ago, interpolated (the road under the rear
        wheels now)."""
        n = len(hist)
        m = self.rear_index
        k = int(m)
        frac = m - k
        a = hist[n - 1 - k]
        return a + frac * (hist[n - 2 - k] - a)

    def update(self, inp: CenterInputs, now_ns: int) -> CenterOutputs:
        """One round; rounds are periodic (``now_ns`` is kept for the firmware signature)."""
        s = self.state
        c = self.cal
        preview = inp.preview
        valid = preview is not None and isfinite(
            preview.z_fr_m + preview.z_fl_m + preview.y_fr_m + preview.y_fl_m)
        if not valid:
            preview = s.last_preview or RoadPreview(0.0, 0.0, 0.0, 0.0)
        assert preview is not None
        s.last_preview = preview
        hr, hl, yr, yl = s.hist_z_right, s.hist_z_left, s.hist_y_right, s.hist_y_left
        del hr[0], hl[0], yr[0], yl[0]
        hr.append(preview.z_fr_m)
        hl.append(preview.z_fl_m)
        yr.append(preview.y_fr_m)
        yl.append(preview.y_fl_m)
        # (A) feed-forward corner accelerations from the road ahead: one product per axle
        mf = self.front_window
        wf = hr[-mf:] + hl[-mf:]
        wr = hr + hl
        f_fr, f_fl = [sum(map(mul, row, wf)) for row in self.W_front]
        f_rr, f_rl = [sum(map(mul, row, wr)) for row in self.W_rear]
        if not s.started:  # the lateral road before the start continues the first sample
            s.started = True
            yr[:] = [preview.y_fr_m] * len(yr)
            yl[:] = [preview.y_fl_m] * len(yl)
        inv_t = self.inv_period
        j = -1 - self.y_k
        fr = self.y_frac
        gr = 1.0 - fr
        # rear rate: (delayed now - delayed one round ago) / T, each interpolated
        z = (*s.lateral_x, (yr[-1] - yr[-2]) * inv_t, (yl[-1] - yl[-2]) * inv_t,
             (gr * (yr[j] - yr[j - 1]) + fr * (yr[j - 1] - yr[j - 2])) * inv_t,
             (gr * (yl[j] - yl[j - 1]) + fr * (yl[j - 1] - yl[j - 2])) * inv_t)
        s.lateral_x = tuple([sum(map(mul, row, z)) for row in self.lat_AB])
        rz = c.reverse_z
        ff = (f_fr, f_fl, f_rr, f_rl)
        raw = (sum(map(mul, rz[0], ff)), sum(map(mul, rz[1], ff)), sum(map(mul, rz[2], ff)),
               sum(map(mul, self.lat_CD[0], z)), sum(map(mul, self.lat_CD[1], z)))
        # 3-sigma bounds from the running estimate (compared squared: no root unless clipped)
        a_ = self.alpha
        sig2 = s.sigma2
        sq = [v * v for v in raw]
        b2s = [max(9.0 * var, f2) for var, f2 in zip(sig2, self.floor2, strict=True)]
        mask = 0
        ref = list(raw)
        for k in range(N_BODY):
            if sq[k] > b2s[k]:
                b2 = b2s[k]
                mask |= 1 << k
                s.clipped[k] += 1
                ref[k] = math.sqrt(b2) if raw[k] > 0.0 else -math.sqrt(b2)
                sq[k] = b2
        s.sigma2 = [var + a_ * (v2 - var) for var, v2 in zip(sig2, sq, strict=True)]
        s.rounds += 1
        # (D, E) reverse process of last round's reports; error against last reference
        missing = 0
        reps = inp.reports
        r0, r1, r2, r3 = reps
        if r0 is None or r1 is None or r2 is None or r3 is None or not isfinite(
                r0.actual_acc_z_m_s2 + r1.actual_acc_z_m_s2 + r2.actual_acc_z_m_s2
                + r3.actual_acc_z_m_s2 + r0.actual_acc_y_m_s2 + r1.actual_acc_y_m_s2
                + r2.actual_acc_y_m_s2 + r3.actual_acc_y_m_s2):
            for i in range(4):
                rep = reps[i]
                if rep is None or not isfinite(rep.actual_acc_z_m_s2 + rep.actual_acc_y_m_s2):
                    missing |= 1 << i
        se = c.step_e
        corr = s.correction
        if missing == 0:
            assert r0 is not None and r1 is not None and r2 is not None and r3 is not None
            az = (r0.actual_acc_z_m_s2, r1.actual_acc_z_m_s2, r2.actual_acc_z_m_s2,
                  r3.actual_acc_z_m_s2)
            ay = (r0.actual_acc_y_m_s2, r1.actual_acc_y_m_s2, r2.actual_acc_y_m_s2,
                  r3.actual_acc_y_m_s2)
            ry = c.reverse_y
            actual = (sum(map(mul, rz[0], az)), sum(map(mul, rz[1], az)),
                      sum(map(mul, rz[2], az)), sum(map(mul, ry[0], ay)),
                      sum(map(mul, ry[1], ay)))
            s.body_actual = actual
            if se.gain != 0.0:
                lim = se.max_m_s2
                last = s.last_reference
                for k in range(N_BODY):
                    v = se.leak * corr[k] + se.gain * (last[k] - actual[k])
                    corr[k] = lim if v > lim else (-lim if v < -lim else v)
        else:  # no fresh body motion: let the correction decay
            for k in range(N_BODY):
                corr[k] *= se.leak
        s.last_reference = ref_t = tuple(ref)
        # (B) corner targets: feed-forward + corner motion of (clipping + correction)
        d0 = ref[0] - raw[0] + corr[0]
        d1 = ref[1] - raw[1] + corr[1]
        d2 = ref[2] - raw[2] + corr[2]
        by0 = ref[3] + corr[3]
        by1 = ref[4] + corr[4]
        if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
            tz = ff
        else:
            cx, cy = c.corner_x_m, c.corner_y_m
            tz = tuple([ff[i] + d0 + cx[i] * d1 + cy[i] * d2 for i in range(4)])
        ty = tuple([a * by0 + b * by1 for a, b in self.ty_rows])
        road = (preview.z_fr_m, preview.z_fl_m, self._delayed(hr), self._delayed(hl))
        return CenterOutputs(tz, ty, ref_t, s.body_actual, road, mask, missing, valid)
