"""Local layer (error compensation, determinism), the force limiter, centralized and
hierarchical controllers (zero in -> zero out, stability, reset). The local ECU's limits
(the gate) are tested in test_ecu_apps.py."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import pytest

from firmware_py.calibration import (
    Calibration,
    default_calibration_path,
    load_calibration,
)
from firmware_py.controllers.centralized import CentralInputs, CentralizedController
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.limits import limit_force
from firmware_py.signals import BodySensors, WheelSensors

DT = 0.02
DT_NS = 20_000_000
ZERO_WHEEL = WheelSensors(0.0, 0.0, 0.0, 0.0)
ZERO_BODY = BodySensors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def cal4() -> Calibration:
    return load_calibration(default_calibration_path("4wics"))


def calc() -> Calibration:
    return load_calibration(default_calibration_path("centralized"))


def local(wheel: int = 0, **changes: Any) -> LocalLayer:
    c = cal4()
    assert c.locals is not None
    lc = dataclasses.replace(c.locals[wheel], **changes) if changes else c.locals[wheel]
    return LocalLayer(lc)


def wheel_signal(k: int) -> WheelSensors:
    return WheelSensors(0.5 * math.sin(0.4 * k), 3.0 * math.sin(1.3 * k), 0.01 * math.cos(0.4 * k),
                        0.05 * math.sin(0.9 * k))


def test_limit_force_clips_magnitude_and_rate() -> None:
    step = 10000.0 * DT  # 10 kN/s: 200 N per 20 ms
    assert limit_force(150.0, 0.0, 3000.0, step) == (150.0, False)
    assert limit_force(5000.0, 0.0, 3000.0, step) == (pytest.approx(200.0), True)
    assert limit_force(-5000.0, 2900.0, 3000.0, step) == (pytest.approx(2700.0), True)
    assert limit_force(9000.0, 2950.0, 3000.0, step) == (3000.0, True)


def test_local_layer_returns_the_unlimited_request() -> None:
    """The local ECU's gate is the one limiter: the layer itself does not clip."""
    loc = local(0)
    forces = [loc.update(LocalInputs(1e4, 0.0, ZERO_WHEEL), k * DT_NS).force_N
              for k in range(10)]
    assert max(abs(f) for f in forces) > cal4().limits.force_max_N


# a step (c) gain to test the compensation with (the shipped design chose its own, 0 on
# the one cost: see design.calibrate.step_c_gain)
COMP_GAIN = 0.1


def test_persistent_positive_tracking_error_increases_the_force() -> None:
    with_comp = local(2, comp_gain=COMP_GAIN)
    without = local(2, comp_gain=0.0)
    target = 0.3  # m/s^2 above the measured sprung acceleration (0) every round
    diffs = []
    for k in range(40):
        a = with_comp.update(LocalInputs(target, 0.0, ZERO_WHEEL), k * DT_NS)
        b = without.update(LocalInputs(target, 0.0, ZERO_WHEEL), k * DT_NS)
        assert a.report.tracking_error_m_s2 == (0.0 if k == 0 else pytest.approx(target))
        diffs.append(a.force_N - b.force_N)
    assert diffs[0] == 0.0  # no error known in the first round
    assert all(d > 0.0 for d in diffs[1:])
    assert all(d2 >= d1 - 1e-9 for d1, d2 in zip(diffs[1:], diffs[2:], strict=False))
    lc = with_comp.cal
    steady = min(lc.comp_gain * lc.sprung_mass_kg * target / (1.0 - lc.comp_leak), lc.comp_max_N)
    assert diffs[-1] == pytest.approx(steady, rel=1e-3)


def test_negative_error_decreases_the_force() -> None:
    a, b = local(0, comp_gain=COMP_GAIN), local(0, comp_gain=0.0)
    for k in range(10):
        fa = a.update(LocalInputs(0.0, 0.0, WheelSensors(0.4, 0.0, 0.0, 0.0)), k * DT_NS)
        fb = b.update(LocalInputs(0.0, 0.0, WheelSensors(0.4, 0.0, 0.0, 0.0)), k * DT_NS)
    assert fa.force_N < fb.force_N


def test_local_reset_restores_initial_state_and_rerun_is_identical() -> None:
    loc = local(0)

    def snap() -> tuple:  # the law's explicit state (a portable class, not a dataclass)
        return (loc.state.x, loc.state.compensation_N, loc.state.last_target)

    initial = snap()

    def run() -> list:
        return [loc.update(LocalInputs(0.2 * math.cos(0.2 * k), 0.0, wheel_signal(k)),
                           k * DT_NS) for k in range(80)]

    first = run()
    assert snap() != initial
    loc.reset()
    assert snap() == initial
    assert run() == first
    assert any(o.force_N != 0.0 for o in first)


def test_local_refuses_non_finite_input() -> None:
    with pytest.raises(ValueError, match="not finite"):
        local(0).update(LocalInputs(math.nan, 0.0, ZERO_WHEEL), 0)


def test_centralized_zero_input_gives_zero_output() -> None:
    c = calc()
    assert c.centralized is not None
    ctrl = CentralizedController(c.centralized, c.limits)
    for k in range(20):
        assert ctrl.update(CentralInputs((ZERO_WHEEL,) * 4, ZERO_BODY), k * DT_NS) == (0.0,) * 4
    assert all(v == 0.0 for v in ctrl.state.x)


def test_centralized_design_closed_loop_is_stable() -> None:
    data = json.loads(default_calibration_path("centralized").read_text())
    assert 0.0 < data["closed_loop_spectral_radius"] < 1.0


def test_centralized_reset_and_rerun_are_identical() -> None:
    c = calc()
    assert c.centralized is not None
    ctrl = CentralizedController(c.centralized, c.limits)

    def run() -> list:
        return [ctrl.update(CentralInputs((wheel_signal(k),) * 4,
                                          BodySensors(0.1 * math.sin(k), 0.0, 0.2, 0.0, 0.0, 0.0)),
                            k * DT_NS) for k in range(50)]

    a = run()
    ctrl.reset()
    assert run() == a
    assert any(f != 0.0 for out in a for f in out)
