"""HIL runs on a real SocketCAN vcan0 (issue 5): lockstep ride equivalence, a real-time
run checked by the timing analysis, candump as an independent observer, kernel filters.

Run with ``bash hil/vm/run-vcan-tests.sh`` (boots a VM where the host has no vcan) or
``pytest -m vcan`` on a host with ``vcan0`` up. Inside the emulated VM timing is not
representative, so only functional properties are asserted there.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from firmware_py.comm.codec import get_database
from hil.analysis.timing import analyze_file
from hil.can.topology import message_buses, topology_specs
from hil.harness.transport_floor import PING_ID, PONG_ID, STOP_ID
from hil.mcap_log import iter_frames
from hil.runtime.config import DBC_NODES
from hil.sim.offline import SimConfig, result_metrics, run_offline
from hil.vm import probe
from hil.vm.pytest_support import require_vcan

pytestmark = pytest.mark.vcan

IN_VM = probe.in_vm()
RUN_TIMEOUT_S = 1200.0 if IN_VM else 300.0
# Under emulation (TCG on a 2-core host) these real-time runs take most of the CI's VM
# budget each and their timing is the emulator's: opt in there (on a host with vcan they
# always run)
REALTIME_OPT_IN = "FOURWICS_VCAN_REALTIME"
heavy_realtime = pytest.mark.skipif(
    IN_VM and os.environ.get(REALTIME_OPT_IN) != "1",
    reason=f"real-time comparison in the emulated VM: set {REALTIME_OPT_IN}=1 to run it")
SOL_CAN_RAW = 101  # linux/can.h
CAN_RAW_FILTER = 1
CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)\s*$")


@pytest.fixture
def channel() -> str:
    return require_vcan("vcan0")


def run_hil(out: Path, channel: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``fourwics hil`` on socketcan, generous start-up and lockstep timeouts in the VM."""
    cmd = [sys.executable, "-m", "hil.cli", "hil", "--bus", f"socketcan:{channel}",
           "--out", str(out), "--quiet", "--no-plots",
           "--startup-timeout", "300" if IN_VM else "60",
           "--logger-timeout", "300" if IN_VM else "60",
           "--lockstep-timeout-ms", "20000" if IN_VM else "2000", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          check=False)
    assert proc.returncode == 0, f"fourwics hil failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_lockstep_4wics_on_vcan_matches_offline(channel: str, tmp_path: Path) -> None:
    duration = 2.0
    run_hil(tmp_path, channel, "--clock", "lockstep", "--scenario", "c-road",
            "--controller", "4wics", "--duration", str(duration), "--no-offline")
    plant = json.loads((tmp_path / "nodes" / "plant_result.json").read_text())
    assert plant["completed"] and plant["lockstep"]["timeouts"] == 0
    hil = plant["metrics"]
    ref = result_metrics(run_offline(SimConfig(scenario="c-road", controller="4wics",
                                               duration_s=duration)))
    for sig in ("driver", "heave", "pitch", "roll"):
        a, b = hil["rms"][sig], ref["rms"][sig]
        assert abs(a - b) <= 0.02 * b, f"{sig}: HIL {a:.5f} vs offline {b:.5f}"
    assert abs(hil["max_travel_m"] - ref["max_travel_m"]) <= 0.02 * ref["max_travel_m"]


# the transport-floor ping-pong runs before the logger starts: on the bus, not in the log
FLOOR_IDS = frozenset((PING_ID, PONG_ID, STOP_ID))


def _candump_frames(text: str) -> list[tuple[int, bytes]]:
    frames = []
    for line in text.splitlines():
        m = CANDUMP_LINE.match(line)
        if m and int(m.group(3), 16) not in FLOOR_IDS:
            frames.append((int(m.group(3), 16), bytes.fromhex(m.group(4))))
    return frames


def _candump(channel: str) -> subprocess.Popen[str]:
    candump = shutil.which("candump")
    assert candump, "candump (Debian can-utils) is needed as the independent observer"
    # the observer must not drop frames: a large socket buffer (-r, forced as root) and,
    # where chrt exists, a real-time priority above the nodes' (they run SCHED_FIFO 49-52)
    cmd = [candump, "-L", "-r", str(8 << 20), channel]
    chrt = shutil.which("chrt")
    if chrt:
        cmd = [chrt, "-f", "80", *cmd]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def by_id(frames: list[tuple[int, bytes]]) -> dict[int, list[bytes]]:
    """Frames grouped by CAN ID, in order. Two sockets on one vcan see each ID in the same
    order, but the interleaving of near-simultaneous frames from senders on different
    CPUs is per socket (vcan delivers them on those CPUs in parallel)."""
    out: dict[int, list[bytes]] = {}
    for fid, data in frames:
        out.setdefault(fid, []).append(data)
    return out


