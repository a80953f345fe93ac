"""The DBC contract: names, layout rules, ranges from the project brief, bus load."""

from __future__ import annotations

import cantools
import pytest

from firmware_py.comm import codec
from firmware_py.comm.busload import CONFIGURATIONS, bus_load, worst_case_frame_bits

WHEELS = ("FR", "FL", "RR", "RL")
DB = cantools.database.load_file(str(codec.DBC_PATH), strict=True)

# Expected signals per message (names from the brief), with the range each must cover.
EXPECTED: dict[str, dict[str, tuple[float, float] | None]] = {
    "CenterTargetsZ": {f"AccZ_{w}": (-20, 20) for w in WHEELS},
    "CenterTargetsY": {f"AccY_{w}": (-10, 10) for w in WHEELS},
    "BodyImu1": {"AccZ": None, "AccY": None, "DriverAccZ": None},
    "BodyImu2": {"PitchAcc": None, "RollAcc": None, "YawAcc": None},
    "BodyPreview": {
        "RoadZ_FR": (-0.2, 0.2),
        "RoadZ_FL": (-0.2, 0.2),
        "RoadY_FR": None,
        "RoadY_FL": None,
    },
}
# Messages that carry the control cycle index (mod 16) for pairing across frames.
CYCLE_INDEXED = ("CenterTargetsZ", "CenterTargetsY", "BodyImu1", "BodyImu2", "BodyPreview",
                 *(f"{p}_{w}" for p in ("WheelSensor", "LocalCmd", "CentralCmd", "WheelStatus",
                                        "LocalReport") for w in WHEELS))
for w in WHEELS:
    EXPECTED[f"WheelSensor_{w}"] = {
        "SprungAcc": None,
        "UnsprungAcc": (-100, 100),
        "SuspDefl": (-0.15, 0.15),
        "SuspDeflRate": (-3, 3),
        "SprungAccY": (-5, 5),
    }
    EXPECTED[f"LocalCmd_{w}"] = {
        "ForceCmd": (-5000, 5000),
        "TargetCounter": None,
        "SensorCounter": None,
        "Mode": None,
    }
    EXPECTED[f"CentralCmd_{w}"] = {"ForceCmd": (-5000, 5000), "SensorCounter": None, "Mode": None}
    EXPECTED[f"WheelStatus_{w}"] = {
        "AppliedForce": (-5000, 5000),
        "CmdCounter": None,
        "Faults": None,
    }
    EXPECTED[f"LocalReport_{w}"] = {
        "ActualAccZ": None,
        "ActualAccY": None,
        "TrackingError": None,
        "TargetCounter": None,
    }
SENDERS = [
    "CENTER",
    *(f"LOCAL_{w}" for w in WHEELS),
    *(f"WHEEL_{w}" for w in WHEELS),
    "BODY",
    "CENTRAL",
]
for name in CYCLE_INDEXED:
    EXPECTED[name]["CycleIndex"] = (0, 15)
for node in SENDERS:
    EXPECTED[f"Status_{node}"] = {
        "State": None,
        "ComputeTimeUs": None,
        "DeadlineMisses": None,
        "Faults": None,
    }


def _raw_span(sig: cantools.database.can.Signal) -> tuple[float, float]:
    lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    return lo * sig.scale + sig.offset, hi * sig.scale + sig.offset


def test_nodes() -> None:
    assert {n.name for n in DB.nodes} == set(SENDERS) | {"LOGGER"}


def test_message_set_and_signals() -> None:
    assert {m.name for m in DB.messages} == set(EXPECTED)
    for m in DB.messages:
        names = {s.name for s in m.signals}
        assert names == set(EXPECTED[m.name]) | {"CRC", "AliveCounter"}, m.name


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
def test_message_rules(msg: cantools.database.can.Message) -> None:
    assert msg.length == 8 and not msg.is_extended_frame and msg.frame_id <= 0x7FF
    assert msg.cycle_time in (20, 500)
    assert msg.comment
    assert "LOGGER" in msg.receivers and "LOGGER" not in msg.senders
    assert len(msg.senders) == 1
    assert msg.get_signal_by_name("AliveCounter").length == 4
    crc = msg.get_signal_by_name("CRC")
    assert crc.length == 8 and crc.start % 8 == 0
    used = 0
    for sig in msg.signals:
        assert sig.comment, f"{msg.name}.{sig.name} needs a comment"
        assert sig.minimum is not None and sig.maximum is not None
        lo, hi = _raw_span(sig)
        # min/max must be representable, else values in range could not be encoded.
        assert lo <= sig.minimum < sig.maximum <= hi + 1e-9, f"{msg.name}.{sig.name}"
        want = EXPECTED[msg.name].get(sig.name)
        if want is not None:
            assert sig.minimum <= want[0] and sig.maximum >= want[1], f"{msg.name}.{sig.name}"
        if sig.scale != 1:
            assert sig.unit, f"{msg.name}.{sig.name} needs a unit"
        bits = set(range(sig.start, sig.start + sig.length))
        mask = sum(1 << b for b in bits)
        assert used & mask == 0, f"{msg.name}.{sig.name} overlaps"
        used |= mask
    assert used < 1 << 64


