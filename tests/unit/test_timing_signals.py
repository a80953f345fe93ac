"""Vectorised signal extraction and CRC checking agree with cantools and the codec's E2E."""

from __future__ import annotations

import cantools
import numpy as np

from firmware_py.comm import codec, e2e
from hil.analysis.timing import crc_ok, extract_raw, frame_bits

MOTOROLA_DBC = """VERSION ""
NS_ :
BS_:
BU_: X
BO_ 100 Big: 8 X
 SG_ A : 7|12@0- (1,0) [-2048|2047] "" X
 SG_ B : 21|5@0+ (1,0) [0|31] "" X
 SG_ C : 39|16@0+ (1,0) [0|65535] "" X
 SG_ D : 48|9@1- (1,0) [-256|255] "" X
"""


def _random_payloads(n: int, seed: int, width: int = 8) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, width), dtype=np.uint8)


def test_extract_raw_matches_cantools_for_every_dbc_signal() -> None:
    for spec in codec.get_database().messages:
        data = _random_payloads(300, 1, spec.dlc)  # 8 bytes, or CAN FD 12 and 20
        for sig in spec.message.signals:
            got = extract_raw(data, sig)
            want = [spec.message.decode(bytes(row), decode_choices=False, scaling=False)[sig.name]
                    for row in data]
            assert got.tolist() == want, (spec.name, sig.name)


def test_extract_raw_handles_big_endian_signals() -> None:
    msg = cantools.database.load_string(MOTOROLA_DBC, "dbc").get_message_by_name("Big")
    data = _random_payloads(300, 2)
    for sig in msg.signals:
        want = [msg.decode(bytes(row), decode_choices=False, scaling=False)[sig.name]
                for row in data]
        assert extract_raw(data, sig).tolist() == want, sig.name


def test_vectorised_crc_agrees_with_codec_e2e() -> None:
    rng = np.random.default_rng(3)
    for spec in codec.get_database().messages:
        data = _random_payloads(64, spec.frame_id, spec.dlc)
        good = rng.random(64) < 0.5
        for i in np.flatnonzero(good):  # give half of the rows their correct CRC
            data[i, spec.crc_byte_index] = e2e.e2e_crc(
                spec.data_id, bytes(data[i]), spec.crc_byte_index
            )
        want = [e2e.e2e_crc(spec.data_id, bytes(row), spec.crc_byte_index)
                == row[spec.crc_byte_index] for row in data]
        assert crc_ok(spec, data).tolist() == want, spec.name
        assert all(crc_ok(spec, data)[good])


def test_frame_bits_known_lengths() -> None:
    # Design notes: 8-byte 11-bit frame = 135 bits worst case.
    dlc = np.array([8, 0, 8])
    bits = frame_bits(dlc, np.array([False, False, True]), np.array([False, False, False]))
    assert bits[0] == 135
    # Empty 11-bit frame: 47 bits + floor((34 - 1) / 4) = 8 stuff bits.
    assert bits[1] == 55
    assert bits[2] > bits[0]  # a 29-bit id costs more
