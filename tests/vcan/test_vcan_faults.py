"""The fault campaign on real SocketCAN (CAN FD on vcan0, mtu 72): a quick subset.

Drop and bit flip (lockstep: cycle-quantised, exact) and spoof and a killed local
(real time). Inside the emulated VM timing is not representative, so the real-time
cases are judged on what does not depend on it: the spoofer (which knows the codec but
not the key) gets no command applied and every spoofed frame fails its MAC at the wheel;
the killed local's wheel goes to its safe state. On a host with vcan every case must
pass outright.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hil.faults.campaign import run_campaign
from hil.harness.orchestrator import OrchestratorOptions
from hil.vm import probe
from hil.vm.pytest_support import require_vcan

pytestmark = pytest.mark.vcan

IN_VM = probe.in_vm()
CASES = ("drop", "bitflip", "spoof", "kill_local")


def test_quick_fault_subset_on_socketcan(tmp_path: Path) -> None:
    channel = require_vcan("vcan0")
    if IN_VM and os.environ.get("FOURWICS_VCAN_FAULTS") != "1":
        # under emulation (TCG) on a loaded host it did not finish within 30 min: opt in
        pytest.skip("fault subset in the emulated VM: set FOURWICS_VCAN_FAULTS=1 "
                    "(takes > 25 min under TCG here)")
    overrides = {"startup_timeout_s": 300.0 if IN_VM else 60.0,
                 "lockstep_timeout_ms": 20000.0 if IN_VM else 2000.0}
    options = OrchestratorOptions(logger_ready_timeout_s=300.0 if IN_VM else 60.0)
    data = run_campaign(tmp_path, quick=True, bus=f"socketcan:{channel}", only=CASES,
                        run_overrides=overrides, base_options=options,
                        # Python starts in tens of seconds under TCG: the rogues start
                        # early and the faults come late enough for them
                        first_fault_s=40.0 if IN_VM else 8.0,
                        rogue_lead_s=40.0 if IN_VM else 6.0)
    rows = {r["fault"]: r for r in data["faults"]}
    assert set(rows) == set(CASES)
    for name in ("drop", "bitflip"):  # lockstep: exact whatever the pace
        r = rows[name]
        assert r["pass"], f"{name}: {r['checks']}"
        assert r["injected"] >= 20 and r["time_to_safe_ms"] <= 60.0
    assert rows["bitflip"]["rejected"] >= rows["bitflip"]["injected"] * 0.8
    spoof = rows["spoof"]
    assert spoof["injected"] > 0 and spoof["spoofed_applied"] == 0
    assert spoof["mac_rejected"] >= spoof["injected"]
    kill = rows["kill_local"]
    assert kill["time_to_safe_ms"] is not None and kill["crashed_nodes"] == []
    if not IN_VM:
        assert all(r["pass"] for r in rows.values()), {n: r["checks"] for n, r in rows.items()}
