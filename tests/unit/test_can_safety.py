"""Safety gate state machines in isolation: decay envelope, limits, bad input, wheel gate.

The behaviour of the ECUs that use them (lost target, stale sensor, garbage, wheel
timeout) is tested on the ECU classes in test_ecu_apps.py."""

from __future__ import annotations

import math

import pytest

from firmware_py.comm import codec
from firmware_py.comm.codec import Decoder, Encoder, Mode
from firmware_py.comm.freshness import MessageHealth
from firmware_py.comm.safety import (
    APPLIED,
    CLAMPED,
    REJECTED,
    DecayShape,
    LocalGateConfig,
    LocalSafetyGate,
    WheelGuard,
    center_report_faults,
    missing_report_faults,
)

MS = 1_000_000
CYCLE = 20 * MS
WIDE = dict(force_limit_N=5000.0, force_rate_limit_N_per_s=1e9)


def test_active_passes_request_within_limits() -> None:
    gate = LocalSafetyGate(LocalGateConfig(**WIDE))
    out = gate.update(True, True, 1200.0, 0)
    assert out.mode is Mode.ACTIVE and out.force_N == 1200.0 and not out.limited
    out = gate.update(True, True, 9000.0, CYCLE)
    assert out.force_N == 5000.0 and out.limited
    out = gate.update(True, True, -9000.0, 2 * CYCLE)
    assert out.force_N == -5000.0


def test_rate_limit() -> None:
    gate = LocalSafetyGate(LocalGateConfig(force_limit_N=5000.0, force_rate_limit_N_per_s=10_000.0))
    # 10 kN/s over 20 ms = 200 N per cycle.
    forces = [gate.update(True, True, 1000.0, k * CYCLE).force_N for k in range(7)]
    assert forces[:5] == pytest.approx([200.0, 400.0, 600.0, 800.0, 1000.0])
    assert forces[6] == 1000.0
    out = gate.update(True, True, 1000.0, 6 * CYCLE + 5 * MS)  # dt 5 ms
    assert out.force_N == 1000.0
    out = gate.update(True, True, 0.0, 6 * CYCLE + 10 * MS)
    assert out.force_N == pytest.approx(950.0) and out.limited


def test_exponential_decay() -> None:
    cfg = LocalGateConfig(
        hold_time_ns=0, decay_time_ns=200 * MS, decay_shape=DecayShape.EXPONENTIAL, **WIDE
    )
    gate = LocalSafetyGate(cfg)
    gate.update(True, True, 1000.0, 0)
    gate.update(False, True, 1000.0, CYCLE)  # loss starts, DECAY at t=0 of decay
    out = gate.update(False, True, 1000.0, CYCLE + 40 * MS)
    assert out.mode is Mode.DECAY
    assert out.force_N == pytest.approx(1000.0 * math.exp(-5 * 40 / 200))
    assert gate.update(False, True, 1000.0, CYCLE + 200 * MS).mode is Mode.PASSIVE


def test_stale_sensor_is_passive_immediately() -> None:
    gate = LocalSafetyGate(LocalGateConfig(force_limit_N=5000.0, force_rate_limit_N_per_s=1000.0))
    gate.force_N = 0.0
    for k in range(50):
        gate.update(True, True, 3000.0, k * CYCLE)
    assert gate.force_N == pytest.approx(1000.0)
    out = gate.update(True, False, 3000.0, 50 * CYCLE)
    assert out.mode is Mode.PASSIVE and out.force_N == 0.0  # no rate limit on the way down
    # Recovery ramps from zero with the rate limit.
    assert gate.update(True, True, 3000.0, 51 * CYCLE).force_N == pytest.approx(20.0)


def test_gate_rejects_bad_input() -> None:
    gate = LocalSafetyGate()
    gate.update(True, True, 0.0, 10 * MS)
    with pytest.raises(ValueError):
        gate.update(True, True, 0.0, 5 * MS)
    out = gate.update(True, True, math.nan, 20 * MS)
    assert out.force_N == 0.0 and out.limited
    with pytest.raises(ValueError):
        LocalGateConfig(decay_time_ns=0)
    with pytest.raises(ValueError):
        LocalGateConfig(force_limit_N=-1.0)


def _cmd(enc: Encoder, force: float, mode: Mode = Mode.ACTIVE) -> tuple[int, bytes]:
    return enc.encode(
        "LocalCmd_RR",
        {"ForceCmd": force, "TargetCounter": 1, "SensorCounter": 2, "Mode": int(mode),
         "CycleIndex": 0},
    )


def _guard(rate: float = 200_000.0) -> WheelGuard:
    return WheelGuard(3000.0, rate, CYCLE, 65 * MS, 3)


