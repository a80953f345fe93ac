"""End-to-end protection of fourwics frames (AUTOSAR E2E profile 1 style).

* CRC: CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no
  reflection; check value 0x4B for ``b"123456789"``).
* The CRC covers the message's 16-bit data ID (low byte first, then high byte; the
  data ID is never sent) followed by every payload byte except the CRC byte itself.
  The data ID of each message is the DBC message attribute ``E2EDataID``
  (``0x4000 | frame_id`` in ``dbc/fourwics.dbc``), so two messages with equal payloads
  still have different CRCs and a frame sent under the wrong ID fails its check.
* The alive counter is 4 bits and counts 0..15 then wraps to 0 (all 16 values used,
  unlike profile 1 which reserves 15).

The position of the CRC byte is not known here: the codec derives it from the DBC
``CRC`` signal and passes it in.
"""

from __future__ import annotations

from firmware_py.comm.plan import CRC8_INIT, CRC8_POLY, CRC8_TABLE, CRC8_XOR_OUT

__all__ = ["CRC8_INIT", "CRC8_POLY", "CRC8_XOR_OUT", "COUNTER_MODULO", "crc8_sae_j1850",
           "e2e_crc", "counter_delta", "next_counter", "e2e_crc_tables"]
COUNTER_MODULO = 16
_TABLE = CRC8_TABLE  # the table of the compiled codec plan (one definition)


def crc8_sae_j1850(data: bytes, init: int = CRC8_INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (init 0xFF, final XOR 0xFF)."""
    crc = init
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def e2e_crc(data_id: int, payload: bytes | bytearray, crc_byte_index: int) -> int:
    """E2E CRC of one frame: over ``data_id`` (low, high byte) and ``payload`` minus its CRC byte.

    ``payload`` is the whole frame as sent; the byte at ``crc_byte_index`` is skipped,
    so its current value does not matter.
    """
    table = _TABLE
    crc = table[CRC8_INIT ^ (data_id & 0xFF)]
    crc = table[crc ^ ((data_id >> 8) & 0xFF)]
    for index, byte in enumerate(payload):
        if index != crc_byte_index:
            crc = table[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def counter_delta(new: int, last: int) -> int:
    """Counter increment from ``last`` to ``new`` modulo 16: 1 = in sequence, 0 = repeated."""
    return (new - last) % COUNTER_MODULO


def next_counter(counter: int) -> int:
    """The alive counter value after ``counter``."""
    return (counter + 1) % COUNTER_MODULO


def e2e_crc_tables(
    data_id: int, length: int, crc_byte_index: int
) -> tuple[int, tuple[tuple[int, ...], ...]]:
    """Tables for vectorised CRC checks: ``crc = const ^ XOR_j tables[j][payload[j]]``.

    A CRC with fixed length is affine over GF(2), so for frames of ``length`` bytes the
    E2E CRC equals ``const`` (the CRC of an all-zero payload) XOR one table entry per
    payload byte. ``tables[crc_byte_index]`` is all zeros (that byte is not covered).
    """
    zero = bytes(length)
    const = e2e_crc(data_id, zero, crc_byte_index)
    tables: list[tuple[int, ...]] = []
    for j in range(length):
        if j == crc_byte_index:
            tables.append((0,) * 256)
            continue
        row = tuple(
            e2e_crc(data_id, zero[:j] + bytes((v,)) + zero[j + 1 :], crc_byte_index) ^ const
            for v in range(256)
        )
        tables.append(row)
    return const, tuple(tables)
