"""HIL benchmarks: logger throughput under a saturated bus, and analysis of a one-hour log.

``fourwics bench-hil [--json OUT] [--rate 9000] [--seconds 10] [--analyze-frames 3000000]``

(a) Logger throughput: the logger (the real ``logger`` node process, or with
``--logger inprocess`` an in-process :class:`~hil.mcap_log.McapCanWriter` fed by a bus
receive thread, optionally with a larger socket receive buffer) on a run-unique
udp_multicast port, and the load generator (:mod:`hil.harness.loadgen`) in another process at
``rate`` frames/s for ``seconds``; then frames sent vs frames in the MCAP (loss %).
udp_multicast is lossy by design: the numbers say how lossy here.

(b) ``fourwics analyze`` (as a subprocess, as a user runs it) on a synthetic log of
``analyze_frames`` frames (3 M is about one hour of the 4WICS traffic), written by
:func:`hil.bench.timing.generate_log`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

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
from hil.mcap_log import CodecFrameDecoder, McapCanWriter, read_frame_arrays, seconds_to_ns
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


def analyze_big_log(n_frames: int = 3_000_000, directory: Path | None = None) -> dict[str, Any]:
    """Benchmark (b): ``fourwics analyze`` on a synthetic log of ``n_frames`` frames."""
    from hil.bench.timing import generate_log

    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        path = Path(tmp) / "hour.mcap"
        gen = generate_log(path, n_frames)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "hil.cli", "analyze", str(path), "--json",
                               str(Path(tmp) / "report.json")], capture_output=True, text=True,
                              check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"fourwics analyze failed: {proc.stderr}")
        report = json.loads((Path(tmp) / "report.json").read_text())
        return {
            "frames": n_frames,
            "log_duration_s": report["duration_s"],
            "file_mb": gen["file_mb"],
            "generate_s": gen["write_s"],
            "analyze_wall_s": wall,
            "analyze_frames_per_s": n_frames / wall,
            "under_60_s": wall < 60.0,
            "frames_analysed": report["frames_total"],
        }
