"""The 4WICS controller in one process: center layer plus four independent local layers.

Used by the offline runner and benchmarks. Over CAN each piece runs in its own node
with the same classes; the wiring here mirrors the bus: the center uses the reports of
the previous round (they arrive after its targets), and each local uses this round's
target.

``center_targets=False`` is the ``locals-only`` ablation: the center still runs (its
outputs stay observable) but every local receives zero targets, so the comparison
isolates what the center layer's targets contribute.
"""

from __future__ import annotations

from firmware_py.calibration import Calibration
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer, CenterOutputs
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.signals import LocalReport, VehicleMeasurements


class HierarchicalController:
    def __init__(self, cal: Calibration, speed_m_s: float, center_targets: bool = True) -> None:
        if cal.kind != "4wics" or cal.center is None or cal.locals is None:
            raise ValueError(f"4WICS needs a '4wics' calibration, got {cal.kind!r}")
        self.center = CenterLayer(cal.center, speed_m_s, cal.control_period_s)
        self.locals = tuple(LocalLayer(lc, cal.limits) for lc in cal.locals)
        self.center_targets = center_targets
        self.reports: tuple[LocalReport | None, ...] = (None,) * 4
        self.last_center: CenterOutputs | None = None

    def reset(self) -> None:
        self.center.reset()
        for loc in self.locals:
            loc.reset()
        self.reports = (None,) * 4
        self.last_center = None

    def stats(self) -> dict[str, object]:
        """Run statistics: the fraction of rounds each pre-estimate was clipped (0..1)."""
        names = ("heave", "pitch", "roll", "lateral", "yaw")
        frac = self.center.clipped_fraction()
        return {"center_clipped_fraction": dict(zip(names, frac, strict=True)),
                "center_rounds": self.center.state.rounds,
                "center_targets": self.center_targets}

    def update(self, meas: VehicleMeasurements, now_ns: int) -> tuple[float, float, float, float]:
        r = self.reports
        out = self.center.update(CenterInputs(meas.preview, (r[0], r[1], r[2], r[3])), now_ns)
        self.last_center = out
        tz, ty = ((out.target_z_m_s2, out.target_y_m_s2) if self.center_targets
                  else ((0.0,) * 4, (0.0,) * 4))
        forces = []
        reports = []
        for i, loc in enumerate(self.locals):
            lo = loc.update(LocalInputs(tz[i], ty[i], meas.wheels[i]), now_ns)
            forces.append(lo.force_N)
            reports.append(lo.report)
        self.reports = tuple(reports)
        return (forces[0], forces[1], forces[2], forces[3])
