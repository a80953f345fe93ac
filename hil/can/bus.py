"""Open the python-can bus a run uses, from one spec string.

Specs:

* ``"auto"``: ``socketcan:vcan0`` when ``/sys/class/net/vcan0`` exists and is up,
  otherwise ``udp_multicast`` on python-can's default IPv6 group (works on these
  machines; IPv4 groups such as ``239.74.163.2`` work too).
* ``"INTERFACE:CHANNEL"``: any python-can interface, e.g. ``virtual:run1``,
  ``socketcan:vcan0``, ``udp_multicast:239.0.0.1``. For ``udp_multicast`` a port may
  follow the group after ``@`` (``udp_multicast:239.0.0.1@43113``, IPv6 groups keep
  their colons); parallel runs need their own group or port or they hear each other.
* ``"INTERFACE:CHANNEL@BITRATE"`` for a real interface: the bit rate in bit/s, e.g.
  ``pcan:PCAN_USBBUS1@500000``, ``kvaser:0@500000``, ``vector:0@500000``. SocketCAN
  takes its bit rate from the kernel (``ip link set can0 type can bitrate 500000``),
  so ``socketcan:can0@500000`` is refused with that hint.
* ``",KEY=VALUE"`` pairs after any of these: python-can configuration keys passed to
  the bus as they are (``vector:0@500000,app_name=CANalyzer``, ``pcan:PCAN_USBBUS1,
  fd=true,data_bitrate=2000000``); ``true``/``false`` and numbers are converted.
* ``"INTERFACE"`` alone: that interface with its default channel.
* ``"fourwics_faults:PLAN"``: a fault injector around the bus a fault plan names
  (:mod:`hil.faults.injector`; the orchestrator gives it to a node with faults).
* ``None`` or ``""``: python-can's own configuration (``CAN_INTERFACE`` /
  ``CAN_CHANNEL`` environment, ``~/.canrc``) via :func:`can.util.load_config`.

Everything returns a :class:`can.BusABC`; callers never depend on a backend.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus

DEFAULT_UDP_GROUP: str = UdpMulticastBus.DEFAULT_GROUP_IPv6
DEFAULT_UDP_IPV4_GROUP: str = UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_UDP_PORT: int = 43113  # python-can udp_multicast default port
AUTO_SOCKETCAN_CHANNEL = "vcan0"
_FALLBACK_HINT = "use --bus auto (falls back to udp_multicast when vcan0 is absent)"
_SYS_NET = Path("/sys/class/net")


class BusUnavailableError(ValueError):
    """The requested bus cannot be opened here; the message names the fallback."""


@dataclass(frozen=True)
class BusSpec:
    """A resolved bus choice: python-can interface, channel and extra arguments."""

    interface: str
    channel: str | None
    kwargs: dict[str, Any] = field(default_factory=dict)
    reason: str = ""  # why auto / config chose this bus

    def __str__(self) -> str:
        text = self.interface if self.channel is None else f"{self.interface}:{self.channel}"
        if "port" in self.kwargs:
            text += f"@{self.kwargs['port']}"
        elif "bitrate" in self.kwargs:
            text += f"@{self.kwargs['bitrate']}"
        extra = {k: v for k, v in self.kwargs.items() if k not in ("port", "bitrate")}
        text += "".join(f",{k}={v}" for k, v in extra.items())
        return text + (f" ({self.reason})" if self.reason else "")


def _option_value(text: str) -> Any:
    """A ``KEY=VALUE`` value: bool, int, float, else the string."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text.strip()


def _split_options(spec: str, rest: str) -> tuple[str, dict[str, Any]]:
    """``CHANNEL,KEY=VALUE,...`` -> (channel, options); BusUnavailableError if malformed."""
    head, *pairs = rest.split(",")
    options: dict[str, Any] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        if not eq or not key.strip() or not key.strip().isidentifier():
            raise BusUnavailableError(f"bad bus option {pair!r} in {spec!r}: expected KEY=VALUE "
                                      "(a python-can configuration key)")
        options[key.strip()] = _option_value(value)
    return head, options


def bus_bitrate(spec: str | None) -> int | None:
    """The bit rate named in a bus spec (``@BITRATE`` or ``bitrate=``), None if none."""
    try:
        value = resolve_bus_spec(spec).kwargs.get("bitrate") if spec != "auto" else None
    except BusUnavailableError:
        return None
    return int(value) if isinstance(value, int | float) and value > 0 else None


def netdev_up(name: str, sys_net: Path = _SYS_NET) -> bool:
    """True when network interface ``name`` exists and has IFF_UP set."""
    flags = sys_net / name / "flags"
    try:
        return bool(int(flags.read_text().strip(), 16) & 0x1)
    except (OSError, ValueError):
        return False


def udp_spec(port: int, group: str = DEFAULT_UDP_GROUP) -> str:
    """Spec string for a udp_multicast bus on ``group`` and ``port`` (one per parallel run)."""
    if not 1024 <= port <= 65535:
        raise ValueError(f"udp_multicast port must be 1024..65535, got {port}")
    return f"udp_multicast:{group}@{port}"


