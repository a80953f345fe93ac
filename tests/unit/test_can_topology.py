"""Split topology: each message's bus from the DBC, each process's buses, bus specs, MultiBus."""

from __future__ import annotations

import can
import pytest

from firmware_py.comm.codec import Encoder, get_database
from firmware_py.signals import WHEELS
from hil.can.topology import (
    MultiBus,
    bus_names,
    bus_spec,
    message_buses,
    open_process_bus,
    process_buses,
    resolve_topology,
    topology_specs,
)
from hil.runtime.config import RunConfig

CORNERS = tuple(f"corner_{w}" for w in WHEELS)


def test_every_message_is_on_its_dbc_bus() -> None:
    assert bus_names() == ("chassis", *CORNERS)
    where = message_buses()
    assert set(where) == {s.name for s in get_database().messages}
    for w in WHEELS:
        for m in (f"WheelSensor_{w}", f"LocalCmd_{w}", f"CentralCmd_{w}", f"WheelStatus_{w}",
                  f"Status_WHEEL_{w}"):
            assert where[m] == f"corner_{w}", m
        assert where[f"LocalReport_{w}"] == where[f"Status_LOCAL_{w}"] == "chassis"
    for m in ("BodyPreview", "BodyImu1", "BodyImu2", "CenterTargetsZ", "CenterTargetsY",
              "Status_CENTER", "Status_BODY"):
        assert where[m] == "chassis"


def test_each_process_is_on_the_buses_a_car_wires_it_to() -> None:
    assert process_buses("center") == ("chassis",)
    assert process_buses("local_rr") == ("chassis", "corner_RR")
    assert process_buses("plant") == ("chassis", *CORNERS)  # body ECU and four wheel ECUs
    assert process_buses("logger") == ("chassis", *CORNERS)
    assert process_buses("centralized") == ("chassis", *CORNERS)


def test_bus_specs_derived_from_the_run_bus() -> None:
    specs = topology_specs("udp_multicast:239.74.163.2@47000")
    assert specs["chassis"] == "udp_multicast:239.74.163.2@47000"
    assert specs["corner_RL"] == "udp_multicast:239.74.163.2@47004"
    assert bus_spec("socketcan:vcan0", 3, "corner_RR") == "socketcan:vcan3"
    assert bus_spec("socketcan:can1", 2, "corner_FL") == "socketcan:can3"
    assert bus_spec("virtual:run", 1, "corner_FR") == "virtual:run.corner_FR"
    assert bus_spec("udp_multicast:239.74.163.2", 1, "corner_FR").endswith("@43114")
    with pytest.raises(ValueError, match="use --topology single"):
        bus_spec("pcan:PCAN_USBBUS1@500000", 1, "corner_FR")
    with pytest.raises(ValueError, match="unknown topology"):
        RunConfig(topology="ring")


def test_auto_topology_is_split_where_the_bus_has_five_buses() -> None:
    assert RunConfig().topology == "single"  # a node alone: one bus unless configured
    assert resolve_topology("auto", "udp_multicast:239.74.163.2@47000") == "split"
    assert resolve_topology("auto", "virtual:x") == "split"
    assert resolve_topology("auto", "pcan:PCAN_USBBUS1@500000") == "single"
    # no vcan90..vcan94 on any machine this runs on: the one named bus
    assert resolve_topology("auto", "socketcan:vcan90") == "single"
    assert resolve_topology("single", "udp_multicast:239.74.163.2@47000") == "single"
    with pytest.raises(ValueError, match="unknown topology"):
        resolve_topology("mesh", "virtual:x")


def _frame(sender: str, name: str, signals: dict[str, float]) -> can.Message:
    fid, data = Encoder(sender).encode(name, signals, strict=False)
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                       is_fd=len(data) > 8)


def test_multibus_routes_by_message_and_names_the_channel() -> None:
    base = "virtual:topo-test"
    plant = open_process_bus(base, "plant", "split")
    local_fr = open_process_bus(base, "local_fr", "split")
    logger = open_process_bus(base, "logger", "split")
    try:
        assert isinstance(plant, MultiBus) and set(local_fr.buses) == {"chassis", "corner_FR"}
        sig = {"SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
               "SprungAccY": 0.0, "CycleIndex": 0, "CycleCount": 0}
        plant.send(_frame("WHEEL_FL", "WheelSensor_FL", sig))  # not local_fr's corner
        plant.send(_frame("WHEEL_FR", "WheelSensor_FR", sig))
        got = local_fr.recv(1.0)
        assert got is not None and got.channel == "corner_FR"
        assert got.arbitration_id == get_database().spec("WheelSensor_FR").frame_id
        assert local_fr.recv(0.05) is None  # the FL frame stayed on corner_FL
        seen = {logger.recv(1.0).channel for _ in range(2)}  # type: ignore[union-attr]
        assert seen == {"corner_FL", "corner_FR"}
    finally:
        for b in (plant, local_fr, logger):
            b.shutdown()
