"""Logical execution time end to end on udp_multicast: a real-time ``fourwics hil`` run
computes, cycle by cycle and byte for byte, the commands and targets ``fourwics sim
--mcap`` computes for the same scenario, seed and D_apply; where frames missed their
instant (a loaded machine), only from the first miss on, and the offline run
re-simulated with exactly those misses gives the run's bytes everywhere. Process replay
of the real-time log matches every controller node, the center included."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.comm.codec import get_database
from hil.analysis.let import collect_misses, compare_frames, frames_by_cycle, miss_keys
from hil.mcap_log import read_frame_arrays
from hil.sim.offline import SimConfig, run_offline
from hil.sim.replay import replay

pytestmark = [pytest.mark.process, pytest.mark.slow]

FOURWICS = [sys.executable, "-m", "hil.cli"]
T_NS = 20_000_000
DURATION_S = 6.0
CYCLES = int(DURATION_S / 0.02)
CONTROLLERS = ("center", "local_fr", "local_fl", "local_rr", "local_rl")


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FOURWICS, *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def test_realtime_run_equals_sim_mcap_cycle_by_cycle(tmp_path: Path) -> None:
    out = tmp_path / "hil"
    res = _cli("hil", "--duration", str(DURATION_S), "--out", str(out), "--no-plots",
               "--quiet")
    assert res.returncode == 0, res.stderr
    sim = tmp_path / "sim.mcap"
    keys = out / "secoc" / "keys.json"  # the run's own random key set (mode 0600)
    assert keys.stat().st_mode & 0o777 == 0o600
    res = _cli("sim", "--scenario", "c-road", "--controller", "4wics", "--duration",
               str(DURATION_S), "--seed", "0", "--json", str(tmp_path / "sim.json"),
               "--mcap", str(sim), "--keys", str(keys), "--quiet")
    assert res.returncode == 0, res.stderr
    plant = json.loads((out / "nodes" / "plant_result.json").read_text())
    run_frames = frames_by_cycle(read_frame_arrays(out / "run.mcap"), period_ns=T_NS,
                                 t0_ns=plant["t0_epoch_ns"])
    sim_frames = frames_by_cycle(read_frame_arrays(sim), period_ns=T_NS)
    for name in ("CenterTargetsZ", "CenterTargetsY", "LocalCmd_FR", "LocalCmd_RL"):
        assert sorted(sim_frames[name]) == list(range(CYCLES)), name
    nodes = out / "nodes"
    stats = {n: json.loads((nodes / f"{n}.stats.json").read_text()) for n in CONTROLLERS}
    misses = collect_misses(stats, plant)
    cmp = compare_frames(run_frames, sim_frames, CYCLES)
    report = json.loads((out / "report.json").read_text())
    assert report["let"]["miss_count"] == len(misses)
    assert report["let"]["explained"] is True
    if not misses:
        assert cmp["identical"] and cmp["compared"] >= 6 * (CYCLES - 1), cmp
        assert report["offline"]["max_abs_rms_difference_percent"] == 0.0
    else:
        first = misses[0]["cycle"]
        assert cmp["first_differing_cycle"] is None or cmp["first_differing_cycle"] >= first
        frames: dict[int, dict[int, bytes]] = {}

        def on_frame(t_ns: int, sender: str, fid: int, data: bytes) -> None:
            frames.setdefault(fid, {}).setdefault(t_ns // T_NS, data)

        run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=DURATION_S,
                              misses=miss_keys(misses), keys_path=keys), on_frame=on_frame)
        db = get_database()
        again = {n: frames.get(db.spec(n).frame_id, {}) for n in run_frames}
        # every complete cycle on both sides, with misses as well as without
        with_misses = compare_frames(run_frames, again, CYCLES)
        assert with_misses["identical"], with_misses
        assert with_misses["compared"] + with_misses["absent_both"] >= 6 * (CYCLES - 1)
    for node in CONTROLLERS:
        rep = replay(out / "run.mcap", node)
        assert rep.misses_from is not None
        assert rep.ok, (node, rep.as_dict()["differences"][:2])
    print(json.dumps({"misses": len(misses), "first_miss": misses[0] if misses else None,
                      "equal_to_sim": f"{cmp['equal']}/{cmp['compared']}"}))
