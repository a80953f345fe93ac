"""HIL nodes as real OS processes over udp_multicast (a unique port per test)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import pytest

from firmware_py.comm.codec import Decoder, Encoder, Mode, example_signals, frame_id_of
from firmware_py.comm.keys import development_keys, provision_keys
from firmware_py.comm.secoc import Freshness
from hil.analysis.timing import analyze_file
from hil.can.bus import open_bus, udp_spec
from hil.mcap_log import iter_frames, read_metadata
from hil.runtime.config import RunConfig
from hil.runtime.launch import start_node, stderr_tail, stop_node, wait_ready
from hil.sim.offline import SimConfig, result_metrics, run_offline
from hil.sim.replay import replay

pytestmark = pytest.mark.process

_PORT_BASE = 30000 + (os.getpid() * 13) % 20000
_ports = iter(range(_PORT_BASE, _PORT_BASE + 100))
BODY = ("driver", "heave", "pitch", "roll", "lateral", "yaw")


def _spec() -> str:
    return udp_spec(next(_ports))


def _write_config(out: Path, **kw: Any) -> Path:
    # a key set of this run (as `fourwics hil` provisions one), the nodes' state beside it
    keys = provision_keys(out / "secoc" / "keys.json")
    cfg = RunConfig(out_dir=str(out), startup_timeout_s=40.0, keys_path=str(keys),
                    state_dir=str(out / "secoc" / "state"), **kw)
    path = out / "run_config.json"
    path.write_text(cfg.to_json())
    return path


def _run_system(out: Path, cfg_path: Path, *, during: Any = None,
                timeout_s: float = 120.0) -> dict[str, int]:
    """Logger, controller nodes and plant; returns every node's exit code."""
    cfg = RunConfig.load(cfg_path)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        procs["logger"] = start_node("logger", cfg_path, log_dir=out)
        wait_ready(procs["logger"], out / "logger.ready", 40)
        for n in cfg.controller_nodes:
            procs[n] = start_node(n, cfg_path, log_dir=out)
        for n in cfg.controller_nodes:
            wait_ready(procs[n], out / f"{n}.ready", 40)
        procs["plant"] = start_node("plant", cfg_path, log_dir=out)
        if during is not None:
            during(procs)
        try:
            procs["plant"].wait(timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"plant did not finish:\n{stderr_tail(procs['plant'])}")
    finally:
        codes = {n: stop_node(p) for n, p in procs.items()}
    return codes


def _result(out: Path) -> dict[str, Any]:
    return json.loads((out / "plant_result.json").read_text())


