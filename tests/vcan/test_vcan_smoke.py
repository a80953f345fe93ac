"""Smoke tests on a real SocketCAN vcan0: python-can socketcan, kernel filters, candump, BCM.

Run them with ``bash hil/vm/run-vcan-tests.sh`` (boots a VM when the host has no vcan).
Selected with ``-m vcan`` but without vcan0 they fail, unless FOURWICS_ALLOW_NO_VCAN=1.
"""

from __future__ import annotations

import queue
import shutil
import socket
import statistics
import struct
import subprocess
import threading
import time
from collections.abc import Iterator

import can
import pytest

from hil.vm import probe
from hil.vm.pytest_support import require_vcan

pytestmark = pytest.mark.vcan

# Emulated (TCG) guests are slow and bursty: generous waits there, still bounded.
RECV_TIMEOUT_S = 10.0 if probe.in_vm() else 2.0
QUIET_S = 0.3  # how long "nothing more arrives" is observed

# linux/can.h and linux/can/raw.h
SOL_CAN_RAW = 101
CAN_RAW_FILTER = 1
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: id, dlc, pad, data


@pytest.fixture
def channel() -> str:
    return require_vcan("vcan0")


def open_bus(channel: str, **kwargs: object) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, **kwargs)


@pytest.fixture
def tx(channel: str) -> Iterator[can.BusABC]:
    bus = open_bus(channel)
    yield bus
    bus.shutdown()


@pytest.fixture
def rx(channel: str) -> Iterator[can.BusABC]:
    bus = open_bus(channel)
    yield bus
    bus.shutdown()


def drain(bus: can.BusABC) -> None:
    while bus.recv(timeout=0.0) is not None:
        pass


