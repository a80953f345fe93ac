"""Center layer: corner geometry (Eqs. 11-14), 3-sigma bounds (Eqs. 64-73), rear delay,
reverse process and missing reports."""

from __future__ import annotations

import dataclasses
import math

import pytest

from design.calibrate import DesignSettings, center_calibration
from firmware_py.calibration import (
    CenterCalibration,
    _center,
    default_calibration_path,
    load_calibration,
)
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer
from firmware_py.lti import DiscreteLTI
from firmware_py.signals import LocalReport, RoadPreview
from plant_sim.params import PAPER

DT = 0.02
DT_NS = 20_000_000
NO_REPORTS = (None, None, None, None)


def shipped_center() -> CenterCalibration:
    cal = load_calibration(default_calibration_path("4wics"))
    assert cal.center is not None
    return cal.center


def seat_at_cg_center() -> CenterCalibration:
    """Center calibration of the paper's car with the seat over the CG (no seat moments)."""
    p = dataclasses.replace(PAPER, l_3_m=0.0, l_4_m=0.0)
    return _center(center_calibration(p, DesignSettings()), DT)


def passthrough(cal: CenterCalibration, rows: dict[int, list[float]]) -> CenterCalibration:
    """Replace the reference model by ``body_ref = D v`` (a static map of the road input)."""
    D = [[0.0] * 8 for _ in range(5)]
    for k, row in rows.items():
        D[k] = list(row)
    ref = DiscreteLTI(A=((0.0,),), B=((0.0,) * 8,), C=((0.0,),) * 5,
                      D=tuple(tuple(r) for r in D), dt_s=DT)
    return dataclasses.replace(cal, reference=ref)


def one_round(cal: CenterCalibration, z_front: tuple[float, float], speed: float = 10.0):
    layer = CenterLayer(cal, speed, DT)
    return layer.update(CenterInputs(RoadPreview(z_front[0], z_front[1], 0.0, 0.0), NO_REPORTS),
                        0)


def test_pure_heave_reference_gives_equal_corner_targets() -> None:
    cal = passthrough(seat_at_cg_center(), {0: [1.0, 0, 0, 0, 0, 0, 0, 0]})
    out = one_round(cal, (0.5, 0.0))  # heave reference 0.5 m/s^2, below its bound
    assert out.body_reference[0] == pytest.approx(0.5)
    assert out.body_reference[1:3] == (0.0, 0.0)
    t = out.target_z_m_s2
    assert t[0] > 0.0
    assert t == pytest.approx((t[0],) * 4, rel=1e-12)


def test_pure_pitch_reference_gives_front_rear_targets_in_ratio_lf_lr() -> None:
    cal = passthrough(seat_at_cg_center(), {1: [1.0, 0, 0, 0, 0, 0, 0, 0]})
    out = one_round(cal, (0.5, 0.0))  # pitch reference 0.5 rad/s^2 (nose down)
    fr, fl, rr, rl = out.target_z_m_s2
    assert fr == pytest.approx(fl) and rr == pytest.approx(rl)
    assert fr < 0.0 < rr  # nose down: the front goes down, the rear up
    assert fr / rr == pytest.approx(-PAPER.l_f_m / PAPER.l_r_m, rel=1e-9)


def test_pure_roll_reference_moves_right_and_left_opposite() -> None:
    cal = passthrough(seat_at_cg_center(), {2: [1.0, 0, 0, 0, 0, 0, 0, 0]})
    fr, fl, rr, rl = one_round(cal, (0.5, 0.0)).target_z_m_s2
    assert fr > 0.0 and fl < 0.0  # right side up
    assert fr == pytest.approx(-fl) and rr == pytest.approx(-rl) and fr == pytest.approx(rr)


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


def test_huge_reference_is_clipped_to_a_third_of_sigma() -> None:
    cal = passthrough(shipped_center(), {0: [1e6, 0, 0, 0, 0, 0, 0, 0]})
    zf = 0.05
    out = one_round(cal, (zf, 0.0))  # rear still flat (delay)
    sigma1 = 0.6 * (zf + 0.0 + 0.0 + 0.0) / (4.0 * DT**2)  # Eq. 69
    assert sigma1 / 3.0 > cal.bound_floor[0]  # the bound, not the floor, is active
    assert out.body_reference[0] == pytest.approx(sigma1 / 3.0)
    assert out.bounded_mask & 1


def test_small_reference_is_not_clipped_and_floor_holds_at_zero_road() -> None:
    cal = passthrough(shipped_center(), {0: [0.0, 0, 0, 0, 0, 0, 0, 0]})
    out = one_round(cal, (0.0, 0.0))
    assert out.bounded_mask == 0
    cal = passthrough(shipped_center(), {0: [1e4, 0, 0, 0, 0, 0, 0, 0]})
    out = one_round(cal, (1e-3, 0.0))  # |sigma| / 3 = 0.125 < floor: the floor bounds it
    assert out.body_reference[0] == pytest.approx(cal.bound_floor[0])


def test_pitch_bound_follows_eq_71() -> None:
    cal = passthrough(shipped_center(), {1: [-1e6, 0, 0, 0, 0, 0, 0, 0]})
    zf = 0.04
    out = one_round(cal, (zf, zf))
    L = PAPER.l_f_m + PAPER.l_r_m
    sigma3 = 0.6 * math.atan((0.0 - 2 * zf) / (2.0 * L)) / DT**2
    assert out.body_reference[1] == pytest.approx(-abs(sigma3) / 3.0)
    assert out.bounded_mask & 2


@pytest.mark.parametrize("speed_m_s", [2.814 / 0.16, 12.3])
def test_preview_step_reaches_the_rear_after_wheelbase_over_speed(speed_m_s: float) -> None:
    cal = shipped_center()
    layer = CenterLayer(cal, speed_m_s, DT)
    delay_s = (PAPER.l_f_m + PAPER.l_r_m) / speed_m_s
    assert layer.delay_ns == round(delay_s * 1e9)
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
