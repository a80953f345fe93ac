"""The logger's udp bus (python-can interface ``fourwics_udp``) talks to udp_multicast
nodes and keeps the sender's timestamp next to the receive time."""

from __future__ import annotations

import os
import time

import can

from hil.can.bus import open_bus
from hil.can.udp_stamped import UdpStampedBus

GROUP = "239.74.163.2"


def test_stamped_bus_keeps_send_time_and_interoperates() -> None:
    port = 30000 + (os.getpid() * 11) % 20000
    rx = open_bus(f"fourwics_udp:{GROUP}", port=port)
    tx = open_bus(f"udp_multicast:{GROUP}@{port}")
    try:
        assert isinstance(rx, UdpStampedBus)
        sent_at = time.time() - 0.25
        tx.send(can.Message(arbitration_id=0x90, data=bytes(range(8)), is_extended_id=False,
                            timestamp=sent_at))
        got = rx.recv_stamped(2.0)
        assert got is not None
        msg, rx_s, send_s = got
        assert msg.arbitration_id == 0x90 and bytes(msg.data) == bytes(range(8))
        assert send_s is not None and abs(send_s - sent_at) < 1e-3
        assert rx_s >= send_s + 0.2 and msg.timestamp == rx_s
        rx.send(can.Message(arbitration_id=0x91, data=b"\x01", is_extended_id=False))
        ids = []  # and the other way round (udp_multicast also hears its own frames)
        deadline = time.monotonic() + 2.0
        while 0x91 not in ids and time.monotonic() < deadline:
            back = tx.recv(0.2)
            if back is not None:
                ids.append(back.arbitration_id)
        assert 0x91 in ids
    finally:
        rx.shutdown()
        tx.shutdown()