def _sim_time(out: Path) -> float:
    try:
        return float((out / "plant.progress").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 0.0


def _rel(a: float, b: float) -> float:
    if b == 0.0:  # e.g. no lateral excitation on the bump road
        return 0.0 if abs(a) < 1e-9 else float("inf")
    return abs(a - b) / abs(b) * 100.0


def _compare_with_offline(res: dict[str, Any], tol_pct: float) -> dict[str, float]:
    off = run_offline(SimConfig(scenario=res["scenario"], controller=res["controller"],
                                duration_s=res["steps"] * res["plant_dt_s"], seed=res["seed"]))
    mo, mh = result_metrics(off), res["metrics"]
    diffs = {f"rms.{k}": _rel(mh["rms"][k], mo["rms"][k]) for k in BODY}
    diffs.update({f"peak.{k}": _rel(mh["peak"][k], mo["peak"][k]) for k in BODY})
    for k in ("weighted_rms_driver", "force_rms_N", "max_travel_m"):
        diffs[k] = _rel(mh[k], mo[k])
    worst = max(diffs, key=lambda k: diffs[k])
    assert diffs[worst] <= tol_pct, f"{worst} differs by {diffs[worst]:.2f} % from offline"
    return diffs


def _recv_named(bus: can.BusABC, dec: Decoder, names: set[str], timeout_s: float
                ) -> dict[str, Any]:
    got: dict[str, Any] = {}
    deadline = time.monotonic() + timeout_s
    while names - got.keys() and time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is None:
            continue
        d = dec.decode(msg.arbitration_id, msg.data)
        if d.name in names and d.ok:
            got[d.name] = d
    return got


def test_local_node_answers_sensor_and_target_frames_and_survives_garbage(
        tmp_path: Path) -> None:
    spec = _spec()
    proc = subprocess.Popen(
        # lockstep: ECU time from the frames' cycles, so this test's own timing on a loaded
        # machine cannot make a frame late (real-time LET is the determinism test's)
        [sys.executable, "-m", "hil.cli", "node", "local_fr", "--bus", spec, "--clock",
         "lockstep", "--out", str(tmp_path), "--development-keys"],
        stderr=(tmp_path / "err.log").open("wb"))
    bus = open_bus(spec)
    try:
        deadline = time.monotonic() + 40
        while not (tmp_path / "local_fr.ready").exists():
            assert proc.poll() is None, (tmp_path / "err.log").read_text()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        dec = Decoder()
        assert _recv_named(bus, dec, {"Status_LOCAL_FR"}, 5.0), "no status from local_fr"
        # the fake center, wheel and body hold the development keys the node was given
        keys, fresh = development_keys(), Freshness()
        fresh.trips.update({"WHEEL_FR": 1, "BODY": 1})
        wheel = Encoder("WHEEL_FR", keys=keys, freshness=fresh)
        center = Encoder("CENTER", keys=keys, freshness=fresh)
        # garbage first: bad CRC, bad DLC, unknown and extended ids, out-of-range value
        fid, data = wheel.encode("WheelSensor_FR", example_signals("WheelSensor_FR"))
        for arb, payload, ext in [(fid, bytes([data[0] ^ 0x55]) + data[1:], False),
                                  (fid, data[:3], False), (0x7FF, b"\xff" * 8, False),
                                  (0x1ABCDEF, b"\x00", True), (0x0A0, b"\x00" * 8, False)]:
            bus.send(can.Message(arbitration_id=arb, data=payload, is_extended_id=ext,
                                 is_fd=len(payload) > 8))
        time.sleep(0.2)
        while bus.recv(0.05) is not None:  # (before the first cycle: nothing to answer)
            pass
        wheel.reset()
        # the sources' trips first (as the plant sends them at start-up)
        body = Encoder("BODY", keys=keys, freshness=fresh)
        for enc, name in ((wheel, "TripSync_WHEEL_FR"), (body, "TripSync_BODY")):
            yid, ydata = enc.encode(name, {"TripCounter": 1})
            bus.send(can.Message(arbitration_id=yid, data=ydata, is_extended_id=False,
                                 is_fd=True))
        # one sensor frame first: the local learns the cycle count the targets' MACs use
        # (a target before any sensor frame cannot be verified: BAD_MAC)
        sid, sdata = wheel.encode("WheelSensor_FR", {
            "SprungAcc": 0.0, "UnsprungAcc": 1.0, "SuspDefl": 0.01, "SuspDeflRate": 0.05,
            "SprungAccY": 0.0, "CycleIndex": 0, "CycleCount": 0})
        bus.send(can.Message(arbitration_id=sid, data=sdata, is_extended_id=False, is_fd=True))
        _recv_named(bus, dec, {"LocalCmd_FR", "LocalReport_FR"}, 1.0)
        answers = []
        for k in range(1, 7):
            tc = center.counters.peek("CenterTargetsZ")
            fresh.observe(k)  # the cycle the targets answer (the preview's CycleCount)
            for name, prefix in (("CenterTargetsZ", "AccZ"), ("CenterTargetsY", "AccY")):
                tid, tdata = center.encode(name, {f"{prefix}_FR": 0.5, f"{prefix}_FL": 0.0,
                                                  f"{prefix}_RR": 0.0, f"{prefix}_RL": 0.0,
                                                  "CycleIndex": k})
                bus.send(can.Message(arbitration_id=tid, data=tdata, is_extended_id=False,
                                     is_fd=True))
            sc = wheel.counters.peek("WheelSensor_FR")
            sid, sdata = wheel.encode("WheelSensor_FR", {
                "SprungAcc": 0.1 * k, "UnsprungAcc": 1.0, "SuspDefl": 0.01,
                "SuspDeflRate": 0.05, "SprungAccY": 0.0, "CycleIndex": k, "CycleCount": k})
            bus.send(can.Message(arbitration_id=sid, data=sdata, is_extended_id=False,
                                 is_fd=True))
            got = _recv_named(bus, dec, {"LocalCmd_FR", "LocalReport_FR"}, 2.0)
            assert "LocalCmd_FR" in got, f"no LocalCmd_FR for cycle {k}"
            cmd = got["LocalCmd_FR"].signals
            answers.append((cmd["SensorCounter"], cmd["TargetCounter"], cmd["Mode"]))
            assert cmd["CycleIndex"] == k == got["LocalReport_FR"].signals["CycleIndex"]
            assert got["LocalReport_FR"].signals["TargetCounter"] == tc
            assert (cmd["SensorCounter"], cmd["TargetCounter"]) == (sc, tc)
        assert all(mode == Mode.ACTIVE for _, _, mode in answers)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        bus.shutdown()
    stats = json.loads((tmp_path / "local_fr.stats.json").read_text())
    assert stats["rx"]["bad_crc"] >= 1 and stats["rx"]["bad_dlc"] >= 1
    # the six answered cycles; cycle 0, opened by the garbage sensor frames, was given up
    # after the lockstep wait (its three inputs counted missing: the priming frame came
    # after it)
    assert stats["cycles"] == 6 and stats["let"]["count"] == 3, stats["let"]


@pytest.mark.slow
def test_lockstep_4wics_matches_offline(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path, scenario="c-road", controller="4wics", duration_s=5.0,
                        clock="lockstep", bus=_spec(), lockstep_timeout_ms=2000.0)
    codes = _run_system(tmp_path, cfg)
    assert codes == dict.fromkeys(codes, 0)
    res = _result(tmp_path)
    assert res["completed"] and res["cycles"] == 250
    assert res["lockstep"]["timeouts"] == 0
    assert res["commands"]["applied"] == [250] * 4 and res["commands"]["missing"] == [0] * 4
    diffs = _compare_with_offline(res, tol_pct=2.0)
    assert max(diffs.values()) < 1e-6, diffs  # the same ECUs, codec and plant loop
    # byte-identical LocalCmd frames, cycle by cycle, against the offline run
    cmd_ids = {frame_id_of(f"LocalCmd_{w}"): w for w in ("FR", "FL", "RR", "RL")}
    hil: dict[str, list[bytes]] = {w: [] for w in cmd_ids.values()}
    for fr in iter_frames(tmp_path / "run.mcap"):
        if fr.arbitration_id in cmd_ids:
            hil[cmd_ids[fr.arbitration_id]].append(fr.data)
    off: dict[str, list[bytes]] = {w: [] for w in cmd_ids.values()}

    def on_frame(t_ns: int, sender: str, fid: int, data: bytes) -> None:
        if fid in cmd_ids:
            off[cmd_ids[fid]].append(data)

    run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=5.0,
                          keys_path=tmp_path / "secoc" / "keys.json",
                          trips=tuple(sorted(res["secoc"]["trips"].items()))),
                on_frame=on_frame)
    for w in hil:
        assert len(hil[w]) == len(off[w]) == 250
        first = next((k for k in range(250) if hil[w][k] != off[w][k]), None)
        assert first is None, f"LocalCmd_{w} differs first at cycle {first}"
    for node in ("center", "local_fr", "local_rl"):  # process replay of the log: exact
        rep = replay(tmp_path / "run.mcap", node)
        assert rep.ok and rep.compared == 500, rep.as_dict()
    report = analyze_file(tmp_path / "run.mcap").report
    assert report["log"]["closed_cleanly"]
    assert report["messages"]["LocalCmd_FR"]["count"] == 250
    # every command answers a logged sensor frame (a rare one logged before its trigger,
    # when the logger reads the two out of order, is the analysis's, not the ECUs')
    chain = report["chains"]["sensor_to_command"]["FR"]
    assert chain["count"] >= 249 and chain["unmatched"] <= 1, chain
    meta = read_metadata(tmp_path / "run.mcap")["fourwics.run"]
    assert json.loads(meta["run_config"])["controller"] == "4wics"
    assert meta["publish_time"] == "sender timestamp"


