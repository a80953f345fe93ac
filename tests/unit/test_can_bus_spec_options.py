"""Bus specs for real interfaces: ``@BITRATE`` and python-can keys passed through."""

from __future__ import annotations

import pytest

from hil.can.bus import BusUnavailableError, bus_bitrate, open_bus, resolve_bus_spec


@pytest.mark.parametrize(("spec", "interface", "channel", "kwargs"), [
    ("pcan:PCAN_USBBUS1@500000", "pcan", "PCAN_USBBUS1", {"bitrate": 500000}),
    ("kvaser:0@250000", "kvaser", "0", {"bitrate": 250000}),
    ("vector:0@500000,app_name=CANalyzer", "vector", "0",
     {"bitrate": 500000, "app_name": "CANalyzer"}),
    ("pcan:PCAN_USBBUS1,fd=true,data_bitrate=2000000", "pcan", "PCAN_USBBUS1",
     {"fd": True, "data_bitrate": 2000000}),
    ("udp_multicast:239.0.0.1@45000", "udp_multicast", "239.0.0.1", {"port": 45000}),
])
def test_specs_resolve(spec: str, interface: str, channel: str, kwargs: dict[str, object]
                       ) -> None:
    got = resolve_bus_spec(spec)
    assert (got.interface, got.channel, got.kwargs) == (interface, channel, kwargs)


def test_bitrate_of_a_spec() -> None:
    assert bus_bitrate("pcan:PCAN_USBBUS1@500000") == 500000
    assert bus_bitrate("vector:0,bitrate=125000") == 125000
    assert bus_bitrate("udp_multicast:239.0.0.1@45000") is None  # a port, not a rate
    assert bus_bitrate("auto") is None


@pytest.mark.parametrize(("spec", "text"), [
    ("socketcan:can0@500000", "ip link set can0 type can bitrate 500000"),
    ("kvaser:0@fast", "bad bit rate"),
    ("pcan:PCAN_USBBUS1,fd", "expected KEY=VALUE"),
])
def test_bad_specs_say_why(spec: str, text: str) -> None:
    with pytest.raises(BusUnavailableError, match=text):
        resolve_bus_spec(spec)


def test_options_reach_the_python_can_bus() -> None:
    bus = open_bus("virtual:fourwics_spec_opts@500000,preserve_timestamps=true")
    try:
        assert bus.preserve_timestamps is True  # type: ignore[attr-defined]
    finally:
        bus.shutdown()
