"""python-can plugin: ``can.Logger("x.mcap")``, ``can.LogReader`` and ``python -m can.logger``."""

from __future__ import annotations

import time
from pathlib import Path

import can
import pytest

from firmware_py.comm import codec
from hil.mcap_log import read_metadata
from hil.mcap_log.plugin import MCAPReader, MCAPWriter


def _messages(n: int) -> list[can.Message]:
    enc = codec.Encoder()
    out = []
    for i in range(n):
        fid, data = enc.encode("WheelSensor_RL", codec.example_signals("WheelSensor_RL", 0.25))
        out.append(
            can.Message(
                timestamp=1_765_000_000.0 + i * 0.02 + 1.25e-7,
                arbitration_id=fid,
                data=data,
                is_extended_id=False,
                channel="wheel_rl",
                is_fd=len(data) > 8,
                bitrate_switch=len(data) > 8,
            )
        )
    out.append(can.Message(timestamp=1_765_000_001.0, arbitration_id=0x1FFFFFFF,
                           is_extended_id=True, data=b"\xaa", channel="wheel_rl"))
    return out


def test_logger_and_logreader_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    sent = _messages(30)
    logger = can.Logger(path, metadata={"who": "plugin-test"})
    assert isinstance(logger, MCAPWriter)
    # Directly, for frames with chosen timestamps ...
    for msg in sent:
        logger.on_message_received(msg)
    with can.Bus(interface="virtual", channel="mcap-plugin-rt") as tx, can.Bus(
        interface="virtual", channel="mcap-plugin-rt"
    ) as rx:
        # ... then through a python-can Notifier, whose stop() also stops the writer.
        notifier = can.Notifier(rx, [logger])
        tx.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        deadline = time.monotonic() + 5
        while logger.writer.stats.frames <= len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
        notifier.stop()
    assert logger.writer.closed
    logger.stop()  # idempotent

    reader = can.LogReader(path)
    assert isinstance(reader, MCAPReader)
    got = list(reader)
    reader.stop()
    assert got[-1].arbitration_id == 0x123 and bytes(got[-1].data) == b"\x01"
    assert len(got) == 1 + len(sent)
    for a, b in zip(got[:-1], sent, strict=True):
        assert a.equals(b, timestamp_delta=1e-9)  # id, data, flags, channel, time
    assert read_metadata(path)["fourwics.run"]["who"] == "plugin-test"


def test_append_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        can.Logger(tmp_path / "a.mcap", append=True)