def sample_frames() -> list[can.Message]:
    """Standard and extended ids, every DLC 0..8, distinct payloads."""
    frames = [
        can.Message(arbitration_id=0x100 + n, is_extended_id=False, data=bytes(range(n, 2 * n)))
        for n in range(9)
    ]
    frames.append(can.Message(arbitration_id=0x1ABCDE01, is_extended_id=True, data=b"\xff\x00"))
    frames.append(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\xa5" * 8))
    return frames


def test_two_socketcan_buses_exchange_frames(tx: can.BusABC, rx: can.BusABC) -> None:
    drain(rx)
    sent = sample_frames()
    for msg in sent:
        tx.send(msg)
    received = [rx.recv(timeout=RECV_TIMEOUT_S) for _ in sent]
    assert all(m is not None for m in received), "a frame sent on vcan0 was not received"
    got = [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in received if m]
    want = [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent]
    assert got == want
    assert all(m.channel == "vcan0" for m in received if m)
    assert rx.recv(timeout=QUIET_S) is None, "more frames arrived than were sent"
    # receive_own_messages defaults to False: the sender must not see its own frames.
    assert tx.recv(timeout=QUIET_S) is None


def _read_raw_ids(sock: socket.socket, timeout_s: float) -> list[int]:
    """Frame ids straight from the socket (bypasses any python-can software filter)."""
    ids = []
    sock.settimeout(timeout_s)
    while True:
        try:
            frame = sock.recv(CAN_FRAME.size)
        except TimeoutError:
            return ids
        can_id, _dlc, _data = CAN_FRAME.unpack(frame)
        ids.append(can_id)
        sock.settimeout(QUIET_S)


def test_kernel_receive_filter_drops_other_ids(channel: str, tx: can.BusABC) -> None:
    filtered = open_bus(
        channel, can_filters=[{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]
    )
    control = open_bus(channel)
    try:
        sock: socket.socket = filtered.socket  # type: ignore[attr-defined]
        # The filter really sits in the kernel: read it back from the raw socket option.
        raw_filter = sock.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 64)
        assert struct.unpack("=2I", raw_filter) == (0x123, 0x7FF | CAN_EFF_FLAG)
        drain(filtered)
        drain(control)
        tx.send(can.Message(arbitration_id=0x124, is_extended_id=False, data=b"\x01"))
        tx.send(can.Message(arbitration_id=0x123, is_extended_id=True, data=b"\x02"))
        tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x03"))
        tx.send(can.Message(arbitration_id=0x523, is_extended_id=False, data=b"\x04"))
        # Reading the socket directly shows what the kernel delivered: only 0x123 (11-bit).
        assert _read_raw_ids(sock, RECV_TIMEOUT_S) == [0x123]
        control_ids = [(m.arbitration_id, m.is_extended_id) for m in _recv_all(control, 4)]
        assert control_ids == [(0x124, False), (0x123, True), (0x123, False), (0x523, False)]
    finally:
        filtered.shutdown()
        control.shutdown()


def _recv_all(bus: can.BusABC, count: int) -> list[can.Message]:
    msgs = []
    for _ in range(count):
        msg = bus.recv(timeout=RECV_TIMEOUT_S)
        assert msg is not None, f"only {len(msgs)} of {count} frames received"
        msgs.append(msg)
    return msgs


def candump_text(msg: can.Message) -> str:
    """The id#data field candump -L prints, built from the frame (not from candump)."""
    can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"{can_id}#{bytes(msg.data).hex().upper()}"


class _LineReader(threading.Thread):
    def __init__(self, proc: subprocess.Popen[str]) -> None:
        super().__init__(daemon=True)
        self.proc = proc
        self.lines: queue.Queue[str] = queue.Queue()

    def run(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def next_line(self, timeout_s: float) -> str | None:
        try:
            return self.lines.get(timeout=timeout_s)
        except queue.Empty:
            return None


START_ID = 0x7F0  # marker frames that bracket the recording; not part of the comparison
END_ID = 0x7F1


def test_candump_records_frames_sent_by_python_can(channel: str, tx: can.BusABC) -> None:
    candump = shutil.which("candump")
    assert candump is not None, "candump not found: install can-utils"
    proc = subprocess.Popen(
        [candump, "-L", channel], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    reader = _LineReader(proc)
    reader.start()
    try:
        # candump binds its socket some time after exec: send START markers until one shows.
        deadline = time.monotonic() + 3 * RECV_TIMEOUT_S
        while True:
            tx.send(can.Message(arbitration_id=START_ID, is_extended_id=False, data=b""))
            line = reader.next_line(timeout_s=0.2)
            if line is not None:
                assert line.split()[-1] == f"{START_ID:03X}#", line
                break
            assert time.monotonic() < deadline, "candump printed nothing"
            assert proc.poll() is None, (
                f"candump exited: {proc.stderr.read() if proc.stderr else ''}"
            )
        sent = sample_frames()
        for msg in sent:
            tx.send(msg)
        tx.send(can.Message(arbitration_id=END_ID, is_extended_id=False, data=b""))
        recorded = []
        while True:
            line = reader.next_line(timeout_s=RECV_TIMEOUT_S)
            assert line is not None, f"candump stopped after {len(recorded)} frames"
            if line.endswith(f" {START_ID:03X}#"):  # a late duplicate START marker
                continue
            if line.endswith(f" {END_ID:03X}#"):
                break
            recorded.append(line)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert len(recorded) == len(sent)
    for line, msg in zip(recorded, sent, strict=True):
        stamp, iface, frame = line.split()
        assert stamp.startswith("(") and stamp.endswith(")")
        float(stamp[1:-1])  # "(seconds.micros)" parses as a number
        assert iface == channel
        assert frame == candump_text(msg)


def _collect(bus: can.BusABC, window_s: float) -> list[can.Message]:
    msgs = []
    end = time.monotonic() + window_s
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None:
            msgs.append(msg)
    return msgs


def test_bcm_send_periodic_produces_frames_at_period(channel: str, tx: can.BusABC) -> None:
    period_s = 0.02
    window_s = 1.0
    periodic_id = 0x321
    rx = open_bus(channel, can_filters=[{"can_id": periodic_id, "can_mask": 0x7FF}])
    try:
        drain(rx)
        msg = can.Message(arbitration_id=periodic_id, is_extended_id=False, data=b"\x11\x22")
        task = tx.send_periodic(msg, period_s)
        try:
            # The socketcan backend hands the cycle to the kernel's broadcast manager.
            assert isinstance(task, can.interfaces.socketcan.CyclicSendTask)
            frames = _collect(rx, window_s)
            task.modify_data(
                can.Message(arbitration_id=periodic_id, is_extended_id=False, data=b"\x33")
            )
            after_modify = _collect(rx, 0.3)
        finally:
            task.stop()
        time.sleep(2 * period_s)
        drain(rx)
        assert rx.recv(timeout=5 * period_s) is None, "frames kept coming after task.stop()"
    finally:
        rx.shutdown()

    expected = window_s / period_s
    # Under TCG emulation on a loaded host the kernel's timer may fire late and skip
    # cycles (seen: every second one), so inside the VM the rate is checked loosely.
    lo, hi = (0.25, 1.5) if probe.in_vm() else (0.5, 1.5)
    assert lo * expected <= len(frames) <= hi * expected, len(frames)
    assert all(bytes(m.data) == b"\x11\x22" for m in frames)
    gaps = [b.timestamp - a.timestamp for a, b in zip(frames, frames[1:], strict=False)]
    if probe.in_vm():
        mean_gap = (frames[-1].timestamp - frames[0].timestamp) / (len(frames) - 1)
        assert 0.5 * period_s <= mean_gap <= 3.0 * period_s, mean_gap
    else:
        assert abs(statistics.median(gaps) - period_s) <= 0.25 * period_s, statistics.median(gaps)
    assert after_modify, "no frames after modify_data"
    assert bytes(after_modify[-1].data) == b"\x33"
