"""NodeIO over an in-process virtual bus: decoding, health, counting bad frames, TX allowlist."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import can
import pytest

from firmware_py.comm.codec import Decoder, Encoder, example_signals, get_database
from hil.can.bus import open_bus
from hil.runtime.node import NodeIO

_chan = itertools.count()


@pytest.fixture
def pair() -> Iterator[tuple[NodeIO, can.BusABC]]:
    name = f"fourwics_node_io_{next(_chan)}"
    io = NodeIO.open("local_fr", f"virtual:{name}", ["WheelSensor_FR", "CenterTargetsZ"])
    peer = open_bus(f"virtual:{name}")
    yield io, peer
    io.shutdown()
    peer.shutdown()


def _send(bus: can.BusABC, fid: int, data: bytes, **kw: bool) -> None:
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=kw.get("ext", False)))


def test_good_frames_update_health(pair: tuple[NodeIO, can.BusABC]) -> None:
    io, peer = pair
    enc = Encoder("WHEEL_FR")
    fid, data = enc.encode("WheelSensor_FR", example_signals("WheelSensor_FR"))
    _send(peer, fid, data)
    got = io.recv(1.0)
    assert got is not None and got[0].ok and got[0].name == "WheelSensor_FR"
    assert io.rx.good == 1


def test_malformed_and_foreign_frames_are_counted_never_raised(
        pair: tuple[NodeIO, can.BusABC]) -> None:
    io, peer = pair
    fid, data = Encoder("WHEEL_FR").encode("WheelSensor_FR", example_signals("WheelSensor_FR"))
    corrupt = bytes([data[0] ^ 0xFF]) + data[1:]
    frames = [
        (fid, corrupt, False),  # bad CRC
        (fid, data[:5], False),  # bad DLC
        (0x7FF, b"\x00" * 8, False),  # unknown id
        (0x0D0, b"\x00" * 8, False),  # a DBC id this node does not monitor
        (0x1234567, b"\x01", True),  # extended id
    ]
    # the bus filter drops the last three before NodeIO; the first two reach it
    for fid_, payload, ext in frames:
        _send(peer, fid_, payload, ext=ext)
    results = [io.recv(0.2) for _ in frames]
    seen = [r for r in results if r is not None]
    assert all(not d.ok for d, _ in seen)
    assert io.rx.bad_crc == 1 and io.rx.bad_dlc == 1
    assert io.rx.good == 0
    _send(peer, fid, data)  # still working afterwards
    got = io.recv(1.0)
    assert got is not None and got[0].ok


def test_unfiltered_node_counts_foreign_frames() -> None:
    name = f"fourwics_node_io_{next(_chan)}"
    io = NodeIO.open("logger", f"virtual:{name}", ["BodyImu1"], filtered=False)
    peer = open_bus(f"virtual:{name}")
    try:
        _send(peer, 0x7FF, b"\x00" * 8)
        _send(peer, 0x1234567, b"\x01", ext=True)
        assert io.recv(0.5) is None and io.recv(0.5) is None
        assert io.rx.foreign == 2 and io.rx.frames == 2
    finally:
        io.shutdown()
        peer.shutdown()


def test_send_uses_the_allowlist_and_own_counters(pair: tuple[NodeIO, can.BusABC]) -> None:
    io, peer = pair
    assert io.send("LocalCmd_FR", example_signals("LocalCmd_FR")) == 0
    assert io.send("LocalCmd_FR", example_signals("LocalCmd_FR")) == 1
    with pytest.raises(ValueError, match="may not send"):
        io.send("LocalCmd_FL", example_signals("LocalCmd_FL"))
    dec = Decoder()
    counters = []
    for _ in range(2):
        msg = peer.recv(1.0)
        assert msg is not None
        d = dec.decode(msg.arbitration_id, msg.data)
        assert d.ok and d.name == "LocalCmd_FR"
        counters.append(d.counter)
        assert msg.timestamp > 1e9  # wall-clock send stamp
    assert counters == [0, 1]


def test_out_of_range_values_saturate_on_send(pair: tuple[NodeIO, can.BusABC]) -> None:
    io, peer = pair
    sig = dict(example_signals("LocalCmd_FR"), ForceCmd=1e6)
    assert io.send("LocalCmd_FR", sig) is not None
    msg = peer.recv(1.0)
    assert msg is not None
    assert Decoder().decode(msg.arbitration_id, msg.data).signals["ForceCmd"] == pytest.approx(6000)


def test_filter_helper() -> None:
    f = get_database().filters_for(["CenterTargetsZ", "WheelSensor_FR"])
    assert sorted(x["can_id"] for x in f) == [0x090, 0x0A0]
    assert all(x["can_mask"] == 0x7FF and not x["extended"] for x in f)


def test_own_frames_looped_back_are_not_foreign() -> None:
    """The passive plant listens to nothing (no bus filter) and hears its own frames."""
    name = f"fourwics_node_io_{next(_chan)}"
    io = NodeIO.open("plant", f"virtual:{name}", [])
    peer = open_bus(f"virtual:{name}")
    try:
        own = Encoder("WHEEL_FR").encode("WheelStatus_FR", example_signals("WheelStatus_FR"))
        other = Encoder("CENTER").encode("CenterTargetsZ", example_signals("CenterTargetsZ"))
        for fid, data in (own, other):
            _send(peer, fid, data)
        assert io.recv(0.5) is None and io.recv(0.5) is None
        assert io.rx.own == 1 and io.rx.foreign == 1
        assert io._bad_logged.get("foreign") == 1  # warned about the other frame only
    finally:
        io.shutdown()
        peer.shutdown()
