"""HIL benchmarks: logger throughput under a saturated bus, and analysis of a one-hour log.

``fourwics bench-hil [--json OUT] [--rate 9000] [--seconds 10] [--analyze-frames 3000000]``

(a) Logger throughput: the logger (the real ``logger`` node process, or with
``--logger inprocess`` an in-process :class:`~hil.mcap_log.McapCanWriter` fed by a bus
receive thread, optionally with a larger socket receive buffer) on a run-unique
udp_multicast port, and the load generator (:mod:`hil.harness.loadgen`) in another process at
``rate`` frames/s for ``seconds``; then frames sent vs frames in the MCAP (loss %).
udp_multicast is lossy by design: the numbers say how lossy here.

(b) ``fourwics analyze`` (as a subprocess, as a user runs it) of a large synthetic log
(``analyze_frames`` frames, default 2 M: the issue's one hour of a 500 kbit/s bus at
30 % load; our 4WICS traffic at 29 % gives them in about 31 min), written by
:func:`hil.bench.timing.generate_log` as MCAP and converted to candump ``.log``,
``.blf``, ``.asc``, ``.trc``, ``.csv`` (python-can's writers) and ``.mf4``: wall and CPU
time, peak memory (the child's maximum RSS) and the load average beside them.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm import codec
from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, open_bus, set_receive_buffer, udp_spec
from hil.harness.orchestrator import (
    LOGGER_READY_NAME,
    OrchestratorOptions,
    pick_udp_port,
    prepare_run,
    start_child,
    stop_children,
)
from hil.logs import FORMATS
from hil.mcap_log import (
    CodecFrameDecoder,
    McapCanWriter,
    iter_frames,
    read_frame_arrays,
    seconds_to_ns,
)
from hil.runtime.config import RunConfig


def _loadgen(bus: str, rate: float, seconds: float, stats_path: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "loadgen", "--bus", bus, "--rate", str(rate),
         "--duration", str(seconds), "--json", str(stats_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )


class _InProcessLogger:
    """McapCanWriter fed by a receive thread (what a logger node does, in this process)."""

    def __init__(self, bus_spec: str, path: Path, rcvbuf: int | None) -> None:
        self.bus = open_bus(bus_spec)
        self.granted = set_receive_buffer(self.bus, rcvbuf) if rcvbuf else None
        self.writer = McapCanWriter(path, decoder=CodecFrameDecoder())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        self.cpu0 = time.thread_time()

    def _loop(self) -> None:
        recv, write = self.bus.recv, self.writer.write_message
        t0 = time.thread_time()
        while not self._stop.is_set():
            msg = recv(0.1)
            if msg is not None:
                write(msg, log_time_ns=seconds_to_ns(time.time()))
        self.thread_cpu_s = time.thread_time() - t0

    def close(self) -> float:
        self._stop.set()
        self._thread.join()
        self.writer.close()
        self.bus.shutdown()
        return self.thread_cpu_s


def logger_throughput(rate_fps: float = 9000.0, seconds: float = 10.0, *,
                      logger: str = "node", rcvbuf: int | None = None,
                      directory: Path | None = None) -> dict[str, Any]:
    """Benchmark (a); returns frames sent/logged, loss %, logged frames/s, logger CPU."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(directory or tmp)
        bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
        stats_path = out / "loadgen.json"
        result: dict[str, Any] = {"logger": logger, "bus": bus, "rate_fps": rate_fps,
                                  "seconds": seconds, "rcvbuf_requested": rcvbuf}
        if logger == "node":
            cfg = prepare_run(RunConfig(out_dir=str(out), bus=bus, duration_s=seconds))
            child = start_child("logger", cfg, OrchestratorOptions())
            deadline = time.monotonic() + 30
            while not (Path(cfg.out_dir) / LOGGER_READY_NAME).exists():
                if time.monotonic() > deadline or child.popen.poll() is not None:
                    stop_children([child], 2.0)
                    raise RuntimeError("logger node did not become ready")
                time.sleep(0.05)
            gen = _loadgen(bus, rate_fps, seconds, stats_path)
            _, err = gen.communicate(timeout=seconds + 60)
            time.sleep(0.5)  # in-flight frames
            stop_children([child], 10.0)
            result["logger_exit_code"] = child.returncode
            result["logger_cpu_s"] = (child.cpu_user_s or 0.0) + (child.cpu_system_s or 0.0)
            mcap = Path(cfg.mcap_path)
        else:
            mcap = out / "bench.mcap"
            lg = _InProcessLogger(bus, mcap, rcvbuf)
            result["rcvbuf_granted"] = lg.granted
            time.sleep(0.2)
            gen = _loadgen(bus, rate_fps, seconds, stats_path)
            _, err = gen.communicate(timeout=seconds + 60)
            time.sleep(0.5)
            result["logger_cpu_s"] = lg.close()
        if gen.returncode != 0:
            raise RuntimeError(f"load generator failed: {err.decode(errors='replace')}")
        sent = json.loads(stats_path.read_text())
        fa = read_frame_arrays(mcap)
        ids = Counter(fa.arbitration_id.tolist())
        by_name = {name: ids.get(codec.frame_id_of(name), 0) for name in sent["by_message"]}
        logged = sum(by_name.values())
        result.update(
            frames_sent=sent["sent"],
            send_rate_fps=sent["rate_fps"],
            send_late_bursts=sent["late_bursts"],
            frames_logged=logged,
            lost=sent["sent"] - logged,
            loss_percent=100.0 * (sent["sent"] - logged) / max(sent["sent"], 1),
            logged_fps=logged / max(sent["elapsed_s"], 1e-9),
            logger_cpu_percent=100.0 * result["logger_cpu_s"] / max(sent["elapsed_s"], 1e-9),
            log_closed_cleanly=fa.status.finished,
            mcap_mb=mcap.stat().st_size / 1e6,
        )
        return result


