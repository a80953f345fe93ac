"""The frame-level ECU (:mod:`firmware_py.ecu.frames`) sends, byte for byte, what the
offline runner's ECU sent in a short ``fourwics sim --mcap`` run, fed the frames of that
log it receives (the wheel ECUs are left out: their WheelStatus carries the plant's
sensed bump-stop and lift-off bits, which no frame brings)."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

from firmware_py.comm.codec import get_database
from firmware_py.comm.keys import load_keys
from firmware_py.ecu.frames import build_frame_ecu
from hil.mcap_log.reader import iter_frames

pytestmark = [pytest.mark.process]
PERIOD_NS = 20_000_000


def _sim(tmp: Path, controller: str) -> Path:
    out = tmp / f"{controller}.mcap"
    res = subprocess.run([sys.executable, "-m", "hil.cli", "sim", "--scenario", "c-road",
                          "--controller", controller, "--duration", "2", "--quiet",
                          "--mcap", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize(("controller", "nodes"), [
    ("4wics", ("center", "local_fr", "local_fl", "local_rr", "local_rl")),
    ("centralized", ("centralized",))])
def test_frame_ecu_sends_the_offline_runs_bytes(tmp_path: Path, controller: str,
                                                 nodes: tuple[str, ...]) -> None:
    log = _sim(tmp_path, controller)
    by_instant: dict[int, list[tuple[int, bytes]]] = defaultdict(list)
    for f in iter_frames(log):  # log time = send time + 1 us per earlier frame
        by_instant[f.log_time_ns // PERIOD_NS * PERIOD_NS].append((f.arbitration_id, f.data))
    db = get_database()
    for name in nodes:
        # the run's own random keys, written beside the log for exactly this
        fe = build_frame_ecu(name, load_keys(log.with_name(log.stem + ".keys.json")),
                             controller=controller)
        own = {db.spec(m).frame_id for m in db.tx_allowlist(fe.ecu.dbc_node)
               if not m.startswith("Status_")}
        sent, expected = [], []
        for t_ns in sorted(by_instant):
            frames = by_instant[t_ns]
            expected += [f for f in frames if f[0] in own]
            sent += [f for f in fe.step([f for f in frames if f[0] in fe.rx_ids], t_ns)
                     if f[0] in own]
        assert len(expected) >= 190, name  # two frames (one for centralized) a cycle
        assert sent == expected, name
