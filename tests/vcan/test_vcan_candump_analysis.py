"""``candump -L`` recorded beside a real-time HIL run on vcan0 gives the same timing
figures as the run's MCAP, within the two observers' receive-time differences (which
the test states: printed, and written to observers.json beside the run)."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from test_vcan_hil import IN_VM, run_hil  # the harness of the vcan tier (same folder)

from hil.analysis.observers import receive_time_differences
from hil.analysis.timing import analyze_log
from hil.logs import CanLog

pytestmark = pytest.mark.vcan

CANDUMP_RESOLUTION_US = 1.0


def _close(a: float | None, b: float | None, tol: float, where: str) -> None:
    if a is None or b is None:
        assert a is None and b is None, where
    else:
        assert abs(a - b) <= tol, (where, a, b, tol)


def test_candump_log_gives_the_mcap_figures(tmp_path: Path) -> None:
    from hil.vm.pytest_support import require_vcan

    channel = require_vcan("vcan0")
    candump = shutil.which("candump")
    assert candump, "candump (Debian can-utils) is needed as the second observer"
    dump_path = tmp_path / "candump.log"
    cmd = [candump, "-L", "-r", str(8 << 20), channel]
    chrt = shutil.which("chrt")
    if chrt:
        cmd = [chrt, "-f", "80", *cmd]
    with dump_path.open("w") as sink:
        dump = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.PIPE, text=True)
        try:
            time.sleep(0.5)
            run_hil(tmp_path / "run", channel, "--clock", "realtime", "--scenario", "bump",
                    "--controller", "4wics", "--duration", "1", "--no-offline",
                    "--topology", "single", *(("--rt-priority", "0") if IN_VM else ()))
            time.sleep(0.5)
        finally:
            dump.send_signal(signal.SIGINT)
            dump.communicate(timeout=30)
    mcap = tmp_path / "run" / "run.mcap"
    ref = analyze_log(mcap)
    got = analyze_log(dump_path)
    assert got.report["source"]["format"] == "candump"
    obs = receive_time_differences(CanLog(mcap).read_arrays(), CanLog(dump_path).read_arrays())
    obs["candump_resolution_us"] = CANDUMP_RESOLUTION_US
    (tmp_path / "observers.json").write_text(json.dumps(obs, indent=1) + "\n")
    print(f"\nreceive time candump - logger: {json.dumps(obs)}")  # the stated differences
    assert obs["paired"] > 0.9 * ref.report["frames_total"]
    tol_ms = (obs["bound_us"] + 2 * CANDUMP_RESOLUTION_US) / 1e3

    r_msgs, g_msgs = ref.report["messages"], got.report["messages"]
    compared = 0
    for name, m in r_msgs.items():
        g: dict[str, Any] | None = g_msgs.get(name)
        assert g is not None, name
        if g["count"] != m["count"]:
            assert IN_VM, (name, g["count"], m["count"])  # the VM's candump may drop
            continue
        compared += 1
        for key in ("crc_errors", "lost_frames", "counter_gaps"):
            assert g[key] == m[key], (name, key)
        for key in ("p50", "p99", "max", "min"):
            _close(g["period_ms"][key], m["period_ms"][key], tol_ms, f"{name} period {key}")
    assert compared >= 0.8 * len(r_msgs)
    for chain, inst in ref.report["chains"].items():
        for w, r in inst.items():
            g = got.report["chains"][chain][w]
            if g["count"] != r["count"]:
                assert IN_VM, (chain, w)
                continue
            for key in ("p50_us", "p99_us", "max_us"):
                _close(g[key], r[key], tol_ms * 1e3, f"{chain} {w} {key}")