def resolve_bus_spec(spec: str | None = "auto", sys_net: Path = _SYS_NET) -> BusSpec:
    """Turn a spec string into a :class:`BusSpec` without opening anything."""
    if spec is None or not spec.strip():
        try:
            config: dict[str, Any] = dict(can.util.load_config())
        except (can.CanError, NotImplementedError, ValueError) as exc:
            raise BusUnavailableError(
                f"no usable python-can configuration (CAN_INTERFACE / ~/.canrc: {exc}); "
                + _FALLBACK_HINT
            ) from exc
        interface = config.get("interface")
        if not interface:
            raise BusUnavailableError(
                "no python-can configuration found (CAN_INTERFACE / ~/.canrc); " + _FALLBACK_HINT
            )
        extra = {k: v for k, v in config.items() if k not in ("interface", "channel")}
        channel = config.get("channel")
        return BusSpec(
            str(interface), None if channel is None else str(channel), extra, "python-can config"
        )
    spec = spec.strip()
    if spec == "auto":
        if netdev_up(AUTO_SOCKETCAN_CHANNEL, sys_net):
            return BusSpec("socketcan", AUTO_SOCKETCAN_CHANNEL, {}, "auto: vcan0 is up")
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, {}, "auto: no vcan0")
    interface, sep, channel = spec.partition(":")
    interface = interface.strip()
    if not interface:
        raise BusUnavailableError(f"bad bus spec {spec!r}: expected INTERFACE[:CHANNEL] or auto")
    if interface not in can.interfaces.VALID_INTERFACES:
        raise BusUnavailableError(
            f"unknown python-can interface {interface!r} in bus spec {spec!r} "
            f"(known: {', '.join(sorted(can.interfaces.VALID_INTERFACES))}); {_FALLBACK_HINT}"
        )
    channel, kwargs = _split_options(spec, channel)
    chan: str | None = channel.strip() if sep and channel.strip() else None
    if interface == "udp_multicast":
        if chan is not None and "@" in chan:
            chan, _, port_text = chan.rpartition("@")
            try:
                kwargs["port"] = int(port_text)
            except ValueError:
                raise BusUnavailableError(
                    f"bad udp_multicast port {port_text!r} in {spec!r}"
                ) from None
        chan = chan.strip("[]") if chan else DEFAULT_UDP_GROUP
    elif chan is not None and "@" in chan:
        chan, _, rate_text = chan.rpartition("@")
        try:
            rate = int(float(rate_text))
        except ValueError:
            rate = 0
        if rate <= 0:
            raise BusUnavailableError(f"bad bit rate {rate_text!r} in {spec!r}: expected "
                                      "bit/s, e.g. @500000")
        if interface == "socketcan":
            raise BusUnavailableError(
                f"socketcan takes its bit rate from the kernel, not from {spec!r}: "
                f"ip link set {chan} type can bitrate {rate} && ip link set {chan} up; "
                f"then --bus socketcan:{chan}")
        kwargs["bitrate"] = rate
    return BusSpec(interface, chan or None, kwargs)


def describe_bus(spec: str | None = "auto") -> str:
    """One line naming the bus ``spec`` resolves to, for logs."""
    try:
        return str(resolve_bus_spec(spec))
    except BusUnavailableError as exc:
        return f"unavailable bus {spec!r}: {exc}"


def open_bus(
    spec: str | None = "auto",
    *,
    receive_own_messages: bool = False,
    can_filters: list[dict[str, Any]] | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """Open the bus ``spec`` resolves to (see module doc); close it with ``shutdown()``.

    Extra ``kwargs`` go to the python-can bus (e.g. ``port=`` for udp_multicast).
    Raises :class:`BusUnavailableError` (a ValueError) when it cannot be opened.
    """
    resolved = resolve_bus_spec(spec)
    if resolved.interface == "socketcan":
        channel = resolved.channel or AUTO_SOCKETCAN_CHANNEL
        if not (_SYS_NET / channel).exists():
            raise BusUnavailableError(
                f"socketcan interface {channel} does not exist (no SocketCAN on this kernel, or "
                f"'ip link add {channel} type vcan' not done); {_FALLBACK_HINT}"
            )
    args = {**resolved.kwargs, **kwargs}
    if resolved.interface == "socketcan":
        args.setdefault("fd", True)  # the DBC's 12- and 20-byte frames are CAN FD (mtu 72)
    try:
        bus = can.Bus(
            interface=resolved.interface,
            channel=resolved.channel,
            receive_own_messages=receive_own_messages,
            can_filters=can_filters,
            **args,
        )
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as exc:
        raise BusUnavailableError(f"cannot open bus {resolved}: {exc}; {_FALLBACK_HINT}") from exc
    return bus


SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # linux/socket.h


def set_receive_buffer(bus: can.BusABC, nbytes: int) -> int | None:
    """Ask for an ``nbytes`` socket receive buffer on a socket-based bus (socketcan,
    udp_multicast), so bursts are queued rather than dropped. Returns the size the kernel
    granted (Linux reports twice the request), None when the bus has no socket."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError):
        return None
    if fd is None or fd < 0:
        return None
    sock = socket.socket(fileno=os.dup(fd))
    try:
        try:  # as root, past the net.core.rmem_max cap (212 kB on a stock kernel)
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, nbytes)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError:
        return None
    finally:
        sock.close()
