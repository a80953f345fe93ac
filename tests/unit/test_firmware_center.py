"""Center layer: preview feed-forward (front now, rear delayed by wheelbase / speed, look-ahead),
running 3-sigma bounds and their clipped fractions, step-E correction, reverse process
(Eqs. 11-14, 28-31), missing reports."""

from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_py.calibration import CenterCalibration, default_calibration_path, load_calibration
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer
from firmware_py.controllers.preview import fold_taps
from firmware_py.signals import LocalReport, RoadPreview
from plant_sim.params import PAPER

DT = 0.02
DT_NS = 20_000_000
NO_REPORTS = (None, None, None, None)


def shipped_center() -> CenterCalibration:
    cal = load_calibration(default_calibration_path("4wics"))
    assert cal.center is not None
    return cal.center


def with_taps(cal: CenterCalibration, **taps: list[float]) -> CenterCalibration:
    """The calibration with some tap vectors replaced (the others zero)."""
    pv = cal.preview
    zero_f = (0.0,) * len(pv.front_tau_s)
    zero_r = (0.0,) * len(pv.rear_tau_s)
    new = dict(front_own=zero_f, front_opp=zero_f, rear_own=zero_r, rear_opp=zero_r)
    new.update({k: tuple(v) for k, v in taps.items()})
    return dataclasses.replace(cal, preview=dataclasses.replace(pv, **new))


def first_tap(value: float) -> list[float]:
    """A front tap vector of the shipped length: ``value`` on the road now, zero behind."""
    return [value] + [0.0] * (len(shipped_center().preview.front_tau_s) - 1)


def run_step(layer: CenterLayer, step_k: int, h: float, n: int, right_only: bool = False):
    outs = []
    for k in range(n):
        zf = h if k >= step_k else 0.0
        pv = RoadPreview(zf, 0.0 if right_only else zf, 0.0, 0.0)
        outs.append(layer.update(CenterInputs(pv, NO_REPORTS), k * DT_NS))
    return outs


def test_fold_interpolates_between_samples_and_clamps_the_unseen_future() -> None:
    folded, clamped = fold_taps([0.01], [2.0], [0.0], own_track=1, lag0_s=0.0, period_s=DT,
                                history=8)
    assert clamped == 1.0 and folded == ((1, 0, 2.0),)  # 10 ms ahead of the sensor: newest
    folded, clamped = fold_taps([-0.03], [2.0], [1.0], own_track=0, lag0_s=0.0, period_s=DT,
                                history=8)
    assert clamped == 0.0
    w = {(t, k): v for t, k, v in folded}
    assert w == pytest.approx({(0, 1): 1.0, (0, 2): 1.0, (1, 1): 0.5, (1, 2): 0.5})
    with pytest.raises(ValueError, match="history"):
        fold_taps([-1.0], [1.0], [0.0], own_track=0, lag0_s=0.0, period_s=DT, history=8)


def test_front_tap_acts_on_the_front_road_now() -> None:
    cal = with_taps(shipped_center(), front_own=first_tap(5.0))
    outs = run_step(CenterLayer(cal, 16.0, DT), 3, 0.01, 6, right_only=True)
    assert outs[2].target_z_m_s2 == (0.0,) * 4
    t = outs[3].target_z_m_s2
    assert t[0] == pytest.approx(0.05)  # FR, own track, at once
    assert t[1] == 0.0 and t[2] == 0.0 and t[3] == 0.0


@pytest.mark.parametrize("speed_m_s", [16.7, 8.3])
def test_rear_targets_prepare_before_the_rear_wheels_reach_the_step(speed_m_s: float) -> None:
    """A rear tap at tau = +8 T reacts 8 rounds before the rear wheel meets the road."""
    cal = shipped_center()
    n_r = len(cal.preview.rear_tau_s)
    lead = cal.preview.rear_tau_s[0]
    assert lead == pytest.approx(8 * DT)
    cal = with_taps(cal, rear_own=[1.0] + [0.0] * (n_r - 1))
    layer = CenterLayer(cal, speed_m_s, DT)
    step_k = 2
    outs = run_step(layer, step_k, 0.01, 60)
    first = next(k for k, o in enumerate(outs) if o.target_z_m_s2[2] != 0.0)
    t_reach = step_k * DT + PAPER.wheelbase_m / speed_m_s  # the rear wheel meets the step
    assert first * DT == pytest.approx(t_reach - lead, abs=DT)
    assert first * DT < t_reach - 0.1  # well ahead of the wheel
    assert all(o.target_z_m_s2[:2] == (0.0, 0.0) for o in outs)  # fronts untouched
    assert outs[-1].target_z_m_s2[2] == pytest.approx(0.01)


