"""End-to-end ``fourwics hil`` runs with the real node processes (short ones).

Lockstep 3 s run -> run.mcap + report.json with a passing ride comparison against the
offline runner; Ctrl-C (SIGINT) stops every child and leaves a valid log; a node that
fails at start-up is reported with its exit code and stderr; ``--external`` uses a node
started separately on the same bus.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_py.comm import codec
from firmware_py.comm.keys import provision_keys
from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.harness.orchestrator import pick_udp_port
from hil.mcap_log import iter_frames, read_frame_arrays

pytestmark = [pytest.mark.process, pytest.mark.slow]

FOURWICS = [sys.executable, "-m", "hil.cli"]
REPORT_KEYS = ("messages", "chains", "bus_load", "nodes", "ride", "offline", "processes",
               "targets", "config")


def _hil(*args: str, timeout: float = 150) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FOURWICS, "hil", *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_lockstep_run_end_to_end_matches_offline(tmp_path: Path) -> None:
    out = tmp_path / "hil"
    res = _hil("--clock", "lockstep", "--duration", "3", "--out", str(out), "--no-plots")
    assert res.returncode == 0, res.stderr
    assert "ride_vs_offline_percent" in res.stdout
    report = json.loads((out / "report.json").read_text())
    for key in REPORT_KEYS:
        assert key in report, key
    assert report["ride"]["cycles"] == 150
    assert report["offline"]["samples_compared"] == 150
    # deterministic lockstep: only CAN quantisation separates HIL from offline
    assert report["targets"]["ride_vs_offline_percent"]["pass"] is True
    assert report["offline"]["max_abs_rms_difference_percent"] < 1.0
    assert report["targets"]["lost_frames"]["pass"] is True
    # every message the nodes send in every complete cycle, every node's LET record: a
    # lockstep run passes what applies to it, on data
    assert report["coverage"]["passed"] is True, report["coverage"]["missing"]
    assert report["coverage"]["messages"]["LocalCmd_RL"]["cycles"] == 149
    assert len(report["coverage"]["let_records"]["present"]) == 9
    assert report["targets"]["offline_bytes"]["pass"] is True
    assert report["targets"]["all_pass"] is True
    for name in ("logger", "plant", "center", "local_fr", "local_fl", "local_rr", "local_rl"):
        p = report["processes"][name]
        assert p["exit_code"] == 0 and not p["killed"], name
        assert p["cpu_s"] > 0
    assert report["chains"]["sensor_to_command"]["FR"]["count"] == 150
    assert list(iter_frames(out / "run.mcap", recover=False))  # closed cleanly


def test_sigint_stops_all_children_and_keeps_a_valid_log(tmp_path: Path) -> None:
    out = tmp_path / "hil"
    proc = subprocess.Popen([*FOURWICS, "hil", "--duration", "60", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / "nodes" / "plant.progress").exists() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    time.sleep(1.5)  # some simulated seconds on the road
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    info = json.loads((out / "nodes" / "processes.json").read_text())
    assert info["status"] == "interrupted"
    # the report says so: run.status, never a pass, and in report.md's first lines
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "interrupted"
    assert report["run"]["requested_duration_s"] == 60
    assert 0 < report["run"]["simulated_s"] < 60
    assert report["targets"]["all_pass"] is False
    head = (out / "report.md").read_text().splitlines()[:4]
    assert any("Run INTERRUPTED" in line for line in head), head
    pids = [p["pid"] for p in info["processes"].values()]
    assert len(pids) == 7
    assert not any(_alive(pid) for pid in pids)
    assert all(p["exit_code"] == 0 for p in info["processes"].values()), info["processes"]
    fa = read_frame_arrays(out / "run.mcap", recover=False)  # raises unless closed cleanly
    assert fa.status.finished
    assert (fa.arbitration_id == codec.frame_id_of("BodyImu1")).sum() > 20


def test_a_calibration_a_node_would_refuse_is_bad_input(tmp_path: Path) -> None:
    """Found before any process starts (it used to fail in the node, exit 1)."""
    bad_cal = tmp_path / "broken_calibration.json"
    bad_cal.write_text('{"kind": "4wics", "this is": "not a calibration"}')
    out = tmp_path / "hil"
    res = _hil("--clock", "lockstep", "--duration", "2", "--calibration", str(bad_cal),
               "--out", str(out))
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "calibration" in res.stderr.lower()
    assert not out.exists()


def test_external_node_started_separately(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    ext_log = tmp_path / "ext"
    ext_log.mkdir()
    # the vehicle's keys, given to the external node and to the run alike
    keys = str(provision_keys(tmp_path / "car.json"))
    ext = subprocess.Popen([sys.executable, "-m", "hil.cli", "node", "local_fr", "--bus", bus,
                            "--clock", "lockstep", "--keys", keys], cwd=ext_log,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    try:
        out = tmp_path / "hil"
        res = _hil("--clock", "lockstep", "--duration", "2", "--bus", bus,
                   "--external", "local_fr", "--out", str(out), "--no-plots", "--keys", keys)
        assert res.returncode == 0, res.stderr
        assert ext.poll() is None  # the orchestrator did not stop what it did not start
    finally:
        ext.send_signal(signal.SIGTERM)
        _, ext_err = ext.communicate(timeout=20)
    assert ext.returncode == 0, ext_err
    report = json.loads((out / "report.json").read_text())
    assert report["processes"]["local_fr"] == {"external": True, "exit_code": None}
    procs = json.loads((out / "nodes" / "processes.json").read_text())["processes"]
    assert "local_fr" not in procs or procs["local_fr"]["external"]
    # the external local answered every cycle: its commands are in the log
    assert report["messages"]["LocalCmd_FR"]["count"] == 100
    assert report["plant"]["commands"]["applied"][0] == 100
    assert report["targets"]["ride_vs_offline_percent"]["pass"] is True
    assert os.path.isfile(out / "run.mcap")
    # with --keys FILE the ECUs' SecOC state is kept beside the key file
    assert (tmp_path / "car.state" / "plant.json").is_file()
