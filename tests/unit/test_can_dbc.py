"""The DBC contract: names, layout rules, ranges from the project brief, bus load."""

from __future__ import annotations

import cantools
import pytest

from firmware_py.comm import codec
from firmware_py.comm.busload import (
    CONFIGURATIONS,
    bus_load,
    data_bitrate_bps,
    fd_frame_bits,
    worst_case_frame_bits,
)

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
    EXPECTED[f"LocalCmd_{w}"]["Mac"] = None
    EXPECTED[f"CentralCmd_{w}"] = {"ForceCmd": (-5000, 5000), "SensorCounter": None, "Mode": None,
                                   "Mac": None}
    EXPECTED[f"WheelSensor_{w}"].update({"CycleCount": None, "Mac_LOCAL": None,
                                         "Mac_CENTRAL": None})
    EXPECTED[f"TripSync_WHEEL_{w}"] = {"TripCounter": None, "Mac_LOCAL": None,
                                      "Mac_CENTRAL": None}
    EXPECTED[f"WheelStatus_{w}"] = {
        "AppliedForce": (-5000, 5000),
        "CmdCounter": None,
        "Faults": None,
        "MacRejects": None,
        "CmdRejects": None,
        "LimitedCmds": None,
        "SpoofedSensor": None,
    }
    EXPECTED[f"LocalReport_{w}"] = {
        "ActualAccZ": None,
        "ActualAccY": None,
        "TrackingError": None,
        "TargetCounter": None,
    }
for name in ("CenterTargetsZ", "CenterTargetsY"):
    EXPECTED[name].update({f"Mac_{w}": None for w in WHEELS})
EXPECTED["BodyPreview"].update({"CycleCount": None, "Mac_CENTER": None, "Mac_CENTRAL": None})
EXPECTED["TripSync_BODY"] = {"TripCounter": None, "Mac_CENTER": None, "Mac_CENTRAL": None,
                             **{f"Mac_{w}": None for w in WHEELS}}
# CAN FD frames (more than 8 bytes): the contract's lengths
FD_LENGTH = {**{f"{p}_{w}": 12 for p in ("LocalCmd", "CentralCmd") for w in WHEELS},
             **{f"WheelSensor_{w}": 20 for w in WHEELS},
             **{f"TripSync_WHEEL_{w}": 16 for w in WHEELS}, "TripSync_BODY": 32,
             "CenterTargetsZ": 20, "CenterTargetsY": 20, "BodyPreview": 20}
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
    if node.startswith("WHEEL_"):
        EXPECTED[f"Status_{node}"]["SpoofedSensors"] = None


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
    assert msg.length == FD_LENGTH.get(msg.name, 8)
    assert msg.is_fd == (msg.length > 8)
    assert not msg.is_extended_frame and msg.frame_id <= 0x7FF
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
    assert used < 1 << (8 * msg.length)


def test_macs_per_receiving_node_and_freshness_counts() -> None:
    by = {m.name: m for m in DB.messages}
    for w in WHEELS:
        for name in (f"LocalCmd_{w}", f"CentralCmd_{w}"):
            mac = by[name].get_signal_by_name("Mac")
            assert (mac.start, mac.length) == (64, 32)
            assert mac.dbc.attributes["SecOCReceiver"].value == f"WHEEL_{w}"
    for name in ("CenterTargetsZ", "CenterTargetsY"):
        for i, w in enumerate(WHEELS):  # one 24-bit MAC per receiving local (pair keys)
            mac = by[name].get_signal_by_name(f"Mac_{w}")
            assert (mac.start, mac.length) == (64 + 24 * i, 24)
            assert mac.dbc.attributes["SecOCReceiver"].value == f"LOCAL_{w}"
    for name in ("BodyPreview", *(f"WheelSensor_{w}" for w in WHEELS)):
        cc = by[name].get_signal_by_name("CycleCount")
        assert (cc.start, cc.length, cc.is_signed) == (64, 32, False)
        # the freshness sources' frames are authenticated to every receiver (no oracle)
        macs = {s.dbc.attributes["SecOCReceiver"].value for s in by[name].signals
                if "SecOCReceiver" in s.dbc.attributes}
        assert macs == set(by[name].receivers) - {"LOGGER"}, name
    for source in ("BODY", *(f"WHEEL_{w}" for w in WHEELS)):
        sync = by[f"TripSync_{source}"]
        assert sync.senders == [source] and sync.cycle_time == 500
        trip = sync.get_signal_by_name("TripCounter")
        assert (trip.length, trip.is_signed) == (32, False)
        macs = {s.dbc.attributes["SecOCReceiver"].value for s in sync.signals
                if "SecOCReceiver" in s.dbc.attributes}
        assert macs == set(sync.receivers) - {"LOGGER"}