@pytest.mark.slow
def test_lockstep_centralized_matches_offline(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path, scenario="bump", controller="centralized", duration_s=2.0,
                        clock="lockstep", bus=_spec(), lockstep_timeout_ms=2000.0)
    codes = _run_system(tmp_path, cfg)
    assert codes == dict.fromkeys(codes, 0)
    res = _result(tmp_path)
    assert res["completed"] and res["lockstep"]["timeouts"] == 0
    assert res["commands"]["messages"][0] == "CentralCmd_FR"
    diffs = _compare_with_offline(res, tol_pct=2.0)
    assert max(diffs.values()) < 1e-6, diffs  # the same ECUs, codec and plant loop


@pytest.mark.slow
def test_dead_peers_make_wheels_and_locals_fall_back(tmp_path: Path) -> None:
    """Kill local_fr (its wheel goes to zero force within 3 cycles), then the center
    (the other locals go HOLD -> DECAY -> PASSIVE); lockstep timeouts are counted."""
    cfg = _write_config(tmp_path, scenario="c-road", controller="4wics", duration_s=2.4,
                        clock="lockstep", bus=_spec(), lockstep_timeout_ms=60.0)

    def kill_peers(procs: dict[str, subprocess.Popen[bytes]]) -> None:
        for node, at_s in (("local_fr", 0.8), ("center", 1.2)):
            deadline = time.monotonic() + 60
            while _sim_time(tmp_path) < at_s:
                assert procs["plant"].poll() is None, stderr_tail(procs["plant"])
                assert time.monotonic() < deadline
                time.sleep(0.01)
            procs[node].kill()

    codes = _run_system(tmp_path, cfg, during=kill_peers)
    assert codes["plant"] == 0 and codes["local_fl"] == 0
    res = _result(tmp_path)
    assert res["completed"] and res["lockstep"]["timeouts"] > 0
    assert res["commands"]["missing"][0] > 0  # FR
    drops = [e for e in res["commands"]["timeouts"] if e["wheel"] == "FR"]
    assert drops, "wheel FR never dropped to zero force"
    # stale 65 ms after the last command: at most 3 cycles after the first missing one
    assert drops[0]["t_s"] - drops[0]["last_command_t_s"] <= 0.065 + 0.020
    modes = []
    dec = Decoder()
    from hil.mcap_log import iter_frames

    for f in iter_frames(tmp_path / "run.mcap"):
        d = dec.decode(f.arbitration_id, f.data)
        if d.name == "LocalCmd_FL" and d.ok:
            modes.append((int(d.signals["Mode"]), float(d.signals["ForceCmd"])))
    seq = [m for i, (m, _) in enumerate(modes) if i == 0 or m != modes[i - 1][0]]
    # after the center's death: HOLD, DECAY, PASSIVE (a loaded machine may show an earlier
    # HOLD blip: three cycles in a row whose target came after the 30 ms lockstep wait)
    assert seq[0] == Mode.ACTIVE and seq[-4:] == [Mode.ACTIVE, Mode.HOLD, Mode.DECAY,
                                                   Mode.PASSIVE], seq
    assert modes[-1] == (Mode.PASSIVE, 0.0)