def test_look_ahead_moves_the_front_taps_onto_older_preview_samples() -> None:
    """With a sensor ``L`` ahead, the road now under the front wheels is the preview
    ``L / v`` ago: a step seen by the sensor reaches the front targets that much later."""
    cal = with_taps(shipped_center(), front_own=first_tap(1.0))
    speed = 10.0
    layer = CenterLayer(cal, speed, DT, lookahead_m=0.6)  # 0.06 s = 3 rounds
    outs = run_step(layer, 2, 0.01, 10)
    first = next(k for k, o in enumerate(outs) if o.target_z_m_s2[0] != 0.0)
    assert first == 5
    with pytest.raises(ValueError, match="look-ahead"):
        CenterLayer(cal, speed, DT, lookahead_m=-1.0)


def test_bounds_clip_at_three_running_sigma_and_count_the_clipped_rounds() -> None:
    cal = with_taps(shipped_center(), front_own=first_tap(1e4))
    sigma0 = cal.bounds.sigma0[0]
    layer = CenterLayer(cal, 16.0, DT)
    out = run_step(layer, 0, 0.05, 1)[0]
    assert out.bounded_mask & 1
    assert out.body_reference[0] == pytest.approx(3.0 * sigma0)
    # the clipped part is taken off the corner targets: their heave is the bound
    heave = sum(m * t for m, t in zip(cal.reverse_z[0], out.target_z_m_s2, strict=True))
    assert heave == pytest.approx(3.0 * sigma0)
    assert layer.clipped_fraction()[0] == 1.0
    for k in range(1, 50):  # a flat road: nothing clipped, the fraction falls
        layer.update(CenterInputs(RoadPreview(0.0, 0.0, 0.0, 0.0), NO_REPORTS), k * DT_NS)
    frac = layer.clipped_fraction()
    assert 0.0 < frac[0] < 0.5
    assert frac[3] == 0.0


def test_running_sigma_adapts_and_the_floor_holds() -> None:
    cal = with_taps(shipped_center(), front_own=first_tap(100.0))
    layer = CenterLayer(cal, 16.0, DT)
    for k in range(700):  # a long flat road (14 s): sigma decays below the floor
        layer.update(CenterInputs(RoadPreview(0.0, 0.0, 0.0, 0.0), NO_REPORTS), k * DT_NS)
    assert math.sqrt(layer.state.sigma2[0]) < cal.bounds.floor[0] / 3.0 * 1.01
    out = layer.update(CenterInputs(RoadPreview(1.0, 1.0, 0.0, 0.0), NO_REPORTS), 700 * DT_NS)
    assert abs(out.body_reference[0]) == pytest.approx(cal.bounds.floor[0])


def test_step_e_corrects_the_next_targets_by_the_body_error_and_is_bounded() -> None:
    base = shipped_center()
    cal = dataclasses.replace(with_taps(base), step_e=dataclasses.replace(
        base.step_e, gain=0.5, leak=0.8, max_m_s2=0.3))
    layer = CenterLayer(cal, 16.0, DT)
    heave = 0.2  # the reports say the body heaves at 0.2 m/s^2; the reference is zero
    rep = LocalReport(heave, 0.0, 0.0)
    pv = RoadPreview(0.0, 0.0, 0.0, 0.0)
    out = layer.update(CenterInputs(pv, (rep, rep, rep, rep)), 0)
    assert out.body_actual[0] == pytest.approx(heave)
    assert out.target_z_m_s2 == pytest.approx((-0.5 * heave,) * 4)  # gain * error, as heave
    for k in range(1, 30):
        out = layer.update(CenterInputs(pv, (rep, rep, rep, rep)), k * DT_NS)
    assert out.target_z_m_s2 == pytest.approx((-0.3,) * 4)  # bounded
    for k in range(30, 60):  # reports missing: the correction decays
        out = layer.update(CenterInputs(pv, NO_REPORTS), k * DT_NS)
    assert max(abs(t) for t in out.target_z_m_s2) < 0.01


def test_step_e_recovers_yaw_from_per_corner_lateral_reports() -> None:
    layer = CenterLayer(shipped_center(), 16.0, DT)
    ay, psi = 0.3, 0.5
    r = [LocalReport(0.0, ay + x * psi, 0.0) for x in PAPER.corner_long_m]
    out = layer.update(CenterInputs(RoadPreview(0.0, 0.0, 0.0, 0.0), (r[0], r[1], r[2], r[3])),
                       0)
    assert out.body_actual[3:] == pytest.approx((ay, psi))


