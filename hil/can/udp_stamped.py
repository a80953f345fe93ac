"""``fourwics_udp``: python-can's udp_multicast wire format, with the send time kept.

python-can's ``udp_multicast`` packs the sender's ``Message.timestamp`` into every
datagram, but its ``recv`` replaces it with the receive time. The logger wants both
(``publish_time`` and ``log_time``), so this is our own :class:`can.BusABC` on the same
group and port (it interoperates with ``udp_multicast`` nodes): :meth:`recv` behaves
like python-can's (timestamp = receive time), :meth:`UdpStampedBus.recv_stamped` also
returns the sender's time. Receive times are the kernel's (``SO_TIMESTAMPNS``) where
available. Registered as python-can interface ``fourwics_udp`` (``can.interface``
entry point), so ``can.Bus(interface="fourwics_udp", channel=GROUP, port=PORT)`` works.
Uses only python-can's public API (``BusABC``, ``can.Message`` and the interface's
documented pack/unpack helpers).
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import Any

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

STAMPED_INTERFACE = "fourwics_udp"  # python-can interface name (pyproject entry point)
DEFAULT_PORT = 43113  # python-can udp_multicast's default
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # linux/socket.h
_TIMESPEC = struct.Struct("@ll")  # struct timespec: seconds, nanoseconds
_MAX_DATAGRAM = 4096


class UdpStampedBus(can.BusABC):
    """A udp_multicast-compatible bus on ``channel`` (multicast group) and ``port``."""

    def __init__(self, channel: str, port: int = DEFAULT_PORT, hop_limit: int = 1,
                 receive_own_messages: bool = False, **kwargs: Any) -> None:
        family = socket.getaddrinfo(channel, port, type=socket.SOCK_DGRAM)[0][0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            hops = struct.pack("@I", hop_limit)
            if family == socket.AF_INET:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hops)
            else:
                sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hops)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._kernel_stamps = True
            except OSError:
                self._kernel_stamps = False
            sock.bind(("", port))
            group = socket.inet_pton(family, channel)
            if family == socket.AF_INET:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                group + struct.pack("@I", socket.INADDR_ANY))
            else:
                sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP,
                                group + struct.pack("@I", 0))
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"cannot join {channel}@{port}: {exc}") from exc
        self._sock = sock
        self._dest = (channel, port)
        self._anc = socket.CMSG_SPACE(_TIMESPEC.size) if self._kernel_stamps else 0
        self.channel_info = f"fourwics_udp {channel}@{port}"
        super().__init__(channel, **kwargs)

    def recv_stamped(self, timeout: float | None
                     ) -> tuple[can.Message, float, float | None] | None:
        """One frame, its receive time and the sender's time (epoch s; None if unset),
        or None after ``timeout`` s. Raises ValueError for a datagram that is no frame."""
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if not ready:
            return None
        data, anc, _, _ = self._sock.recvmsg(_MAX_DATAGRAM, self._anc)
        rx_s = time.time()
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                sec, nsec = _TIMESPEC.unpack(payload[:_TIMESPEC.size])
                rx_s = sec + nsec / 1e9
        msg = unpack_message(data, check=True)
        sent = msg.timestamp if msg.timestamp > 0 else None
        msg.timestamp = rx_s
        return msg, rx_s, sent

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        got = self.recv_stamped(timeout)
        return (None, False) if got is None else (got[0], False)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.sendto(pack_message(msg), self._dest)
        except OSError as exc:
            raise can.CanOperationError(f"send failed: {exc}") from exc

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
