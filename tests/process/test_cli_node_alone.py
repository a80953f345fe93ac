"""``fourwics node NAME`` started alone writes nothing into the current directory."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.harness.orchestrator import pick_udp_port

pytestmark = pytest.mark.process


def test_node_without_out_leaves_the_current_directory_empty(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "node", "local_fr", "--bus", bus,
                             "--development-keys"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(4.0)  # imports, bus open, a few status frames
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert list(tmp_path.iterdir()) == []


def test_logger_alone_needs_out(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "hil.cli", "node", "logger"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 2
    assert "needs --out" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
