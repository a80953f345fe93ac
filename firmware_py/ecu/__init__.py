"""ECU applications: everything one ECU does between its received and its sent frames.

Each class is ``step(rx, now_ns) -> tx`` over explicit state with ``reset()``: ``rx`` are
the decoded frames (:class:`~firmware_py.comm.codec.Decoded`: message name, status,
signals) received since the last step, in arrival order; ``tx`` the frames to send, as
``(message name, signals)``. The ECU owns the signal mapping, message freshness and
hold/decay, pairing by ``CycleIndex``, the safety gate, fault bits and ``Status``
content. Pure: no I/O, no clock reads (time is ``now_ns``), no dataclasses (MicroPython).

* :class:`~firmware_py.ecu.center.CenterEcu` - the 4WICS center layer;
* :class:`~firmware_py.ecu.local.LocalEcu` - one corner's local layer (corner = config);
* :class:`~firmware_py.ecu.wheel.WheelEcu` - a wheel actuator's command gate, WheelStatus;
* :class:`~firmware_py.ecu.centralized.CentralizedEcu` - the full-vehicle LQG;
* :class:`~firmware_py.ecu.centralized_preview.CentralizedPreviewEcu` - the same with the
  wheelbase preview 4WICS's center gets.
"""

from firmware_py.ecu.base import Ecu, Tx, cycle_index
from firmware_py.ecu.center import CenterEcu
from firmware_py.ecu.centralized import CentralizedEcu
from firmware_py.ecu.centralized_preview import CentralizedPreviewEcu
from firmware_py.ecu.local import LocalEcu
from firmware_py.ecu.wheel import WheelEcu
from fourwics_contract import CYCLE_MOD

__all__ = ["CYCLE_MOD", "CenterEcu", "CentralizedEcu", "CentralizedPreviewEcu",
           "Ecu", "LocalEcu", "Tx", "WheelEcu",
           "cycle_index"]