@heavy_realtime
def test_split_topology_each_vcan_equals_the_mcap(channel: str, tmp_path: Path) -> None:
    """--topology split on vcan0..vcan4: candump on each bus sees exactly the frames the
    MCAP holds for that bus (by its channel), byte for byte, each ID in order."""
    specs = topology_specs(f"socketcan:{channel}")
    devs = {name: spec.split(":", 1)[1] for name, spec in specs.items()}
    for dev in devs.values():
        require_vcan(dev)
    dumps = {name: _candump(dev) for name, dev in devs.items()}
    outs: dict[str, str] = {}
    try:
        time.sleep(0.5)
        run_hil(tmp_path, channel, "--clock", "realtime", "--scenario", "bump",
                "--controller", "4wics", "--duration", "1", "--no-offline",
                "--topology", "split", *(("--rt-priority", "0") if IN_VM else ()))
        time.sleep(0.5)
    finally:
        for name, d in dumps.items():
            d.send_signal(signal.SIGINT)
            outs[name] = d.communicate(timeout=30)[0]
    frames = list(iter_frames(tmp_path / "run.mcap"))
    where = message_buses()
    db = get_database()
    for name in specs:
        logged = [(f.arbitration_id, f.data) for f in frames if f.channel == name]
        assert logged, f"nothing logged on {name}"
        assert all(where[db.by_id[i].name] == name for i, _ in logged), name
        assert by_id(_candump_frames(outs[name])) == by_id(logged), name
    assert sum(1 for f in frames if f.channel in specs) == len(frames)


def test_realtime_run_logged_frame_for_frame_like_candump(channel: str,
                                                          tmp_path: Path) -> None:
    dump = _candump(channel)
    try:
        time.sleep(0.5)  # candump's socket is open before the first node starts
        # in the emulated VM, SCHED_FIFO only starves the slowest node: plain scheduling
        # one bus: candump on vcan0 sees every frame (the split topology has its own test)
        run_hil(tmp_path, channel, "--clock", "realtime", "--scenario", "bump",
                "--controller", "4wics", "--duration", "1", "--no-offline",
                "--topology", "single", *(("--rt-priority", "0") if IN_VM else ()))
        time.sleep(0.5)
    finally:
        dump.send_signal(signal.SIGINT)
        out, err = dump.communicate(timeout=30)
    seen = _candump_frames(out)
    logged = [(f.arbitration_id, f.data) for f in iter_frames(tmp_path / "run.mcap")]
    assert logged, "the MCAP log is empty"
    if IN_VM and len(seen) < len(logged):
        # under TCG on a loaded host the observer itself can drop frames (the logger
        # kept more): every frame candump saw must then be in the log, per ID in order
        got, want = by_id(logged), by_id(seen)
        for fid, datas in want.items():
            it = iter(got.get(fid, []))
            assert all(any(d == x for x in it) for d in datas), hex(fid)
    else:
        assert len(seen) == len(logged), (len(seen), len(logged), err)
        assert by_id(seen) == by_id(logged)  # same frames and bytes, per ID in order
    # the timing analysis accepts the log (functional checks; timing is emulated in a VM)
    report = analyze_file(tmp_path / "run.mcap").report
    plant_stats = (tmp_path / "nodes" / "plant.stats.json").read_text()
    plant_log = tmp_path / "nodes" / "plant.log"  # dropped when empty
    plant_err = plant_log.read_text()[-3000:] if plant_log.exists() else ""
    # command -> applied needs commands that answer the wheel's latest sensor frame in
    # time (issue 20's wheel guard); under emulation nearly every cycle is late (49 of 50
    # deadline misses measured in the VM), so there only the sensor -> command chain
    want = {"sensor_to_command"} | (set() if IN_VM else {"command_to_applied"})
    assert set(report["chains"]) >= want, (sorted(report["chains"]), plant_stats, plant_err)
    assert report["log"]["closed_cleanly"]
    msgs = report["messages"]
    assert msgs["BodyPreview"]["count"] == 50  # 1 s at 50 Hz
    if IN_VM:
        # under emulation the nodes miss most logical-execution instants (measured: one
        # CenterTargetsZ in 50 cycles), so the per-message counts below say nothing
        # there: the VM checks the logging (frame for frame like candump) and the chain
        return
    assert msgs["CenterTargetsZ"]["count"] >= 45
    for name, m in msgs.items():
        assert m["crc_errors"] == 0, name
    def count(name: str) -> int:
        return int(msgs.get(name, {}).get("count", 0))

    assert all(count(f"LocalCmd_{w}") >= 1 for w in ("FR", "FL", "RR", "RL"))
    assert sum(count(f"WheelStatus_{w}") for w in ("FR", "FL", "RR", "RL")) >= 1
    if not IN_VM:
        # in the emulated VM answers come late and unevenly: functional checks only
        for wheel in ("FR", "FL", "RR", "RL"):
            for chain in ("sensor_to_command", "command_to_applied"):
                assert report["chains"][chain][wheel]["count"] >= 40, (chain, wheel)
    if not IN_VM:
        assert report["chains"]["sensor_to_command"]["FR"]["p99_us"] < 20_000


