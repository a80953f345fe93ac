"""The centralized-preview controller and ECU (pure): the road chains it reads from the
preview history, its state-space step, limits, reset, a held preview, speed limits, and
the ECU's cycle set (BodyPreview included)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_py.calibration import Calibration, default_calibration_path, load_calibration
from firmware_py.controllers.centralized_preview import (
    CentralizedPreviewController,
    CentralPreviewInputs,
)
from firmware_py.signals import BodySensors, RoadPreview, WheelSensors

V = 60.0 / 3.6
CYCLE = 20_000_000  # ns


@pytest.fixture(scope="module")
def cal() -> Calibration:
    return load_calibration(default_calibration_path("centralized-preview"),
                            expected_kind="centralized-preview")


def inputs(k: int, preview: RoadPreview | None) -> CentralPreviewInputs:
    w = WheelSensors(0.1 * math.sin(0.3 * k), 0.0, 0.001, 0.0, 0.0)
    return CentralPreviewInputs((w, w, w, w), BodySensors(0.05, 0.0, 0.04, 0.0, 0.0, 0.0),
                                preview)


def road(k: int) -> RoadPreview:
    return RoadPreview(0.01 * math.sin(0.2 * k), 0.005 * k / 50.0, 0.0, 0.0)


def test_chains_read_the_history_at_the_speed_delays(cal: Calibration) -> None:
    cp = cal.centralized_preview
    assert cp is not None
    ctrl = CentralizedPreviewController(cp, cal.limits, V)
    assert ctrl.clamped_samples == 0
    for k in range(60):
        ctrl.step(inputs(k, road(k)), k * CYCLE)
    window = np.array(ctrl.state.hist_right + ctrl.state.hist_left)
    chains = np.array(ctrl.W) @ window
    T = cp.controller.dt_s
    k_now = 59
    # front now = the newest preview; rear at now + j T = the preview (L / v - j T) ago
    assert chains[0] == pytest.approx(road(k_now).z_fr_m)
    assert chains[1] == pytest.approx(road(k_now).z_fl_m)
    for j in range(cp.n_rear):
        lag = (cp.wheelbase_m / V - j * T) / T
        lo = math.floor(lag)
        frac = lag - lo
        want = (1 - frac) * road(k_now - lo).z_fl_m + frac * road(k_now - lo - 1).z_fl_m
        assert chains[2 * cp.n_front + 2 * j + 1] == pytest.approx(want, abs=1e-12)


def test_step_is_the_calibrated_block_then_the_limits(cal: Calibration) -> None:
    cp = cal.centralized_preview
    assert cp is not None
    ctrl = CentralizedPreviewController(cp, cal.limits, V)
    lti = cp.controller
    A, B, C, D = (np.array(m) for m in (lti.A, lti.B, lti.C, lti.D))
    x = np.zeros(len(A))
    prev = np.zeros(4)
    step = cal.limits.force_rate_max_N_s * lti.dt_s
    limited = 0
    for k in range(30):
        inp = inputs(k, road(k))
        v_meas = [a for w in inp.wheels for a in w.as_vector()] + [0.05, 0.0, 0.0, 0.04]
        hist_r = ctrl.state.hist_right[1:] + [road(k).z_fr_m]
        hist_l = ctrl.state.hist_left[1:] + [road(k).z_fl_m]
        v = np.concatenate([v_meas, np.array(ctrl.W) @ np.array(hist_r + hist_l)])
        u = C @ x + D @ v
        x = A @ x + B @ v
        want = np.clip(np.clip(u, prev - step, prev + step), -cal.limits.force_max_N,
                       cal.limits.force_max_N)
        limited += int(np.any(want != u))
        got = np.array(ctrl.step(inp, k * CYCLE))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        prev = got
    assert limited < 30  # the block's own output, not only the limiter, was compared


def test_force_and_rate_limits_hold(cal: Calibration) -> None:
    cp = cal.centralized_preview
    assert cp is not None
    tight = dataclasses.replace(cal.limits, force_max_N=50.0, force_rate_max_N_s=1000.0)
    ctrl = CentralizedPreviewController(cp, tight, V)
    last = (0.0,) * 4
    for k in range(40):
        f = ctrl.step(inputs(k, RoadPreview(0.05, -0.05, 0.0, 0.0)), k * CYCLE)
        assert max(abs(x) for x in f) <= 50.0
        assert max(abs(a - b) for a, b in zip(f, last, strict=True)) <= 1000.0 * 0.02 + 1e-9
        last = f


def test_reset_restarts_identically_and_a_stale_preview_is_held(cal: Calibration) -> None:
    cp = cal.centralized_preview
    assert cp is not None
    ctrl = CentralizedPreviewController(cp, cal.limits, V)
    first = [ctrl.step(inputs(k, road(k)), k * CYCLE) for k in range(20)]
    ctrl.reset()
    assert [ctrl.step(inputs(k, road(k)), k * CYCLE) for k in range(20)] == first
    ctrl.step(inputs(20, None), 20 * CYCLE)
    ctrl.step(inputs(21, RoadPreview(math.nan, 0.0, 0.0, 0.0)), 21 * CYCLE)
    assert ctrl.state.stale_previews == 2
    assert ctrl.state.hist_right[-1] == ctrl.state.hist_right[-3] == road(19).z_fr_m


def test_speed_limits(cal: Calibration) -> None:
    cp = cal.centralized_preview
    assert cp is not None
    with pytest.raises(ValueError, match="too low"):
        CentralizedPreviewController(cp, cal.limits, 0.5)
    with pytest.raises(ValueError, match="speed must be > 0"):
        CentralizedPreviewController(cp, cal.limits, 0.0)
    # at 120 km/h the rear road 0.16 s ahead is beyond what the sensor has seen
    fast = CentralizedPreviewController(cp, cal.limits, 120.0 / 3.6)
    assert fast.clamped_samples > 0
