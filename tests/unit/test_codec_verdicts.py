"""The codec's decode verdicts, whole: every field of every outcome, on both engines (the
compiled plan and cantools), the counter vocabulary and the strict API's errors."""

from __future__ import annotations

import pytest

from firmware_py.comm import codec
from firmware_py.comm.codec import (
    Decoded,
    Decoder,
    DecodeStatus,
    RxCounters,
    counter_status,
    decode,
    decode_strict,
    encode,
    get_database,
)
from firmware_py.comm.e2e import e2e_crc

REPORT = {"TargetCounter": 0, "ActualAccZ": 0.5, "ActualAccY": -0.25, "TrackingError": 0.0,
          "CycleIndex": 3}


def _frame(counter: int, db: codec.CanDatabase, **over: float) -> tuple[int, bytes]:
    return encode("LocalReport_FR", {**REPORT, **over, "AliveCounter": counter}, db=db)


@pytest.mark.parametrize("engine", codec.ENGINES)
def test_every_verdict_field_by_field(engine: str) -> None:
    db = get_database(engine=engine)
    fid, data = _frame(4, db)
    rx = RxCounters()
    d = decode(fid, data, rx, db=db)
    assert (d.name, d.frame_id, d.status, d.counter, d.lost, d.out_of_range) == (
        "LocalReport_FR", fid, DecodeStatus.OK, 4, 0, ())
    assert d.signals["ActualAccZ"] == 0.5 and d.signals["CycleIndex"] == 3 and d.ok
    assert decode(fid, data, rx, db=db) == Decoded(
        "LocalReport_FR", fid, DecodeStatus.REPEATED, d.signals, 4, 0, ())
    skipped = decode(fid, _frame(7, db)[1], rx, db=db)
    assert (skipped.status, skipped.lost, skipped.counter, skipped.ok) == (
        DecodeStatus.SKIPPED, 2, 7, True)
    assert rx.last(fid) == 7
    # bad frames: name and id kept, no signals, no counter, the counters untouched
    assert decode(fid, data[:-1], rx, db=db) == Decoded("LocalReport_FR", fid,
                                                       DecodeStatus.BAD_DLC)
    assert decode(fid, data + b"\x00", rx, db=db).status is DecodeStatus.BAD_DLC
    bad = bytes([data[0] ^ 0x01]) + data[1:]
    assert decode(fid, bad, rx, db=db) == Decoded("LocalReport_FR", fid, DecodeStatus.BAD_CRC)
    assert decode(0x7FF, data, rx, db=db) == Decoded("", 0x7FF, DecodeStatus.UNKNOWN_ID)
    assert rx.last(fid) == 7
    # out of range: an authentic frame with a value beyond the DBC's, named
    spec = db.spec("WheelStatus_FR")
    raw = bytearray(encode("WheelStatus_FR", {
        "CmdCounter": 0, "AppliedForce": 0.0, "Faults": 0, "CycleIndex": 0, "MacRejects": 0,
        "CmdRejects": 0, "LimitedCmds": 0, "SpoofedSensor": 0, "AliveCounter": 5}, db=db)[1])
    raw[2], raw[3] = 0xFF, 0x7F  # AppliedForce +6553.4 N: beyond 6000
    raw[0] = e2e_crc(spec.data_id, bytes(raw), spec.crc_byte_index)
    rxs = RxCounters()
    r = decode(spec.frame_id, bytes(raw), rxs, db=db)
    assert (r.status, r.out_of_range, r.counter, r.lost, r.name, r.frame_id) == (
        DecodeStatus.OUT_OF_RANGE, ("AppliedForce",), 5, 0, "WheelStatus_FR", spec.frame_id)
    assert r.signals["AppliedForce"] == pytest.approx(6553.4) and not r.ok
    assert rxs.last(spec.frame_id) == 5  # an authentic frame: its counter counts
    nxt = bytearray(raw)
    nxt[1] = (nxt[1] & 0xF0) | 8  # counter 8: 2 lost, still out of range
    nxt[0] = e2e_crc(spec.data_id, bytes(nxt), spec.crc_byte_index)
    r2 = decode(spec.frame_id, bytes(nxt), rxs, db=db)
    assert (r2.status, r2.lost) == (DecodeStatus.OUT_OF_RANGE, 2)
    # at the range's ends: in range
    for k, v in ((8, 20.0), (9, -20.0)):
        edge = decode(fid, _frame(k, db, ActualAccZ=v)[1], rx, db=db)
        assert edge.status is DecodeStatus.OK and edge.signals["ActualAccZ"] == pytest.approx(v)