def test_cycle_times_and_priorities() -> None:
    by = {m.name: m for m in DB.messages}
    status_ids = [m.frame_id for m in DB.messages if m.name.startswith("Status_")]
    control_ids = [m.frame_id for m in DB.messages if not m.name.startswith("Status_")]
    assert max(control_ids) < min(status_ids)
    for m in DB.messages:
        assert m.cycle_time == (500 if m.name.startswith(("Status_", "TripSync_")) else 20)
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
    # CAN FD, counted by hand: 17 arbitration + 4 stuff + 12 tail bits at the nominal
    # rate; ESI+DLC 5, data, dynamic stuff (one per 4 bits over SOF..data minus the 4
    # above), stuff count 4, CRC-17/21 with 6/7 fixed stuff bits, CRC delimiter 1
    assert fd_frame_bits(12) == (33, 5 + 96 + (117 // 4 - 4) + 4 + 17 + 6 + 1)
    assert fd_frame_bits(20) == (33, 5 + 160 + (181 // 4 - 4) + 4 + 21 + 7 + 1)
    with pytest.raises(ValueError):
        fd_frame_bits(10)
    assert DB.dbc.attributes["BusType"].value == "CAN FD"
    assert data_bitrate_bps(codec.get_database()) == 2_000_000


def test_bus_load_per_configuration() -> None:
    # Independent count: 20 ms frames (classic 8-byte, FD 12- and 20-byte) and 500 ms
    # status (classic) and TripSync frames (FD 16-byte of a wheel, 32-byte of the body);
    # classic 135 bits at 500 kbit/s, FD 33 bits there plus the data phase at 2 Mbit/s
    # (154 bits for 12 bytes, 194 for 16, 239 for 20, 359 for 32)
    classic = 135 / 500e3
    fd = {n: 33 / 500e3 + b / 2e6 for n, b in ((12, 154), (16, 194), (20, 239), (32, 359))}

    def expected(n8: int, n12: int, n20: int, n500: int, syncs: int) -> float:
        return (50 * (n8 * classic + n12 * fd[12] + n20 * fd[20]) + 2 * n500 * classic
                + 2 * (4 * fd[16] + fd[32]) * syncs)

    four = bus_load("4wics")
    central = bus_load("centralized")
    every = bus_load("all")
    # 4WICS: LocalCmd x4 FD12; WheelSensor x4, BodyPreview, CenterTargetsZ/Y FD20;
    # WheelStatus, LocalReport x4 and BodyImu1/2 classic; the five TripSync frames
    assert four.load == pytest.approx(expected(10, 4, 7, 10, 1))
    assert central.load == pytest.approx(expected(6, 4, 5, 6, 1))
    assert every.load == pytest.approx(expected(10, 8, 7, 11, 1))
    assert four.load < 0.30 and central.load < 0.30
    assert not any(n.startswith("CentralCmd") for n in four.messages)
    assert not any(
        n.startswith(("LocalCmd", "LocalReport", "CenterTargets", "Status_LOCAL"))
        for n in central.messages
    )
    assert set(CONFIGURATIONS) == {"4wics", "centralized", "all"}
    with pytest.raises(ValueError):
        bus_load("nope")