LARGE_LOG_FORMATS = tuple(suffix[1:] for suffix in FORMATS)  # every format CanLog reads


def _write_mf4(path: Path, fa: Any) -> None:
    """The frames as an MF4 bus-logging file, in the layout python-can's MF4Writer
    writes, but in one block (its writer takes ~0.3 ms a frame)."""
    from asammdf import MDF, Signal
    from asammdf.blocks.v4_blocks import SourceInformation
    from asammdf.blocks.v4_constants import BUS_TYPE_CAN, SOURCE_BUS
    from can.io.mf4 import STD_DTYPE
    from can.util import len2dlc

    n = len(fa)
    rec = np.zeros(n, dtype=STD_DTYPE)
    rec["CAN_DataFrame.BusChannel"] = fa.channel_index + 1
    rec["CAN_DataFrame.ID"] = fa.arbitration_id
    rec["CAN_DataFrame.IDE"] = fa.is_extended
    rec["CAN_DataFrame.DataLength"] = fa.length
    rec["CAN_DataFrame.DLC"] = [len2dlc(int(x)) for x in fa.length]
    rec["CAN_DataFrame.DataBytes"][:, : fa.data.shape[1]] = fa.data
    rec["CAN_DataFrame.EDL"] = fa.is_fd
    rec["CAN_DataFrame.BRS"] = fa.bitrate_switch
    t0_ns = int(fa.log_time_ns[0]) // 1000 * 1000
    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(t0_ns / 1e9, tz=UTC)
    source = SourceInformation(source_type=SOURCE_BUS, bus_type=BUS_TYPE_CAN)
    mdf.append(Signal(name="CAN_DataFrame", samples=rec,
                      timestamps=(fa.log_time_ns - t0_ns) / 1e9, source=source))
    mdf.save(str(path), overwrite=True, compression=0)
    mdf.close()


