"""Logger node: every frame on the bus into ``OUT/run.mcap`` (receive only, no transmit).

``log_time`` is the receive time in ns: the kernel receive timestamp where the
interface gives one (udp_multicast: SO_TIMESTAMPNS; socketcan), else the wall clock
at receipt. ``publish_time`` is the sender's timestamp where the bus carries it:
python-can's udp_multicast packs the sender's ``Message.timestamp`` (our nodes stamp
``time.time()`` at send) into every datagram but its ``recv`` replaces it with the
receive time, so on udp_multicast the logger listens with
:class:`~hil.can.udp_stamped.UdpStampedBus` (python-can interface ``fourwics_udp``, same
wire format), which keeps both. Other interfaces carry no send time:
``publish_time = log_time``. Both are wall-clock (epoch) ns on one host.

Readiness: ``OUT/logger.ready`` once the bus is open. SIGTERM/SIGINT close the MCAP
file cleanly (summary and footer).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import can

from firmware_py.comm.codec import NodeState
from firmware_py.ecu.table import node
from hil.can.bus import open_bus, resolve_bus_spec, set_receive_buffer
from hil.can.topology import MultiBus, open_process_bus
from hil.can.udp_stamped import STAMPED_INTERFACE, UdpStampedBus
from hil.mcap_log import CodecFrameDecoder, McapCanWriter, seconds_to_ns
from hil.runtime.config import RunConfig
from hil.runtime.node import NodeBase, NodeIO
from plant_sim.params import fingerprint, load_params

log = logging.getLogger("fourwics.logger")

MCAP_FILE = "run.mcap"


LOGGER_RCVBUF_BYTES = 8 << 20  # requested socket receive buffer (bytes)
DRAIN_LIMIT_S = 10.0  # longest time spent logging the queue after a stop request
# a chunk is handed to the OS at least every 50 ms of log time (and after 50 ms without
# frames), so a killed logger loses at most ~50 ms of frames plus what its socket
# still held (the campaign measures it against 100 ms)
FLUSH_INTERVAL_S = 0.05
IDLE_POLL_S = 0.025  # a quiet receive returns this often to flush an old chunk


class FrameSource:
    """Receive ``(message, log_time_ns, publish_time_ns | None)`` from any python-can bus."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._udp: UdpStampedBus | MultiBus | None = None
        if isinstance(bus, UdpStampedBus) or (isinstance(bus, MultiBus) and bus.stamped):
            self._udp = bus
        # kernel receive stamps
        self._kernel_stamp = (bus.kernel_stamps if isinstance(bus, MultiBus)
                              else type(bus).__name__ == "SocketcanBus")
        self.bad_datagrams = 0

    @property
    def carries_send_time(self) -> bool:
        return self._udp is not None

    def recv(self, timeout_s: float) -> tuple[can.Message, int, int | None] | None:
        if self._udp is not None:
            try:
                got = self._udp.recv_stamped(timeout_s)
            except Exception:  # a foreign datagram on the group must not stop the log
                self.bad_datagrams += 1
                return None
            if got is None:
                return None
            msg, rx_s, sent_s = got
            return msg, seconds_to_ns(rx_s), None if sent_s is None else seconds_to_ns(sent_s)
        frame = self.bus.recv(timeout_s)
        if frame is None:
            return None
        log_ns = seconds_to_ns(frame.timestamp) if self._kernel_stamp else time.time_ns()
        return frame, log_ns, None


def run_metadata(cfg: RunConfig) -> dict[str, str]:
    """The ``fourwics.run`` metadata: run config, parameter set, calibration versions."""
    from hil.nodes.common import calibration_for

    meta = {"run_config": cfg.to_json(), "clock": cfg.clock, "bus": cfg.bus,
            "scenario": cfg.scenario, "controller": cfg.controller, "seed": str(cfg.seed)}
    try:
        params = load_params(cfg.params_path)
        meta["params_name"] = params.name
        meta["params_fingerprint"] = fingerprint(params)
        for kind in ("4wics", "centralized", "centralized-preview"):
            try:
                meta[f"calibration_{kind}_version"] = calibration_for(
                    cfg, kind, params).calibration_version
            except ValueError as exc:
                meta[f"calibration_{kind}_version"] = f"unavailable: {exc}"
    except ValueError as exc:
        meta["params_name"] = f"unavailable: {exc}"
    return meta


def _logger_opener(spec: str) -> can.BusABC:
    """One bus for the logger: on udp_multicast the stamped bus (keeps send times)."""
    resolved = resolve_bus_spec(spec)
    if resolved.interface == "udp_multicast":  # the same bus, keeping send times
        return open_bus(f"{STAMPED_INTERFACE}:{resolved.channel}", **resolved.kwargs)
    return open_bus(spec)


class LoggerNode(NodeBase):
    name = "logger"
    priority_offset = node("logger").priority_offset  # the node table's

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        super().__init__(cfg, out_dir)
        self.path = Path(cfg.mcap_path) if cfg.mcap_path else self.out_dir / MCAP_FILE
        self.writer: McapCanWriter | None = None
        self.source: FrameSource | None = None

    def open(self, spec: str | None = None) -> None:
        resolved = resolve_bus_spec(spec or self.cfg.bus)
        bus = open_process_bus(spec or self.cfg.bus, self.name, self.cfg.topology,
                               opener=_logger_opener)
        # the logger must not drop bursts: a saturated bus is ~9,000 frames/s
        if isinstance(bus, MultiBus):  # split topology: per bus
            self.extra_stats["receive_buffer_bytes"] = {
                n: set_receive_buffer(b, LOGGER_RCVBUF_BYTES) for n, b in bus.buses.items()}
        else:
            self.extra_stats["receive_buffer_bytes"] = set_receive_buffer(
                bus, LOGGER_RCVBUF_BYTES)
        self.io = NodeIO(self.name, bus, ())
        self.source = FrameSource(bus)
        meta = run_metadata(self.cfg)
        meta["bus_resolved"] = str(resolved)
        meta["publish_time"] = ("sender timestamp" if self.source.carries_send_time
                                else "equals log_time")
        self.writer = McapCanWriter(self.path, metadata=meta, decoder=CodecFrameDecoder(),
                                    flush_interval_s=FLUSH_INTERVAL_S)

    def loop(self) -> int:
        assert self.writer is not None and self.source is not None
        self.state = NodeState.RUNNING
        src, writer = self.source, self.writer
        try:
            while not self.stop.requested:
                got = src.recv(IDLE_POLL_S)
                if got is not None:
                    self._write(got)
                else:
                    writer.flush_if_older(time.time_ns())
            # lose no data: what is queued in the socket when the stop comes is logged too
            deadline = time.monotonic() + DRAIN_LIMIT_S
            while time.monotonic() < deadline and (got := src.recv(0.0)) is not None:
                self._write(got)
        finally:
            writer.close()
        return 0

    def _write(self, got: tuple[can.Message, int, int | None]) -> None:
        assert self.writer is not None
        msg, log_ns, pub_ns = got
        self.io.rx.frames += 1
        self.writer.write_message(msg, log_time_ns=log_ns, publish_time_ns=pub_ns)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        if self.writer is not None:
            out["writer"] = json.loads(json.dumps(self.writer.stats.__dict__))
        if self.source is not None:
            out["bad_datagrams"] = self.source.bad_datagrams
            out["publish_time_from_sender"] = self.source.carries_send_time
        return out