def test_node_kernel_filter_passes_only_its_messages(channel: str) -> None:
    """A local node's receive filter, installed in the kernel, drops the other wheels."""
    db = get_database()
    rx = db.rx_messages(DBC_NODES["local_fr"][0])
    bus = can.Bus(interface="socketcan", channel=channel, can_filters=db.filters_for(rx))
    tx = can.Bus(interface="socketcan", channel=channel)
    try:
        sock = socket.socket(fileno=__import__("os").dup(bus.fileno()))
        raw = sock.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 8 * 64)
        sock.close()
        kernel = sorted(struct.unpack(f"={len(raw) // 4}I", raw)[0::2])
        assert kernel == sorted(db.spec(n).frame_id for n in rx)
        wanted = db.spec("WheelSensor_FR").frame_id
        other = db.spec("WheelSensor_RL").frame_id
        for fid in (other, wanted, other):
            tx.send(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False))
        got = bus.recv(10.0 if IN_VM else 2.0)
        assert got is not None and got.arbitration_id == wanted
        assert bus.recv(0.3) is None
    finally:
        bus.shutdown()
        tx.shutdown()


@heavy_realtime
def test_realtime_on_vcan_equals_offline_byte_for_byte_or_the_misses_explain_it(
        channel: str, tmp_path: Path) -> None:
    """Logical execution time on SocketCAN: the commands and targets of a real-time run
    equal the offline run's cycle by cycle; where the (emulated) host missed instants,
    the offline run re-simulated with exactly those misses equals the run everywhere."""
    from hil.analysis.let import collect_misses, compare_frames, frames_by_cycle, miss_keys
    from hil.mcap_log import read_frame_arrays

    duration, period_ns = 6.0, 20_000_000
    run_hil(tmp_path, channel, "--scenario", "c-road", "--controller", "4wics",
            "--duration", str(duration))
    nodes = tmp_path / "nodes"
    stats = {p.name.split(".")[0]: json.loads(p.read_text())
             for p in nodes.glob("*.stats.json")}
    plant = json.loads((nodes / "plant_result.json").read_text())
    misses = collect_misses(stats, plant)
    run = frames_by_cycle(read_frame_arrays(tmp_path / "run.mcap"), period_ns=period_ns,
                          t0_ns=plant["t0_epoch_ns"])
    db = get_database()
    frames: dict[int, dict[int, bytes]] = {}

    def on_frame(t_ns: int, sender: str, fid: int, data: bytes) -> None:
        frames.setdefault(fid, {}).setdefault(t_ns // period_ns, data)

    # the run's own random keys and its sensor ECUs' trips: the same MAC bytes
    run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=duration,
                          misses=miss_keys(misses), keys_path=tmp_path / "secoc" / "keys.json",
                          trips=tuple(sorted(plant["secoc"]["trips"].items()))),
                on_frame=on_frame)
    ref = {n: frames.get(db.spec(n).frame_id, {}) for n in run}
    cmp = compare_frames(run, ref, int(duration / 0.02))
    # every complete cycle: equal on both sides, or absent on both (a give-up)
    assert cmp["identical"], cmp
    assert cmp["compared"] + cmp["absent_both"] >= 6 * int(duration / 0.02 - 1), cmp
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["let"]["miss_count"] == len(misses) and report["let"]["explained"] is True
    if not IN_VM:  # a host with vcan0 up and no emulation: no misses at all
        assert not misses, misses[:5]
