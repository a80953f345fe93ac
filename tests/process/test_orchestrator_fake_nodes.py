"""Orchestrator process handling with stand-in node processes (fast, no controllers).

The stand-in speaks the node command line (``NAME --config FILE``): the logger writes a
real MCAP with the project writer and creates logger.ready, the plant sends BodyImu
frames for a number of cycles and exits 0, every other node idles until SIGTERM. This
tests start order, progress counting, clean stop, crash reporting and interruption
independently of the real nodes (tests/process/test_orchestrator_run.py runs those).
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

from hil.harness.orchestrator import OrchestratorOptions, prepare_run, run_hil
from hil.mcap_log import iter_frames
from hil.runtime.config import RunConfig

pytestmark = pytest.mark.process

FAKE_NODE = r'''
import math, os, signal, sys, time
from pathlib import Path
from firmware_py.comm import codec
from hil.can.bus import open_bus
from hil.runtime.config import RunConfig
import can

name, cfg = sys.argv[1], RunConfig.load(sys.argv[3])
out = Path(cfg.out_dir)
stop = []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
Path(out / f"{name}.started").write_text(str(os.getpid()))
if os.environ.get("FAKE_CRASH") == name:
    time.sleep(0.3)
    print(f"{name}: calibration file /nonexistent.json not found", file=sys.stderr)
    sys.exit(3)
bus = open_bus(cfg.bus)
if name == "logger":
    from hil.mcap_log import CodecFrameDecoder, McapCanWriter
    w = McapCanWriter(Path(cfg.mcap_path), metadata={"run_config": cfg.to_json()},
                      decoder=CodecFrameDecoder())
    (out / "logger.ready").touch()
    while not stop:
        m = bus.recv(0.05)
        if m is not None:
            w.write_message(m)
    w.close()
elif name == "plant":
    enc = codec.Encoder("BODY")
    n = int(os.environ.get("FAKE_CYCLES", "50"))
    period = float(os.environ.get("FAKE_PERIOD_S", "0.005"))
    t = time.monotonic()
    for k in range(n):
        if stop:
            break
        a = 0.5 * math.sin(2 * math.pi * k / 25)
        for msg, sig in (("BodyImu1", {"AccZ": a, "AccY": 0.0, "DriverAccZ": a,
                                       "CycleIndex": k % 16}),
                         ("BodyImu2", {"PitchAcc": a, "RollAcc": 0.0, "YawAcc": 0.0,
                                       "CycleIndex": k % 16})):
            fid, data = enc.encode(msg, sig)
            bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        (out / "plant.progress").write_text(f"{(k + 1) * 0.02:.3f} {n * 0.02:.3f}")
        t += period
        time.sleep(max(0.0, t - time.monotonic()))
else:
    while not stop:
        time.sleep(0.02)
bus.shutdown()
sys.exit(0)
'''


def _setup(tmp_path: Path, **env: str) -> tuple[RunConfig, OrchestratorOptions]:
    script = tmp_path / "fake_node.py"
    script.write_text(FAKE_NODE)
    cfg = prepare_run(RunConfig(duration_s=1.0, clock="lockstep", out_dir=str(tmp_path / "out"),
                                bus="udp_multicast:239.74.163.2"))
    opts = OrchestratorOptions(node_command=(sys.executable, str(script)), stop_timeout_s=5.0,
                               extra_env=tuple(env.items()))
    return cfg, opts


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is not running; it is reaped by its parent
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _started_pids(out: Path) -> list[int]:
    return [int(p.read_text()) for p in out.glob("*.started")]


def test_run_starts_all_nodes_counts_cycles_and_stops_them(tmp_path: Path) -> None:
    cfg, opts = _setup(tmp_path, FAKE_CYCLES="60")
    events: list[str] = []
    outcome = run_hil(cfg, opts, on_event=events.append, install_signal_handlers=False)
    assert outcome.ok, outcome.message
    assert set(outcome.children) == {"logger", "plant", "center", "local_fr", "local_fl",
                                     "local_rr", "local_rl"}
    assert all(c.returncode == 0 and not c.killed for c in outcome.children.values())
    # the logger started first and the plant last
    starts = sorted(outcome.children.values(), key=lambda c: c.start_wall_s)
    assert starts[0].name == "logger" and starts[-1].name == "plant"
    assert outcome.sim_s == pytest.approx(60 * 0.02)  # from the plant's progress file
    procs = outcome.processes()
    assert procs["plant"]["cpu_s"] > 0 and procs["plant"]["exit_code"] == 0
    assert procs["center"]["cpu_percent_run"] is not None
    assert not any(_alive(p) for p in _started_pids(Path(cfg.out_dir)))
    frames = list(iter_frames(Path(cfg.mcap_path), recover=False))  # closed cleanly
    assert Path(cfg.mcap_path) == tmp_path / "out" / "run.mcap"
    assert Path(cfg.out_dir) == tmp_path / "out" / "nodes"  # node internals
    assert 2 * 55 <= len(frames) <= 2 * 60  # udp may drop a few, never invent
    assert json.loads((Path(cfg.out_dir) / "run_config.json").read_text())["bus"].startswith(
        "udp_multicast:239.74.163.2@")


def test_crashed_node_is_named_with_exit_code_and_stderr(tmp_path: Path) -> None:
    cfg, opts = _setup(tmp_path, FAKE_CRASH="local_fl", FAKE_CYCLES="100000",
                       FAKE_PERIOD_S="0.02")
    outcome = run_hil(cfg, opts, install_signal_handlers=False)
    assert outcome.status == "crashed"
    assert outcome.failed_node == "local_fl"
    assert outcome.children["local_fl"].returncode == 3
    assert "calibration file /nonexistent.json not found" in outcome.message
    assert outcome.processes()["local_fl"]["stderr_tail"].endswith("not found")
    # the others were stopped by SIGTERM, none left behind
    assert outcome.children["plant"].signalled
    assert not any(_alive(p) for p in _started_pids(Path(cfg.out_dir)))


DRIVER = r'''
import sys
from hil.harness.orchestrator import OrchestratorOptions, run_hil
from hil.runtime.config import RunConfig
cfg = RunConfig.load(sys.argv[1])
opts = OrchestratorOptions(node_command=(sys.executable, sys.argv[2]))
outcome = run_hil(cfg, opts)
print(outcome.status)
'''


def test_sigint_to_the_orchestrator_stops_every_child(tmp_path: Path) -> None:
    cfg, _ = _setup(tmp_path)
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    env = {**os.environ, "FAKE_CYCLES": "100000", "FAKE_PERIOD_S": "0.02"}
    proc = subprocess.Popen([sys.executable, str(driver), str(Path(cfg.out_dir) /
                            "run_config.json"), str(tmp_path / "fake_node.py")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    out = Path(cfg.out_dir)
    deadline = time.monotonic() + 30
    while len(_started_pids(out)) < 7 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    pids = _started_pids(out)
    assert len(pids) == 7
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert stdout.strip() == "interrupted", stderr
    assert not any(_alive(p) for p in pids)
    assert len(list(iter_frames(Path(cfg.mcap_path), recover=False))) > 0


def test_rerun_into_the_same_folder_leaves_no_file_of_the_earlier_run(tmp_path: Path) -> None:
    cfg, opts = _setup(tmp_path, FAKE_CYCLES="20")
    run_dir = tmp_path / "out"
    assert run_hil(cfg, opts, install_signal_handlers=False).ok
    # what a report and an earlier layout leave, plus a file of the user's
    (run_dir / "plots").mkdir()
    (run_dir / "plots" / "period_old.png").write_bytes(b"png")
    (run_dir / "report.md").write_text("old report")
    (run_dir / "nodes" / "center.stats.json").write_text("{}")
    (run_dir / "notes.txt").write_text("mine")
    first = {p.relative_to(run_dir): p.stat().st_mtime_ns for p in run_dir.rglob("*")
             if p.is_file()}
    cfg2 = prepare_run(RunConfig(duration_s=1.0, clock="lockstep", controller="passive",
                                 out_dir=str(run_dir), bus="udp_multicast:239.74.163.2"))
    assert run_hil(cfg2, opts, install_signal_handlers=False).ok
    after = {p.relative_to(run_dir): p.stat().st_mtime_ns for p in run_dir.rglob("*")
             if p.is_file()}
    kept = {p for p in after if p in first and after[p] == first[p] and p.suffix != ".started"}
    assert kept == {Path("notes.txt")}, kept  # the user's file only (and the stand-ins')
    assert not (run_dir / "plots").exists() and not (run_dir / "report.md").exists()
    assert not (run_dir / "nodes" / "center.stats.json").exists()
    assert (run_dir / "run.mcap").is_file()
    assert not list((run_dir / "nodes").glob("*.ready"))  # lifecycle files are gone


def test_report_of_a_crashed_run_never_passes(tmp_path: Path) -> None:
    from hil.reports.hil_run import write_report

    cfg, opts = _setup(tmp_path, FAKE_CRASH="local_fl", FAKE_CYCLES="100000",
                       FAKE_PERIOD_S="0.02")
    outcome = run_hil(cfg, opts, install_signal_handlers=False)
    assert outcome.status == "crashed"
    facts = {k: v for k, v in outcome.to_dict().items() if k != "processes"}
    report = write_report(tmp_path / "out", plots=False,
                          processes=outcome.processes(), run=facts)
    assert report["run"]["status"] == "crashed"
    assert report["run"]["failed_node"] == "local_fl"
    assert report["targets"]["all_pass"] is False
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text())
    assert on_disk["run"]["status"] == "crashed" and on_disk["targets"]["all_pass"] is False
    head = (tmp_path / "out" / "report.md").read_text().splitlines()[:3]
    assert head[2].startswith("**Run CRASHED: the targets are not met**"), head