def test_reverse_process_inverts_the_corner_mapping() -> None:
    """Body accelerations -> corners (Eqs. 11-14 from the paper's geometry) -> body."""
    cal = shipped_center()
    z, th, ph, y, ps = 0.7, -0.3, 0.2, 0.15, -0.05
    p = PAPER
    corners_z = (z - p.l_f_m * th + p.l_1_m * ph, z - p.l_f_m * th - p.l_2_m * ph,
                 z + p.l_r_m * th + p.l_1_m * ph, z + p.l_r_m * th - p.l_2_m * ph)
    corners_y = (y + p.l_f_m * ps, y + p.l_f_m * ps, y - p.l_r_m * ps, y - p.l_r_m * ps)
    r = [LocalReport(corners_z[i], corners_y[i], 0.0) for i in range(4)]
    reports = (r[0], r[1], r[2], r[3])
    layer = CenterLayer(cal, 10.0, DT)
    out = layer.update(CenterInputs(RoadPreview(0.0, 0.0, 0.0, 0.0), reports), 0)
    assert out.missing_reports_mask == 0
    assert out.body_actual == pytest.approx((z, th, ph, y, ps), abs=1e-12)


@pytest.mark.parametrize("speed_m_s", [2.814 / 0.16, 12.3])
def test_preview_step_reaches_the_rear_after_wheelbase_over_speed(speed_m_s: float) -> None:
    cal = shipped_center()
    layer = CenterLayer(cal, speed_m_s, DT)
    delay_s = (PAPER.l_f_m + PAPER.l_r_m) / speed_m_s
    assert layer.rear_lag_s == pytest.approx(delay_s)
    step_k, h = 5, 0.01
    rear = []
    for k in range(40):
        zf = h if k >= step_k else 0.0
        out = layer.update(CenterInputs(RoadPreview(zf, zf, 0.0, 0.0), NO_REPORTS), k * DT_NS)
        assert out.road_z_m[:2] == (zf, zf)
        rear.append(out.road_z_m[2:])
    for k, (rr, rl) in enumerate(rear):
        assert rr == rl
        t_front = k * DT - delay_s  # the time the rear wheel's road passed the front
        if t_front < (step_k - 1) * DT - 1e-9:
            assert rr == 0.0, k
        elif t_front >= step_k * DT - 1e-9:
            assert rr == pytest.approx(h), k
        else:  # between samples: linear interpolation of the preview history
            assert 0.0 <= rr <= h
    first = next(k for k, r in enumerate(rear) if r[0] > 0.0)
    assert (first - step_k) * DT == pytest.approx(delay_s, abs=DT)


def test_speed_too_low_for_the_preview_history_is_refused() -> None:
    with pytest.raises(ValueError, match="too low"):
        CenterLayer(shipped_center(), 0.5, DT)
    with pytest.raises(ValueError, match="speed"):
        CenterLayer(shipped_center(), 0.0, DT)


def test_missing_and_non_finite_reports_are_flagged() -> None:
    layer = CenterLayer(shipped_center(), 10.0, DT)
    good = LocalReport(0.1, 0.0, 0.0)
    pv = RoadPreview(0.0, 0.0, 0.0, 0.0)
    out = layer.update(CenterInputs(pv, (good, good, good, good)), 0)
    assert out.missing_reports_mask == 0
    kept = out.body_actual
    out = layer.update(CenterInputs(pv, (None, good, good, good)), DT_NS)
    assert out.missing_reports_mask == 0b0001
    assert out.body_actual == kept  # not rebuilt from an incomplete set
    out = layer.update(CenterInputs(pv, (good, good, LocalReport(math.nan, 0.0, 0.0), None)),
                       2 * DT_NS)
    assert out.missing_reports_mask == 0b1100


def test_stale_preview_holds_the_last_value_and_is_flagged() -> None:
    layer = CenterLayer(shipped_center(), 10.0, DT)
    layer.update(CenterInputs(RoadPreview(0.02, 0.01, 0.0, 0.0), NO_REPORTS), 0)
    out = layer.update(CenterInputs(None, NO_REPORTS), DT_NS)
    assert not out.preview_valid
    assert out.road_z_m[:2] == (0.02, 0.01)


def test_reset_and_rerun_are_deterministic() -> None:
    layer = CenterLayer(shipped_center(), 16.7, DT)

    def run() -> list:
        outs = []
        for k in range(60):
            z = 0.03 * math.sin(0.3 * k)
            outs.append(layer.update(CenterInputs(RoadPreview(z, -z, 0.001 * k, 0.0),
                                                  NO_REPORTS), k * DT_NS))
        return outs

    a = run()
    layer.reset()
    b = run()
    assert a == b
    assert any(o.target_z_m_s2 != (0.0,) * 4 for o in a)
