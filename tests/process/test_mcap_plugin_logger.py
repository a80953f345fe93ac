"""python-can's own ``can.logger`` process records udp_multicast traffic into MCAP."""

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
from hil.mcap_log import iter_frames

pytestmark = pytest.mark.process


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
