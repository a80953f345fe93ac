"""Start-up timeouts from the command line: ``--logger-timeout`` (the orchestrator's wait
for the logger) and ``--startup-timeout`` (the plant's wait for every controller), in
``fourwics hil`` and ``fourwics node plant``."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.harness.orchestrator import pick_udp_port

FOURWICS = [sys.executable, "-m", "hil.cli"]


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FOURWICS, *args], capture_output=True, text=True, timeout=timeout)


def test_logger_timeout_is_the_wait_for_the_logger(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    t0 = time.monotonic()
    res = _run("hil", "--clock", "lockstep", "--duration", "1", "--bus", bus, "--out",
               str(tmp_path / "hil"), "--no-plots", "--no-offline", "--quiet",
               "--logger-timeout", "0.001")
    assert res.returncode != 0
    assert "logger not ready after 0.001 s" in res.stderr and "--logger-timeout" in res.stderr
    assert time.monotonic() - t0 < 60


def test_startup_timeout_bounds_the_wait_for_an_absent_external_node(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    t0 = time.monotonic()
    res = _run("hil", "--clock", "lockstep", "--duration", "1", "--bus", bus, "--out",
               str(tmp_path / "hil"), "--no-plots", "--no-offline", "--quiet",
               "--external", "local_fr", "--startup-timeout", "2")
    took = time.monotonic() - t0
    assert res.returncode != 0
    assert "no READY/RUNNING status from local_fr within 2 s" in res.stderr
    assert took < 30  # not the 30 s default


def test_node_plant_takes_a_startup_timeout(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    t0 = time.monotonic()
    res = _run("node", "plant", "--bus", bus, "--clock", "lockstep", "--startup-timeout", "1",
               "--development-keys")
    assert res.returncode == 1
    assert "within 1 s" in res.stderr and time.monotonic() - t0 < 20
    bad = _run("node", "plant", "--bus", bus, "--startup-timeout", "0")
    assert bad.returncode == 2 and "--startup-timeout must be > 0 s" in bad.stderr
