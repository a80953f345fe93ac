"""Bus selection: spec parsing, auto fallback, errors, and loopback on this machine."""

from __future__ import annotations

import os
from pathlib import Path

import can
import pytest

from firmware_py.comm.codec import Decoder, Encoder, example_signals
from hil.can import bus
from hil.can.bus import BusUnavailableError, describe_bus, open_bus, resolve_bus_spec, udp_spec


def _port(offset: int) -> int:
    # A port per test process so parallel runs do not hear each other.
    return 20000 + (os.getpid() * 7 + offset) % 40000


def test_resolve_interface_channel() -> None:
    assert resolve_bus_spec("virtual:foo") == bus.BusSpec("virtual", "foo")
    assert resolve_bus_spec("socketcan:vcan3").channel == "vcan3"
    s = resolve_bus_spec("udp_multicast:239.0.0.1@43113")
    assert (s.interface, s.channel, s.kwargs) == ("udp_multicast", "239.0.0.1", {"port": 43113})
    v6 = resolve_bus_spec("udp_multicast:ff15:7079:7468:6f6e:6465:6d6f:6d63:6173@5000")
    assert v6.channel == "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173" and v6.kwargs["port"] == 5000
    assert resolve_bus_spec("udp_multicast").channel == bus.DEFAULT_UDP_GROUP
    assert udp_spec(5000, "239.1.2.3") == "udp_multicast:239.1.2.3@5000"
    with pytest.raises(ValueError):
        udp_spec(80)


def test_auto_prefers_vcan0_when_up(tmp_path: Path) -> None:
    (tmp_path / "vcan0").mkdir()
    (tmp_path / "vcan0" / "flags").write_text("0x1\n")  # IFF_UP
    assert resolve_bus_spec("auto", tmp_path).interface == "socketcan"
    (tmp_path / "vcan0" / "flags").write_text("0x0\n")  # down
    assert resolve_bus_spec("auto", tmp_path).interface == "udp_multicast"
    empty = tmp_path / "none"
    empty.mkdir()
    s = resolve_bus_spec("auto", empty)
    assert (s.interface, s.channel) == ("udp_multicast", bus.DEFAULT_UDP_GROUP)


def test_errors_name_the_fallback() -> None:
    with pytest.raises(BusUnavailableError, match="--bus auto"):
        resolve_bus_spec("nosuchiface:x")
    with pytest.raises(BusUnavailableError, match="udp_multicast"):
        open_bus("socketcan:vcan_fourwics_absent")
    with pytest.raises(BusUnavailableError):
        resolve_bus_spec("udp_multicast:239.0.0.1@notaport")
    assert issubclass(BusUnavailableError, ValueError)
    assert "unavailable" in describe_bus("nosuchiface:x")


def test_python_can_config_from_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "envchan")
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc
    s = resolve_bus_spec(None)
    assert (s.interface, s.channel) == ("virtual", "envchan")
    assert resolve_bus_spec("").interface == "virtual"
    monkeypatch.delenv("CAN_INTERFACE")
    monkeypatch.delenv("CAN_CHANNEL")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "absent")], raising=False)
    with pytest.raises(BusUnavailableError, match="auto"):
        resolve_bus_spec(None)


def test_virtual_bus_carries_codec_frames() -> None:
    a = open_bus("virtual:fourwics_test_bus")
    b = open_bus("virtual:fourwics_test_bus")
    try:
        fid, data = Encoder("CENTER").encode("CenterTargetsZ", example_signals("CenterTargetsZ"))
        a.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        msg = b.recv(1.0)
        assert msg is not None
        assert Decoder().decode(msg.arbitration_id, msg.data).ok
        assert isinstance(a, can.BusABC)
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize(
    "group", [bus.DEFAULT_UDP_GROUP, bus.DEFAULT_UDP_IPV4_GROUP, "239.74.163.9"]
)
def test_udp_multicast_loopback_here(group: str) -> None:
    spec = udp_spec(_port(sum(map(ord, group)) % 997), group)
    tx = open_bus(spec)
    rx = open_bus(spec)
    try:
        tx.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        msg = rx.recv(2.0)
        assert msg is not None and msg.arbitration_id == 0x123 and bytes(msg.data) == b"\x01\x02"
    finally:
        tx.shutdown()
        rx.shutdown()


def test_udp_ports_isolate_runs() -> None:
    a = open_bus(udp_spec(_port(1001)))
    b = open_bus(udp_spec(_port(1002)))
    try:
        a.send(can.Message(arbitration_id=0x10, data=b"\x00", is_extended_id=False))
        assert b.recv(0.3) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_auto_opens_here() -> None:
    b = open_bus("auto", port=_port(1003))
    try:
        assert isinstance(b, can.BusABC)
        assert describe_bus("auto").startswith(("udp_multicast", "socketcan"))
    finally:
        b.shutdown()