def write_formats(mcap: Path, formats: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Write the frames of ``mcap`` in each format beside it (python-can's writers; MF4
    through :func:`_write_mf4`); returns path, size and write time per format."""
    import can

    from hil.logs.trc import FdTrcWriter

    out: dict[str, dict[str, Any]] = {}
    for fmt in formats:
        path = mcap.with_suffix(f".{fmt}")
        t0 = time.perf_counter()
        if fmt == "mcap":
            pass
        elif fmt == "mf4":
            _write_mf4(path, read_frame_arrays(mcap))
            gc.collect()  # the arrays are gone before the analyses start
        else:
            # python-can's TRC writer drops CAN FD frames: ours keeps them
            with (FdTrcWriter(path) if fmt == "trc" else can.Logger(str(path))) as logger:
                for fr in iter_frames(mcap):
                    logger.on_message_received(can.Message(
                        timestamp=fr.log_time_ns / 1e9, arbitration_id=fr.arbitration_id,
                        is_extended_id=fr.is_extended, data=fr.data, channel=fr.channel,
                        is_fd=fr.is_fd, bitrate_switch=fr.bitrate_switch, check=False))
        out[fmt] = {"path": path, "file_mb": path.stat().st_size / 1e6,
                    "write_s": time.perf_counter() - t0}
    return out


# The child reports its own peak RSS: ru_maxrss of a child started from this (large)
# process keeps this process's high-water mark across exec; VmHWM is the child's own.
_CHILD = ("import sys; from hil.cli import main; code = main(sys.argv[1:]); "
          "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')]; "
          "print('VmHWM_kB', hwm[0].split()[1] if hwm else 0, file=sys.stderr); "
          "sys.exit(code)")


def _analyze_child(path: Path, report: Path) -> tuple[float, int, float]:
    """``fourwics analyze`` as a child process: (wall s, peak RSS bytes, CPU s)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, "analyze", str(path), "--json",
                             str(report)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr is not None
    err = proc.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"fourwics analyze {path.name} failed: {err.strip()}")
    hwm = [line.split()[1] for line in err.splitlines() if line.startswith("VmHWM_kB")]
    return wall, int(hwm[-1]) * 1024 if hwm else 0, usage.ru_utime + usage.ru_stime


def analyze_big_log(n_frames: int = 2_000_000, directory: Path | None = None,
                    formats: tuple[str, ...] = LARGE_LOG_FORMATS) -> dict[str, Any]:
    """Benchmark (b): ``fourwics analyze`` of a synthetic log of ``n_frames`` frames in
    each of ``formats`` (wall time, CPU time, peak memory; load average beside it)."""
    from hil.bench.timing import generate_log

    unknown = sorted(set(formats) - set(LARGE_LOG_FORMATS))
    if unknown:
        raise ValueError(f"unknown log formats {unknown}; choose from "
                         f"{', '.join(LARGE_LOG_FORMATS)}")
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        mcap = Path(tmp) / "hour.mcap"
        gen = generate_log(mcap, n_frames)
        files = write_formats(mcap, formats)
        result: dict[str, Any] = {"frames": n_frames, "generate_s": gen["write_s"],
                                  "formats": {}}
        for fmt in formats:
            load_before = os.getloadavg()
            report_path = Path(tmp) / f"report_{fmt}.json"
            wall, rss, cpu = _analyze_child(files[fmt]["path"], report_path)
            report = json.loads(report_path.read_text())
            load = report["bus_load"]
            result["log_duration_s"] = report["duration_s"]
            result["bus_load_percent"] = load.get("mean_percent")
            result["formats"][fmt] = {
                "file_mb": files[fmt]["file_mb"],
                "write_s": files[fmt]["write_s"],
                "reader": report["source"]["reader"],
                "analyze_wall_s": wall,
                "analyze_cpu_s": cpu,
                "peak_rss_mib": rss / 2**20,
                "frames_per_s": n_frames / wall,
                "frames_analysed": report["frames_total"],
                "under_60_s": wall < 60.0,
                "under_1_gib": rss < 2**30,
                "load_average_1m": [load_before[0], os.getloadavg()[0]],
            }
            report_path.unlink()
            if fmt != "mcap":
                files[fmt]["path"].unlink()
        return result
