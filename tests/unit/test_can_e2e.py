"""The E2E arithmetic on its own: the CRC-8 table, the bitwise CRC and the counters."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.comm import e2e, plan


def _crc8_bitwise(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_table_is_the_polynomial_0x1d() -> None:
    table = plan._crc8_table(e2e.CRC8_POLY)  # built here, not at import time
    assert list(table) == list(e2e._TABLE) and len(table) == 256
    assert table[0] == 0 and table[1] == 0x1D and table[2] == 0x3A
    assert plan._crc8_table(0x07)[1] == 0x07


@given(data=st.binary(max_size=40))
def test_table_crc_equals_the_bitwise_crc(data: bytes) -> None:
    assert e2e.crc8_sae_j1850(data) == _crc8_bitwise(data)


@given(data_id=st.integers(0, 0xFFFF), payload=st.binary(min_size=1, max_size=20),
       index=st.integers(0, 19))
def test_e2e_crc_skips_its_own_byte(data_id: int, payload: bytes, index: int) -> None:
    index %= len(payload)
    want = _crc8_bitwise(bytes([data_id & 0xFF, data_id >> 8])
                         + payload[:index] + payload[index + 1:])
    assert e2e.e2e_crc(data_id, payload, index) == want


def test_counters_wrap_at_16() -> None:
    assert [e2e.next_counter(c) for c in (0, 14, 15)] == [1, 15, 0]
    assert e2e.counter_delta(0, 15) == 1 and e2e.counter_delta(3, 3) == 0
    assert e2e.counter_delta(2, 5) == 13


@settings(max_examples=25, deadline=None)  # a table set is 12 x 256 CRCs
@given(payload=st.binary(min_size=12, max_size=12), index=st.integers(0, 11))
def test_crc_tables_reproduce_the_crc(payload: bytes, index: int) -> None:
    const, tables = e2e.e2e_crc_tables(0x4090, 12, index)
    assert len(tables) == 12 and all(len(t) == 256 for t in tables)
    assert tables[index] == (0,) * 256
    crc = const
    for j, b in enumerate(payload):
        crc ^= tables[j][b]
    assert crc == e2e.e2e_crc(0x4090, payload, index)
