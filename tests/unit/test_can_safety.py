"""Safety gate state machines in isolation: decay envelope, limits, bad input, wheel gate.

The behaviour of the ECUs that use them (lost target, stale sensor, garbage, wheel
timeout) is tested on the ECU classes in test_ecu_apps.py."""

from __future__ import annotations

import math

import pytest

from firmware_py.comm import codec
from firmware_py.comm.codec import Decoder, Encoder, Mode, WheelFault
from firmware_py.comm.freshness import MessageHealth
from firmware_py.comm.safety import (
    DecayShape,
    LocalGateConfig,
    LocalSafetyGate,
    WheelSafetyGate,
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


def test_wheel_gate_zero_within_three_cycles_of_loss() -> None:
    enc, dec = Encoder("LOCAL_RR"), Decoder()
    health = MessageHealth.for_message("LocalCmd_RR")
    gate = WheelSafetyGate()
    assert gate.update(health, 0).passive  # nothing received yet
    last = 0
    for k in range(5):
        last = k * CYCLE
        health.update(dec.decode(*_cmd(enc, 800.0)), last)
        out = gate.update(health, last + MS)
        assert out.force_N == pytest.approx(800.0) and not out.passive and out.faults == 0
    assert out.cmd_counter == 4
    first_missing = last + CYCLE
    # Still applied while only one or two frames are missing.
    assert gate.update(health, last + 2 * CYCLE).force_N == pytest.approx(800.0)
    # Zero force at the latest 3 cycles after the first missing command.
    out = gate.update(health, first_missing + 3 * CYCLE)
    assert out.force_N == 0.0 and out.passive and out.faults & WheelFault.COMMAND_TIMEOUT


def test_wheel_gate_invalid_and_passive_commands() -> None:
    enc, dec = Encoder("LOCAL_RR"), Decoder()
    health = MessageHealth.for_message("LocalCmd_RR")
    gate = WheelSafetyGate()
    health.update(dec.decode(*_cmd(enc, 500.0)), 0)
    fid, data = _cmd(enc, 500.0)
    for k in range(3):  # three corrupted frames in a row -> invalid before the timeout
        health.update(dec.decode(fid, bytes([data[0] ^ 0x55]) + data[1:]), (k + 1) * MS)
    out = gate.update(health, 4 * MS)
    assert out.passive and out.force_N == 0.0 and out.faults & WheelFault.CRC_ERROR
    health.update(dec.decode(*_cmd(enc, 500.0, Mode.PASSIVE)), 5 * MS)
    assert gate.update(health, 6 * MS).force_N == 0.0
    health.update(dec.decode(*_cmd(enc, 500.0, Mode.DECAY)), 7 * MS)
    assert gate.update(health, 8 * MS).force_N == pytest.approx(500.0)


def test_center_missing_report_bits() -> None:
    assert missing_report_faults([True, True, True, True]) == 0
    assert missing_report_faults([False, True, True, False]) == 0b1001
    with pytest.raises(ValueError):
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