@pytest.mark.slow
def test_realtime_run_completes_with_readable_log(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path, scenario="c-road", controller="4wics", duration_s=3.0,
                        clock="realtime", bus=_spec(), realtime_priority=10)
    codes = _run_system(tmp_path, cfg)
    assert codes == dict.fromkeys(codes, 0)
    res = _result(tmp_path)
    assert res["completed"] and res["cycles"] == 150
    # every 1 ms step integrated; each cycle's first frames sent at its instant
    assert res["steps"] == 3000
    assert res["release"]["lateness_us"]["p50"] is not None
    assert set(res["let"]["wheels"]) == {"WHEEL_FR", "WHEEL_FL", "WHEEL_RR", "WHEEL_RL"}
    report = analyze_file(tmp_path / "run.mcap").report
    assert report["log"]["closed_cleanly"]
    assert report["messages"]["BodyPreview"]["count"] == 150
    # the chains are there in most cycles; how many a run misses is a timing figure (the
    # main job's report), not this test's: 3 s runs with their start-up miss a few more
    for chain in ("sensor_to_command", "command_to_applied"):
        assert report["chains"][chain]["FR"]["count"] >= 120
    # the numbers behind the report's targets (not asserted: this machine is shared)
    summary = {
        "target_jitter_p99_ms": report["messages"]["CenterTargetsZ"]["jitter_ms"]["p99"],
        "sensor_to_command_p99_us": report["chains"]["sensor_to_command"]["FR"]["p99_us"],
        "command_to_applied_p99_us": report["chains"]["command_to_applied"]["FR"]["p99_us"],
        "cpu_percent": {n: json.loads((tmp_path / f"{n}.stats.json").read_text())[
            "loop_cpu_percent"] for n in codes},
    }
    for node in ("center", "local_fr"):  # with the nodes' LET records: exact
        rep = replay(tmp_path / "run.mcap", node)
        assert rep.ok and rep.misses_from is not None, rep.as_dict()
    print(json.dumps(summary, indent=1))
