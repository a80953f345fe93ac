"""python-can plugin: ``can.Logger("x.mcap")``, ``can.LogReader`` and ``python -m can.logger``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from firmware_py.comm import codec
from hil.mcap_log import iter_frames, read_metadata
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


@pytest.mark.process
def test_can_logger_cli_records_udp_multicast(tmp_path: Path) -> None:
    path = tmp_path / "cli.mcap"
    group, port = "239.74.51.17", 43000 + os.getpid() % 2000
    proc = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "udp_multicast", "-c", group,
         "--bus-kwargs", f"port={port}", "-f", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fid, data = codec.encode("BodyImu1", {**codec.example_signals("BodyImu1"), "AliveCounter": 5})
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("Connected to")
        with can.Bus(interface="udp_multicast", channel=group, port=port) as tx:
            # The logger needs a moment to open its file; send for a while (UDP is lossy).
            for _ in range(40):
                tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                time.sleep(0.025)
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGINT)  # can.logger stops the writer on KeyboardInterrupt
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    frames = list(iter_frames(path, recover=False))  # closed cleanly: strict read works
    assert 1 <= len(frames) <= 40
    assert all(f.arbitration_id == fid and f.data == data for f in frames)
