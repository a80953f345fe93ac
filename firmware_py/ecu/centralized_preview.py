"""Centralized-preview ECU: the full-vehicle LQG with wheelbase preview.

The centralized ECU's cycle (``WheelSensor_FR..RL``, ``BodyImu1``, ``BodyImu2``) plus the
cycle's ``BodyPreview`` (the DBC already routes it to ``CENTRAL``), the same
``CentralCmd_x`` frames: the node is the ``CENTRAL`` DBC node with another calibration.
"""

from __future__ import annotations

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded
from firmware_py.controllers.centralized_preview import (
    CentralizedPreviewController,
    CentralPreviewInputs,
)
from firmware_py.ecu.base import Ecu, wheel_sensors
from firmware_py.ecu.centralized import CYCLE_SET, SENSORS, CentralizedEcu, body_sensors
from firmware_py.signals import RoadPreview


class CentralizedPreviewEcu(CentralizedEcu):
    """``cal``: a ``centralized-preview`` calibration; ``speed_m_s``: vehicle speed (the
    rear road's delay behind the preview)."""

    cycle_set = CYCLE_SET | {"BodyPreview"}

    def __init__(self, cal: Calibration, speed_m_s: float,
                 give_up_ns: int | None = None) -> None:
        if cal.kind != "centralized-preview" or cal.centralized_preview is None:
            raise ValueError(f"the centralized-preview ECU needs a 'centralized-preview' "
                             f"calibration, got {cal.kind!r}")
        Ecu.__init__(self, "CENTRAL")
        self.preview_ctrl = CentralizedPreviewController(cal.centralized_preview, cal.limits,
                                                         speed_m_s)
        self._init_cycles(cal, give_up_ns)
        self.reset()

    def reset(self) -> None:
        Ecu.reset(self)
        self.preview_ctrl.reset()
        self._reset_cycles()

    def _forces(self, p: dict[str, Decoded], now_ns: int) -> tuple[float, float, float, float]:
        w = [wheel_sensors(p[n].signals) for n in SENSORS]
        s = p["BodyPreview"].signals
        preview = RoadPreview(float(s["RoadZ_FR"]), float(s["RoadZ_FL"]),
                              float(s["RoadY_FR"]), float(s["RoadY_FL"]))
        return self.preview_ctrl.step(
            CentralPreviewInputs((w[0], w[1], w[2], w[3]), body_sensors(p), preview), now_ns)

    def stats(self) -> dict[str, object]:
        """Run statistics: chain samples beyond the preview seen (speed above the design)."""
        return {"central_preview_clamped_samples": self.preview_ctrl.clamped_samples}
