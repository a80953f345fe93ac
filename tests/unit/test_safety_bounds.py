"""The safety code's configuration bounds, counters and bands, value by value (the
mutation test of README "Testing the safety code" asks for each of them)."""

from __future__ import annotations

import pytest

from firmware_py.comm.auth import database_auth
from firmware_py.comm.codec import Decoded, Decoder, DecodeStatus, Encoder, Mode, get_database
from firmware_py.comm.freshness import FreshnessConfig, MessageHealth
from firmware_py.comm.keys import development_keys
from firmware_py.comm.safety import LocalGateConfig, LocalSafetyGate, WheelGuard
from firmware_py.comm.secoc import field_value

MS = 1_000_000


def test_freshness_config_bounds() -> None:
    FreshnessConfig(missed_cycles=1, jitter_margin_cycles=0.999, max_consecutive_bad=1)
    for kw, msg in (({"missed_cycles": 0}, "^missed_cycles must be >= 1, got 0$"),
                    ({"jitter_margin_cycles": 1.0},
                     r"^jitter_margin_cycles must be in \[0, 1\), got 1.0$"),
                    ({"jitter_margin_cycles": -0.1}, "jitter_margin_cycles"),
                    ({"max_consecutive_bad": 0}, "^max_consecutive_bad must be >= 1, got 0$")):
        with pytest.raises(ValueError, match=msg):
            FreshnessConfig(**kw)  # type: ignore[arg-type]
    assert FreshnessConfig().timeout_ns(20 * MS) == 65 * MS


def test_message_health_counts_every_outcome() -> None:
    MessageHealth("x", 1, FreshnessConfig())
    with pytest.raises(ValueError, match="^x: cycle time must be > 0 ns, got 0$"):
        MessageHealth("x", 0, FreshnessConfig())
    h = MessageHealth.for_message("LocalCmd_FR")
    assert (h.name, h.cycle_time_ns, h.timeout_ns) == ("LocalCmd_FR", 20 * MS, 65 * MS)
    assert h.last_status is None and h.value("ForceCmd", 7.0) == 7.0 and h.stale(0)
    assert h.value("ForceCmd") == 0.0  # the default before any frame
    statuses = [DecodeStatus.BAD_CRC, DecodeStatus.BAD_DLC, DecodeStatus.OUT_OF_RANGE,
                DecodeStatus.REPEATED, DecodeStatus.BAD_MAC] * 2
    for i, st in enumerate(statuses):
        h.update(Decoded("LocalCmd_FR", 0x80, st), i)
        assert h.last_status is st and h.consecutive_bad == i + 1
    assert (h.crc_failures, h.dlc_errors, h.range_errors, h.counter_jumps,
            h.mac_failures, h.good_frames) == (2, 2, 2, 2, 2, 0)
    good = Decoded("LocalCmd_FR", 0x80, DecodeStatus.SKIPPED, {"ForceCmd": 12.5}, 3, 4)
    h.update(good, 99)
    h.update(good, 100)
    assert (h.good_frames, h.counter_jumps, h.lost_frames, h.consecutive_bad) == (2, 4, 8, 0)
    assert h.value("ForceCmd") == 12.5 and h.last_good_ns == 100 and h.valid(100 + 65 * MS)
    assert not h.valid(100 + 65 * MS + 1)
    h.reset()
    assert (h.good_frames, h.crc_failures, h.mac_failures, h.last_status) == (0, 0, 0, None)


def test_local_gate_config_bounds() -> None:
    LocalGateConfig(hold_time_ns=0, decay_time_ns=1, force_limit_N=0.5,
                    force_rate_limit_N_per_s=0.5, nominal_cycle_ns=1)
    for kw, msg in (({"hold_time_ns": -1}, "^hold_time_ns must be >= 0 and decay_time_ns > 0$"),
                    ({"decay_time_ns": 0}, "^hold_time_ns must be >= 0 and decay_time_ns > 0$"),
                    ({"force_limit_N": 0.0},
                     "^force_limit_N and force_rate_limit_N_per_s must be > 0$"),
                    ({"force_rate_limit_N_per_s": 0.0}, "force_rate_limit_N_per_s"),
                    ({"nominal_cycle_ns": 0}, "^nominal_cycle_ns must be > 0$")):
        with pytest.raises(ValueError, match=msg):
            LocalGateConfig(**kw)  # type: ignore[arg-type]
    gate = LocalSafetyGate()
    gate.update(True, True, 10.0, 5 * MS)
    with pytest.raises(ValueError, match=f"^time went backwards: {4 * MS} < {5 * MS} ns$"):
        gate.update(True, True, 10.0, 4 * MS)


def test_wheel_guard_bands_and_rate_time() -> None:
    g = WheelGuard(3000.0, 10_000.0, 20 * MS, 65 * MS, 3)
    assert g.allowed(Mode.PASSIVE) == (0.0, 0.0)
    assert g.allowed(Mode.ACTIVE) == g.allowed(Mode.HOLD) == (-3000.0, 3000.0)
    for f, band in ((-500.0, (-500.0, 0.0)), (500.0, (0.0, 500.0)), (0.5, (0.0, 0.5)),
                    (0.0, (0.0, 0.0))):
        g.force_N = f
        assert g.allowed(Mode.DECAY) == band
    g = WheelGuard(3000.0, 10_000.0, 20 * MS, 65 * MS, 3)
    g.sensor(0, 0, 100 * MS)
    g.command(100.0, Mode.ACTIVE, 0, 0, 100 * MS)
    g.sensor(1, 1, 130 * MS)  # 30 ms later: 300 N at 10 kN/s
    assert g.command(1000.0, Mode.ACTIVE, 1, 1, 130 * MS)[1] == pytest.approx(400.0)


def test_auth_layer_edges() -> None:
    db = get_database()
    plans = database_auth(db)
    tz = plans[db.spec("CenterTargetsZ").frame_id]
    assert field_value(tz.entry, bytes([0xFF] * 20)) == 15  # only its 4 bits
    assert field_value(tz.entry, bytes(7) + bytes([0x3F]) + bytes(12)) == 3
    spoof = Encoder().encode("LocalCmd_FR", {"ForceCmd": 1.0, "TargetCounter": 0,
                                             "SensorCounter": 0, "Mode": 0, "CycleIndex": 0,
                                             "Mac": 0})
    # without keys nothing is judged, whatever nodes are named
    assert Decoder(nodes=("WHEEL_FR",)).decode(*spoof).ok
    # with keys and no nodes named: the receivers the key ring holds keys for
    wheel = Decoder(keys=development_keys().for_nodes(("WHEEL_FR",)))
    wheel.auth.freshness.trips["WHEEL_FR"] = 1
    wheel.auth.freshness.observe(0)
    assert wheel.decode(*spoof).status is DecodeStatus.BAD_MAC
    # an encoder without keys that knows the cycle: zero MAC bytes, not an error
    enc = Encoder()
    enc.auth.freshness.observe(16)
    fid, data = enc.encode("LocalCmd_FR", {"ForceCmd": 1.0, "TargetCounter": 0,
                                           "SensorCounter": 0, "Mode": 0, "CycleIndex": 0,
                                           "Mac": 5})
    assert data[8:12] == bytes(4)
