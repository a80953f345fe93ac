"""Codec: round trips over every message, E2E CRC, counters, typed errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.comm import codec
from firmware_py.comm import e2e as codec_e2e
from firmware_py.comm.codec import (
    Decoded,
    Decoder,
    DecodeStatus,
    Encoder,
    RxCounters,
    TxCounters,
    decode,
    decode_strict,
    encode,
)
from firmware_py.comm.e2e import crc8_sae_j1850, e2e_crc

DB = codec.get_database()
SPECS = DB.messages


def _signal_strategy(spec: codec.MessageSpec) -> st.SearchStrategy[dict[str, float]]:
    parts = {}
    for s in spec.signals:
        if s.name not in spec.app_signals:
            continue
        if s.scale == 1:
            parts[s.name] = st.integers(int(s.minimum), int(s.maximum))
        else:
            parts[s.name] = st.floats(s.minimum, s.maximum, allow_nan=False)
    return st.fixed_dictionaries(parts)


def test_crc8_check_value() -> None:
    # Published check value of CRC-8 SAE J1850 for the ASCII string "123456789".
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"") == 0x00  # init 0xFF xor-out 0xFF


def test_e2e_crc_uses_data_id_and_skips_crc_byte() -> None:
    payload = bytes(range(8))
    base = e2e_crc(0x4080, payload, 0)
    assert base == crc8_sae_j1850(bytes([0x80, 0x40]) + payload[1:])
    assert e2e_crc(0x4081, payload, 0) != base
    assert e2e_crc(0x4080, b"\xff" + payload[1:], 0) == base


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_round_trip_every_message(spec: codec.MessageSpec) -> None:
    @settings(max_examples=60, deadline=None)
    @given(values=_signal_strategy(spec), start=st.integers(0, 15))
    def check(values: dict[str, float], start: int) -> None:
        tx = TxCounters()
        for _ in range(start):
            tx.advance(spec.name)
        rx = RxCounters()
        for k in range(3):
            frame_id, data = encode(spec.name, values, tx)
            assert frame_id == spec.frame_id and len(data) == spec.dlc
            d = decode(frame_id, data, rx)
            assert d.status is DecodeStatus.OK, d
            assert d.name == spec.name and d.counter == (start + k) % 16
            for s in spec.signals:
                if s.name in values:
                    assert abs(d.signals[s.name] - values[s.name]) <= s.scale / 2 + 1e-9

    check()


def test_crc_byte_position_comes_from_dbc() -> None:
    for spec in SPECS:
        crc_sig = spec.message.get_signal_by_name("CRC")
        _, data = encode(spec.name, codec.example_signals(spec.name), TxCounters())
        assert data[crc_sig.start // 8] == spec.message.decode(data)["CRC"]
        assert data[spec.crc_byte_index] == e2e_crc(spec.data_id, data, spec.crc_byte_index)


def _good(name: str = "LocalCmd_FR") -> tuple[int, bytes]:
    return encode(name, codec.example_signals(name, 0.7), TxCounters())


def test_bad_dlc_unknown_id_bad_crc_are_flags() -> None:
    fid, data = _good()
    assert decode(fid, data[:7]).status is DecodeStatus.BAD_DLC
    assert decode(fid, data + b"\x00").status is DecodeStatus.BAD_DLC
    assert decode(0x7FF, data).status is DecodeStatus.UNKNOWN_ID
    assert decode(fid, b"").status is DecodeStatus.BAD_DLC
    for byte in range(8):
        for bit in (0, 7):
            corrupt = bytearray(data)
            corrupt[byte] ^= 1 << bit
            d = decode(fid, bytes(corrupt))
            assert d.status is DecodeStatus.BAD_CRC and not d.ok and not d.signals
    # Same payload under another id fails (data ID is in the CRC).
    assert decode(fid + 1, data).status is DecodeStatus.BAD_CRC


@settings(max_examples=300, deadline=None)
@given(frame_id=st.integers(0, 0x7FF), data=st.binary(min_size=0, max_size=8))
def test_decode_never_raises(frame_id: int, data: bytes) -> None:
    d = decode(frame_id, data, RxCounters())
    assert isinstance(d, Decoded)
    if d.ok:
        # A random payload passing CRC must still be within ranges.
        assert not d.out_of_range


def test_counter_sequence_repeated_and_skipped() -> None:
    enc, dec = Encoder("WHEEL_FR"), Decoder()
    sig = codec.example_signals("WheelSensor_FR")
    frames = [enc.encode("WheelSensor_FR", sig) for _ in range(20)]
    assert dec.decode(*frames[0]).status is DecodeStatus.OK  # first frame: accepted
    assert dec.decode(*frames[1]).status is DecodeStatus.OK
    rep = dec.decode(*frames[1])
    assert rep.status is DecodeStatus.REPEATED and not rep.ok
    skip = dec.decode(*frames[5])
    assert skip.status is DecodeStatus.SKIPPED and skip.lost == 3 and skip.ok
    assert dec.decode(*frames[6]).status is DecodeStatus.OK
    # Wrap-around 15 -> 0 is in sequence.
    for f in frames[7:17]:
        assert dec.decode(*f).status is DecodeStatus.OK
    assert dec.decode(*frames[16]).status is DecodeStatus.REPEATED
    # A bad-CRC frame does not move the counter state.
    corrupt = frames[17][1][:1] + bytes([frames[17][1][1] ^ 0x01]) + frames[17][1][2:]
    assert dec.decode(frames[17][0], corrupt).status is DecodeStatus.BAD_CRC
    assert dec.decode(*frames[17]).status is DecodeStatus.OK
    dec.reset()
    assert dec.decode(*frames[3]).status is DecodeStatus.OK


def test_out_of_range_flag_on_authentic_frame() -> None:
    # Status.State is 4 bits but only 0..4 are defined: 9 is authentic but out of range.
    spec = DB.spec("Status_CENTER")
    values = codec.example_signals("Status_CENTER") | {"CRC": 0, "AliveCounter": 0, "State": 9}
    raw = spec.message.encode(values, strict=False)
    data = raw[:0] + bytes([e2e_crc(spec.data_id, raw, 0)]) + raw[1:]
    d = decode(spec.frame_id, data)
    assert d.status is DecodeStatus.OUT_OF_RANGE and d.out_of_range == ("State",)
    assert not d.ok
    with pytest.raises(codec.SignalRangeError):
        decode_strict(spec.frame_id, data)


def test_strict_api_raises_typed_errors() -> None:
    fid, data = _good()
    assert decode_strict(fid, data).status is DecodeStatus.OK
    with pytest.raises(codec.BadDlcError):
        decode_strict(fid, data[:3])
    with pytest.raises(codec.UnknownMessageError):
        decode_strict(0x7FE, data)
    with pytest.raises(codec.BadCrcError):
        decode_strict(fid, bytes([data[0] ^ 0xFF]) + data[1:])
    rx = RxCounters()
    decode_strict(fid, data, rx)
    with pytest.raises(codec.CounterError):
        decode_strict(fid, data, rx)
    assert issubclass(codec.CodecError, ValueError)


def test_encode_errors() -> None:
    sig = codec.example_signals("LocalCmd_FR")
    with pytest.raises(codec.UnknownMessageError):
        encode("NoSuchMessage", sig, TxCounters())
    with pytest.raises(codec.SignalSetError):
        encode("LocalCmd_FR", {k: v for k, v in sig.items() if k != "Mode"}, TxCounters())
    with pytest.raises(codec.SignalSetError):
        encode("LocalCmd_FR", sig | {"Typo": 1}, TxCounters())
    with pytest.raises(codec.SignalSetError):
        encode("LocalCmd_FR", sig, None)  # no counters and no AliveCounter
    with pytest.raises(codec.SignalSetError):
        encode("LocalCmd_FR", sig | {"AliveCounter": 1}, TxCounters())
    with pytest.raises(codec.SignalRangeError):
        encode("LocalCmd_FR", sig | {"ForceCmd": 7000.0}, TxCounters())
    with pytest.raises(codec.SignalRangeError):
        encode("LocalCmd_FR", sig | {"ForceCmd": math.nan}, TxCounters(), strict=False)
    tx = TxCounters()
    with pytest.raises(codec.SignalRangeError):
        encode("LocalCmd_FR", sig | {"ForceCmd": 1e9}, tx)
    assert tx.peek("LocalCmd_FR") == 0  # failed encode does not consume a counter
    fid, data = encode("LocalCmd_FR", sig | {"ForceCmd": 1e9}, tx, strict=False)
    assert decode(fid, data).signals["ForceCmd"] == pytest.approx(6000.0)
    fid, data = encode(0x80, sig | {"AliveCounter": 9})
    assert decode(fid, data).counter == 9


def test_tx_allowlist() -> None:
    sig = codec.example_signals("LocalCmd_FR")
    enc = Encoder("LOCAL_FR")
    enc.encode("LocalCmd_FR", sig)
    with pytest.raises(codec.NotSenderError):
        enc.encode("LocalCmd_FL", sig)
    with pytest.raises(codec.NotSenderError):
        Encoder("CENTRAL").encode("LocalCmd_FR", sig)
    with pytest.raises(ValueError):
        Encoder("NOT_A_NODE")
    assert DB.tx_allowlist("LOCAL_FR") == {"LocalCmd_FR", "LocalReport_FR", "Status_LOCAL_FR"}
    assert DB.tx_allowlist("LOGGER") == frozenset()
    assert "CenterTargetsZ" in DB.rx_messages("LOCAL_RL")
    assert {f["can_id"] for f in DB.can_filters("WHEEL_FR")} == {0x080, 0x088, 0x700 + 1, 0x70A}


def test_encoders_have_independent_counters() -> None:
    a, b = Encoder("LOCAL_FR"), Encoder("LOCAL_FR")
    sig = codec.example_signals("LocalCmd_FR")
    for _ in range(3):
        a.encode("LocalCmd_FR", sig)
    assert decode(*b.encode("LocalCmd_FR", sig)).counter == 0
    assert decode(*a.encode("LocalCmd_FR", sig)).counter == 3
    a.reset()
    assert decode(*a.encode("LocalCmd_FR", sig)).counter == 0


def test_database_cached_and_lookup() -> None:
    assert codec.get_database() is codec.get_database(codec.DBC_PATH)
    assert codec.frame_id_of("CenterTargetsZ") == DB.spec("CenterTargetsZ").frame_id
    assert codec.name_of(codec.frame_id_of("BodyPreview")) == "BodyPreview"
    assert DB.spec("LocalCmd_FR").cycle_time_ns == 20_000_000


@settings(max_examples=50, deadline=None)
@given(payload=st.binary(min_size=8, max_size=8))
def test_crc_tables_match_crc(payload: bytes) -> None:
    spec = DB.spec("WheelSensor_RL")
    const, tables = codec_e2e.e2e_crc_tables(spec.data_id, 8, spec.crc_byte_index)
    crc = const
    for j, byte in enumerate(payload):
        crc ^= tables[j][byte]
    assert crc == e2e_crc(spec.data_id, payload, spec.crc_byte_index)