def test_counter_vocabulary_and_rx_counters() -> None:
    assert [counter_status(d) for d in (None, 0, 1, 2, 15)] == [
        "first", "repeated", "ok", "skipped", "skipped"]
    rx = RxCounters()
    assert rx.last(5) is None and rx.check(5, 14) is None
    assert rx.check(5, 15) == 1 and rx.check(5, 0) == 1 and rx.check(5, 0) == 0
    assert rx.check(5, 3) == 3 and rx.last(5) == 3
    rx.reset()
    assert rx.last(5) is None


def test_strict_api_names_the_verdict() -> None:
    db = get_database()
    fid, data = _frame(0, db)
    rx = RxCounters()
    assert decode_strict(fid, data, rx).status is DecodeStatus.OK
    with pytest.raises(codec.CounterError, match=r"^frame 0x0D0 LocalReport_FR: repeated$"):
        decode_strict(fid, data, rx)
    with pytest.raises(codec.CounterError, match=r"^frame 0x0D0 LocalReport_FR: skipped "
                                                 r"\(2 lost\)$"):
        decode_strict(fid, _frame(3, db)[1], rx)
    with pytest.raises(codec.BadDlcError, match="bad_dlc"):
        decode_strict(fid, data[:3])
    with pytest.raises(codec.BadCrcError, match="bad_crc"):
        decode_strict(fid, bytes([data[0] ^ 1]) + data[1:])
    with pytest.raises(codec.UnknownMessageError, match=r"^frame 0x7FF \?: unknown_id$"):
        decode_strict(0x7FF, data)


def test_decoder_with_keys_checks_the_mac_first_and_accepts_after_the_codec() -> None:
    from firmware_py.comm.keys import development_keys

    keys = development_keys()
    wheel = codec.Encoder("WHEEL_FR", keys=keys.for_nodes(("WHEEL_FR",)))
    wheel.auth.freshness.start_trip("WHEEL_FR")
    sig = {"SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
           "SprungAccY": 0.0}
    local = Decoder(keys=keys.for_nodes(("LOCAL_FR",)), nodes=("LOCAL_FR",))
    local.auth.freshness.trips["WHEEL_FR"] = 1
    f0 = wheel.encode("WheelSensor_FR", {**sig, "CycleIndex": 0, "CycleCount": 9})
    d = local.decode(*f0)
    assert d.status is DecodeStatus.OK and local.auth.freshness.latest == 9
    assert local.auth.freshness.highest[f0[0]] == (1, 9)
    assert local.decode(*f0) == Decoded("WheelSensor_FR", f0[0], DecodeStatus.BAD_MAC)
    assert local.counters.last(f0[0]) == 0 and local.auth.mac_failures == 1
    # a good MAC on a frame the codec then rejects (out of range) is not accepted
    f1 = wheel.encode("WheelSensor_FR", {**sig, "CycleIndex": 10, "CycleCount": 10})
    local.counters.check(f1[0], 1)  # as if the frame with counter 1 had already come
    assert local.decode(*f1).status is DecodeStatus.REPEATED
    assert local.auth.freshness.highest[f1[0]] == (1, 9) and local.auth.freshness.latest == 9
    # a tool without keys follows the count of any frame
    tool = Decoder()
    tool.decode(*f1)
    assert tool.auth.freshness.latest == 10


def test_the_plans_crc_register_and_crc_equal_a_bitwise_reference() -> None:
    from firmware_py.comm import plan as rt

    def bitwise(data: bytes) -> int:  # CRC-8 SAE J1850 register, one bit at a time
        crc = 0xFF
        for byte in data:
            crc ^= byte
            for _ in range(8):
                crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        return crc

    for data_id in (0x0000, 0x00FF, 0x4080, 0x47FF, 0xFF00, 0x1234, 0xFFFF):
        assert rt.crc_init(data_id) == bitwise(bytes([data_id & 0xFF, data_id >> 8]))
    db = get_database()
    for spec in db.messages:
        payload = bytes(range(1, spec.dlc + 1))
        assert rt.e2e_crc(spec.plan, payload) == bitwise(
            bytes([spec.data_id & 0xFF, spec.data_id >> 8]) + payload[1:]) ^ 0xFF, spec.name
    assert rt.crc8_table(0x1D)[1] == 0x1D and rt.crc8_table(0x07)[1] == 0x07