def test_wheel_guard_applies_only_commands_answering_its_latest_sensor_frame() -> None:
    g = _guard()
    assert g.command(500.0, Mode.ACTIVE, 0, 0, 0) == (REJECTED, 0.0)  # no sensor frame yet
    g.sensor(5, 9, 0)
    assert g.command(500.0, Mode.ACTIVE, 4, 9, MS) == (REJECTED, 0.0)  # older cycle
    assert g.command(500.0, Mode.ACTIVE, 5, 8, MS) == (REJECTED, 0.0)  # other sensor frame
    assert g.command(math.nan, Mode.ACTIVE, 5, 9, MS) == (REJECTED, 0.0)
    assert g.command(500.0, Mode.ACTIVE, 5, 9, MS) == (APPLIED, 500.0)
    assert g.command(700.0, Mode.ACTIVE, 5, 9, 2 * MS) == (REJECTED, 500.0)  # answered
    g.sensor(6, 10, CYCLE)
    assert g.command(700.0, Mode.ACTIVE, 6, 10, CYCLE + MS) == (APPLIED, 700.0)


def test_wheel_guard_clamps_force_rate_and_mode() -> None:
    g = _guard(rate=10_000.0)  # 200 N per 20 ms cycle
    g.sensor(0, 0, 0)
    assert g.command(4321.0, Mode.ACTIVE, 0, 0, 0) == (CLAMPED, 200.0)  # first: nominal dt
    g.sensor(1, 1, 2 * CYCLE)  # a sensor frame was lost: dt 40 ms
    assert g.command(4321.0, Mode.ACTIVE, 1, 1, 2 * CYCLE) == (CLAMPED, 600.0)
    g = _guard()
    for k, (want, mode) in enumerate([(4321.0, Mode.ACTIVE), (-5000.0, Mode.HOLD)]):
        g.sensor(k, k, k * 10 * CYCLE)
        assert g.command(want, mode, k, k, k * 10 * CYCLE)[1] == math.copysign(3000.0, want)
    g.sensor(2, 2, 21 * CYCLE)
    assert g.command(-1000.0, Mode.DECAY, 2, 2, 21 * CYCLE) == (APPLIED, -1000.0)
    g.sensor(3, 3, 22 * CYCLE)  # a decay never grows, nor changes sign
    assert g.command(-1500.0, Mode.DECAY, 3, 3, 22 * CYCLE) == (CLAMPED, -1000.0)
    g.sensor(4, 4, 23 * CYCLE)
    assert g.command(200.0, Mode.DECAY, 4, 4, 23 * CYCLE) == (CLAMPED, 0.0)
    for f0 in (2500.0, -2500.0):
        g = _guard(rate=1.0)
        g.sensor(0, 0, 0)
        g.force_N = f0
        assert g.command(f0, Mode.PASSIVE, 0, 0, 0) == (CLAMPED, 0.0)  # at once, not rate


def test_wheel_guard_zero_within_three_cycles_of_loss_or_three_bad_frames() -> None:
    g = _guard()
    last = 0
    for k in range(5):
        last = k * CYCLE
        g.sensor(k, k, last)
        assert g.command(800.0, Mode.ACTIVE, k, k, last + MS)[1] == 800.0
        assert not g.tick(last + MS)
    first_missing = last + CYCLE
    assert g.stale_at_ns() == last + MS + 65 * MS + 1
    assert not g.tick(last + 2 * CYCLE) and g.force_N == 800.0  # one or two missing
    assert g.tick(first_missing + 3 * CYCLE) and g.force_N == 0.0
    g.sensor(9, 9, 9 * CYCLE)
    g.command(800.0, Mode.ACTIVE, 9, 9, 9 * CYCLE)
    g.bad_frame()
    g.bad_frame()
    assert not g.tick(9 * CYCLE + MS) and g.force_N == 800.0  # two bad frames: still valid
    g.bad_frame()  # the third in a row: invalid before the timeout
    assert g.tick(9 * CYCLE + MS) and g.force_N == 0.0
    assert g.stale_at_ns() is None  # no force: nothing to go stale
    g.sensor(10, 10, 10 * CYCLE)
    assert g.command(0.0, Mode.PASSIVE, 10, 10, 10 * CYCLE) == (APPLIED, 0.0)
    assert g.stale_at_ns() is None and g.accepted_ns == 10 * CYCLE
    args = (3000.0, 1.0, CYCLE, 65 * MS, 3)
    for i in range(len(args)):  # every limit must be positive
        bad = list(args)
        bad[i] = 0
        with pytest.raises(ValueError, match="^wheel limits, cycle, timeout and max_bad must "
                                             "be > 0$"):
            WheelGuard(*bad)
    assert WheelGuard(1.0, 1.0, 1, 1, 1).max_bad == 1  # the smallest positive values


def test_center_missing_report_bits() -> None:
    assert missing_report_faults([True, True, True, True]) == 0
    assert missing_report_faults([False, True, True, False]) == 0b1001
    with pytest.raises(ValueError, match=r"need 4 report flags \(FR, FL, RR, RL\), got 1"):
        missing_report_faults([True])
    dec = Decoder()
    reports = [MessageHealth.for_message(f"LocalReport_{w}") for w in ("FR", "FL", "RR", "RL")]
    for w, h in zip(("FR", "FL", "RR", "RL"), reports, strict=True):
        if w != "RR":
            name = f"LocalReport_{w}"
            h.update(
                dec.decode(*Encoder(f"LOCAL_{w}").encode(name, codec.example_signals(name))), 0
            )
    assert center_report_faults(reports, 10 * MS) == 0b0100
    assert center_report_faults(reports, 1000 * MS) == 0b1111
