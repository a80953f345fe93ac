"""One analysis, several sources: a run's run.mcap and its conversions to candump .log,
.blf and .asc by ``python -m can.logconvert`` give the same per-message statistics and
chain percentiles, within each format's timestamp resolution."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from firmware_py.comm import codec
from hil.analysis.timing import analyze_log
from hil.bench.timing import generate_log
from hil.logs import FORMATS
from hil.mcap_log import McapCanWriter, iter_frames

US = 1_000
# python-can converts through float seconds: half a microsecond of rounding per stamp
# on top of the format's own resolution, and a difference of two stamps doubles it.
FLOAT_SLACK_NS = 1_000

COUNTS = ("count", "gaps", "deadline_misses", "lost_frames", "counter_gaps",
          "counter_repeats", "crc_errors", "dlc_errors")


@pytest.fixture(scope="module")
def run_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4WICS log with jitter, lost frames, CRC errors, a short frame and a repeat."""
    tmp = tmp_path_factory.mktemp("formats")
    clean = tmp / "clean.mcap"
    generate_log(clean, 12_000, seed=3)
    rng = np.random.default_rng(5)
    path = tmp / "run.mcap"
    sensor_fr = codec.frame_id_of("WheelSensor_FR")
    cmd_fl = codec.frame_id_of("LocalCmd_FL")
    with McapCanWriter(path, metadata={"source": "test"}) as w:
        for i, fr in enumerate(iter_frames(clean)):
            data = fr.data
            if fr.arbitration_id == sensor_fr and 200 < i < 1200:
                continue  # a run of lost frames (the counter wraps)
            if fr.arbitration_id == cmd_fl and rng.random() < 0.03:
                data = bytes([data[0] ^ 0x5A]) + data[1:]  # CRC error
            w.write_frame(fr.arbitration_id, data, log_time_ns=fr.log_time_ns,
                          channel=fr.channel)
            if i == 5000:  # a repeated frame 0.3 ms later
                w.write_frame(fr.arbitration_id, data, log_time_ns=fr.log_time_ns + 300 * US,
                              channel=fr.channel)
    return path


def _convert(src: Path, suffix: str) -> Path:
    dst = src.with_suffix(suffix)
    proc = subprocess.run([sys.executable, "-m", "can.logconvert", str(src), str(dst)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return dst


def _close(a: Any, b: Any, tol_ms: float, where: str) -> None:
    if a is None or b is None:
        assert a is None and b is None, where
    else:
        assert abs(a - b) <= tol_ms, (where, a, b)


@pytest.mark.parametrize("suffix", [".log", ".blf", ".asc"])
def test_conversions_give_the_same_statistics(run_mcap: Path, suffix: str) -> None:
    ref = analyze_log(run_mcap).report
    conv = _convert(run_mcap, suffix)
    got = analyze_log(conv).report
    assert got["source"]["format"] == FORMATS[suffix].name
    tol_ns = FORMATS[suffix].resolution_ns + FLOAT_SLACK_NS
    tol_ms, tol_us = tol_ns / 1e6, tol_ns / 1e3

    assert got["frames_total"] == ref["frames_total"]
    assert set(got["messages"]) == set(ref["messages"])
    assert ref["messages"]["WheelSensor_FR"]["lost_frames"] > 16  # the fixture's damage
    assert ref["messages"]["LocalCmd_FL"]["crc_errors"] > 0
    assert ref["messages"]["WheelSensor_FR"]["gaps"] >= 1
    for name, m in ref["messages"].items():
        g = got["messages"][name]
        for key in COUNTS:
            assert g[key] == m[key], (name, key)
        for key in ("p50", "p99", "max", "min", "mean"):
            _close(g["period_ms"][key], m["period_ms"][key], tol_ms, f"{name} period {key}")
        for key in ("p50", "p99", "max"):
            _close(g["jitter_ms"][key], m["jitter_ms"][key], tol_ms, f"{name} jitter {key}")
    assert ref["chains"] and set(got["chains"]) == set(ref["chains"])
    for chain, inst in ref["chains"].items():
        for w, r in inst.items():
            g = got["chains"][chain][w]
            assert (g["count"], g["unmatched"]) == (r["count"], r["unmatched"]), (chain, w)
            for key in ("p50_us", "p99_us", "max_us", "min_us"):
                _close(g[key], r[key], tol_us, f"{chain} {w} {key}")
    (ref_load,) = ref["bus_load"]["channels"].values()
    (got_load,) = got["bus_load"]["channels"].values()
    assert got_load["mean_percent"] == pytest.approx(ref_load["mean_percent"], rel=1e-6)


def test_only_the_log_commands_load_asammdf(tmp_path: Path) -> None:
    """python-can imports asammdf (and pandas) on ``import can`` when it is installed:
    a node process must not pay for it; ``analyze`` of an MF4 file must have it."""
    probe = ("import sys; sys.argv = ['fourwics', *sys.argv[1:]]; from hil.cli import main; "
             "code = main(); print('asammdf', sys.modules.get('asammdf') is not None, "
             "file=sys.stderr); sys.exit(code)")
    dbc = subprocess.run([sys.executable, "-c", probe, "dbc"], capture_output=True,
                         text=True, timeout=120, check=False)
    assert dbc.returncode == 0 and "asammdf False" in dbc.stderr, dbc.stderr
    import can

    mf4 = tmp_path / "x.mf4"
    with can.Logger(str(mf4)) as logger:
        for k in range(20):
            logger.on_message_received(can.Message(timestamp=1.0 + k * 0.01, data=b"\x01",
                                                   arbitration_id=0x100,
                                                   is_extended_id=False))
    ana = subprocess.run([sys.executable, "-c", probe, "analyze", str(mf4)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert ana.returncode == 0 and "asammdf True" in ana.stderr, ana.stderr
    assert "20 frames" in ana.stdout
