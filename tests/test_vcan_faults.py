"""The fault campaign on a real SocketCAN vcan0, for the faults that do not depend on
timing: bit flips, spoofing, unknown ids, kill and restart (issue 11).

Run with ``bash hil/vm/run-vcan-tests.sh -k faults`` (boots a VM where the host has no
vcan) or ``pytest -m vcan`` on a host with ``vcan0`` up. Inside the emulated VM timing is
not representative: only functional properties are asserted.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.faults.campaign import run_campaign
from hil.orchestrator import OrchestratorOptions
from hil.vm import probe
from hil.vm.pytest_support import require_vcan

pytestmark = pytest.mark.vcan

IN_VM = probe.in_vm()


def test_fault_campaign_on_vcan(tmp_path: Path) -> None:
    channel = require_vcan("vcan0")
    overrides = {"startup_timeout_s": 300.0 if IN_VM else 60.0,
                 "lockstep_timeout_ms": 20000.0 if IN_VM else 2000.0,
                 "realtime_priority": 0 if IN_VM else 50}
    data = run_campaign(tmp_path, quick=False, bus=f"socketcan:{channel}",
                        only=("bitflip", "unknown_ids", "spoof", "kill_local"),
                        run_overrides=overrides, on_event=print,
                        base_options=OrchestratorOptions(
                            logger_ready_timeout_s=300.0 if IN_VM else 30.0,
                            stop_timeout_s=30.0 if IN_VM else 5.0))
    for r in data["faults"]:
        assert r["error"] is None, r
    rows = {r["fault"]: r for r in data["faults"]}
    assert set(rows) == {"bitflip", "unknown_ids", "spoof", "kill_local"}
    for r in rows.values():
        assert r["crashed_nodes"] == [], r
    bit = rows["bitflip"]
    assert bit["injected"] >= 40 and bit["rejected"] == bit["injected"]
    assert bit["time_to_safe_ms"] is not None and bit["time_to_safe_ms"] <= 60.0  # lockstep
    assert bit["time_to_recover_ms"] is not None
    assert rows["unknown_ids"]["rejected"] > 0
    assert rows["unknown_ids"]["rejected"] == rows["unknown_ids"]["injected"]
    assert rows["spoof"]["injected"] > 0  # the rogue's frames reached the bus and the log
    kill = rows["kill_local"]
    assert kill["time_to_safe_ms"] is not None  # the wheel ECU dropped to zero force
    assert (tmp_path / "faults.md").is_file()