def test_cycle_times_and_priorities() -> None:
    by = {m.name: m for m in DB.messages}
    status_ids = [m.frame_id for m in DB.messages if m.name.startswith("Status_")]
    control_ids = [m.frame_id for m in DB.messages if not m.name.startswith("Status_")]
    assert max(control_ids) < min(status_ids)
    for m in DB.messages:
        assert m.cycle_time == (500 if m.name.startswith("Status_") else 20)
    # Actuator commands win arbitration over the rest of the control traffic.
    cmd = [m.frame_id for m in DB.messages if "Cmd_" in m.name]
    assert max(cmd) < min(
        by["CenterTargetsZ"].frame_id, by["WheelSensor_FR"].frame_id, by["BodyImu1"].frame_id
    )


def test_senders_receivers_per_wheel() -> None:
    by = {m.name: m for m in DB.messages}
    for w in WHEELS:
        assert by[f"LocalCmd_{w}"].senders == [f"LOCAL_{w}"]
        assert f"WHEEL_{w}" in by[f"LocalCmd_{w}"].receivers
        assert by[f"CentralCmd_{w}"].senders == ["CENTRAL"]
        assert {f"LOCAL_{w}", "CENTRAL"} <= by[f"WheelSensor_{w}"].receivers
        assert {f"LOCAL_{w}", "CENTRAL"} <= by[f"WheelStatus_{w}"].receivers
        assert "CENTER" in by[f"LocalReport_{w}"].receivers
        assert f"LOCAL_{w}" in by["CenterTargetsZ"].receivers
    assert "CENTER" in by["BodyPreview"].receivers
    for node in SENDERS:
        assert by[f"Status_{node}"].senders == [node]


def test_force_resolution_and_enums() -> None:
    for m in DB.messages:
        for s in m.signals:
            if s.name in ("ForceCmd", "AppliedForce"):
                assert s.scale <= 0.5 and s.unit == "N"
            if s.name == "Mode":
                assert dict(s.choices) == {v.value: v.name for v in codec.Mode}
            if s.name == "State":
                assert dict(s.choices) == {v.value: v.name for v in codec.NodeState}


def test_e2e_data_ids_unique_and_documented_rule() -> None:
    ids = [m.dbc.attributes["E2EDataID"].value for m in DB.messages]
    assert len(set(ids)) == len(ids)
    for m in DB.messages:
        assert m.dbc.attributes["E2EDataID"].value == 0x4000 | m.frame_id


def test_frame_bits_formula() -> None:
    # Design notes: 111 bits unstuffed for 8 bytes incl. intermission, 135 worst case.
    assert worst_case_frame_bits(8) == 135
    assert worst_case_frame_bits(0) == 47 + 8
    with pytest.raises(ValueError):
        worst_case_frame_bits(9)


def test_bus_load_per_configuration() -> None:
    # Independent count from the brief: 20 ms frames and 500 ms status frames.
    def expected(n20: int, n500: int) -> float:
        return 135 * (n20 * 50 + n500 * 2) / 500_000

    four = bus_load("4wics")
    central = bus_load("centralized")
    every = bus_load("all")
    assert four.load == pytest.approx(expected(21, 10))
    assert central.load == pytest.approx(expected(15, 6))
    assert every.load == pytest.approx(expected(25, 11))
    assert four.load < 0.30 and central.load < 0.30
    assert not any(n.startswith("CentralCmd") for n in four.messages)
    assert not any(
        n.startswith(("LocalCmd", "LocalReport", "CenterTargets", "Status_LOCAL"))
        for n in central.messages
    )
    assert set(CONFIGURATIONS) == {"4wics", "centralized", "all"}
    with pytest.raises(ValueError):
        bus_load("nope")
