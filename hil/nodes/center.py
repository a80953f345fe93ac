"""Center node: :class:`~firmware_py.controllers.center_layer.CenterLayer` behind the runner.

Trigger: every good ``BodyPreview`` frame (one per control cycle) -> update -> send
``CenterTargetsZ`` and ``CenterTargetsY``. The latest valid ``LocalReport_x`` per wheel
feeds the reverse process (like the offline wiring: the reports of the previous round);
stale ones set their bit in ``Status_CENTER.Faults``.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from firmware_py.comm.codec import Decoded, NodeState
from firmware_py.comm.safety import center_report_faults
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer
from firmware_py.signals import WHEELS, LocalReport, RoadPreview
from hil.nodes.common import load_setup
from hil.runtime.config import RunConfig
from hil.runtime.node import EventNode

REPORTS = tuple(f"LocalReport_{w}" for w in WHEELS)


class CenterNode(EventNode):
    name = "center"
    priority_offset = 1  # its targets are what the four locals wait for

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        setup = load_setup(cfg, "4wics")
        cal = setup.calibration
        assert cal is not None and cal.center is not None
        super().__init__(cfg, setup.period_ns, out_dir)
        self.layer = CenterLayer(cal.center, setup.speed_m_s, cal.control_period_s)

    def _report(self, name: str, now_ns: int) -> LocalReport | None:
        h = self.io.health[name]
        if not h.valid(now_ns):
            return None
        return LocalReport(h.value("ActualAccZ"), h.value("ActualAccY"), h.value("TrackingError"))

    def status_faults(self, dbc_node: str) -> int:
        return center_report_faults([self.io.health[n] for n in REPORTS], self.now_ns())

    def on_frame(self, d: Decoded, msg: can.Message) -> None:
        if d.name != "BodyPreview" or not d.ok:
            return
        self.begin_cycle()
        now = self.now_ns()
        s = d.signals
        preview = RoadPreview(float(s["RoadZ_FR"]), float(s["RoadZ_FL"]),
                              float(s["RoadY_FR"]), float(s["RoadY_FL"]))
        r = tuple(self._report(n, now) for n in REPORTS)
        t0 = time.perf_counter_ns()
        out = self.layer.update(CenterInputs(preview, (r[0], r[1], r[2], r[3])), now)
        self.compute_ns.append(time.perf_counter_ns() - t0)
        tz, ty = out.target_z_m_s2, out.target_y_m_s2
        self.io.send("CenterTargetsZ", {f"AccZ_{w}": tz[i] for i, w in enumerate(WHEELS)})
        self.io.send("CenterTargetsY", {f"AccY_{w}": ty[i] for i, w in enumerate(WHEELS)})
        self.state = NodeState.RUNNING
        self.end_cycle()
