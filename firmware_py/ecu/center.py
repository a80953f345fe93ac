"""Center ECU: the 4WICS center layer between BodyPreview and the per-wheel targets.

Trigger: every good ``BodyPreview`` frame (one per control cycle) -> center layer ->
``CenterTargetsZ`` and ``CenterTargetsY`` with the preview's ``CycleIndex``. The latest
valid ``LocalReport_x`` per wheel feeds the reverse process (the reports of the previous
round, like the offline wiring); a stale one sets its bit in ``Status_CENTER.Faults``.
A target beyond the range the DBC declares for it (an extreme preview) is sent at the
range's bound and counted (``center_saturated_targets``): the encoder would saturate it
anyway, the ECU says so.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, NodeState, get_database
from firmware_py.comm.safety import center_report_faults
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer
from firmware_py.ecu.base import Ecu, Tx, cycle_index
from firmware_py.signals import WHEELS, LocalReport, RoadPreview

REPORTS = tuple(f"LocalReport_{w}" for w in WHEELS)


class CenterEcu(Ecu):
    """``cal``: a ``4wics`` calibration; ``speed_m_s``: vehicle speed (rear preview delay).

    ``targets=False`` is the ``locals-only`` ablation: the center layer still runs (its
    statistics stay observable) but every target it sends is zero.
    """

    trigger = "BodyPreview"

    def __init__(self, cal: Calibration, speed_m_s: float, targets: bool = True) -> None:
        if cal.kind != "4wics" or cal.center is None:
            raise ValueError(f"the center needs a '4wics' calibration, got {cal.kind!r}")
        super().__init__("CENTER")
        self.layer = CenterLayer(cal.center, speed_m_s, cal.control_period_s)
        self.targets = targets
        # the declared range of each target (DBC): what a local may receive
        db = get_database()
        self.target_range = {sig: (lo, hi) for name in ("CenterTargetsZ", "CenterTargetsY")
                             for sig, lo, hi, _tol in db.ranges(name)
                             if sig.startswith("Acc")}
        self.saturated_targets = 0

    def reset(self) -> None:
        super().reset()
        self.layer.reset()
        self.saturated_targets = 0  # targets limited to their declared range

    def _report(self, name: str, now_ns: int) -> LocalReport | None:
        h = self.health[name]
        if not h.valid(now_ns):
            return None
        return LocalReport(h.value("ActualAccZ"), h.value("ActualAccY"), h.value("TrackingError"))

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            if self.accept(d, now_ns) and d.name == self.trigger and d.ok:
                tx += self._run(d, now_ns)
        return tx

    def _run(self, d: Decoded, now_ns: int) -> list[Tx]:
        s = d.signals
        preview = RoadPreview(float(s["RoadZ_FR"]), float(s["RoadZ_FL"]),
                              float(s["RoadY_FR"]), float(s["RoadY_FL"]))
        r = [self._report(n, now_ns) for n in REPORTS]
        out = self.layer.update(CenterInputs(preview, (r[0], r[1], r[2], r[3])), now_ns)
        self.cycles += 1
        self.state = NodeState.RUNNING
        cycle = cycle_index(d) or 0
        zero = (0.0, 0.0, 0.0, 0.0)
        az, ay = (out.target_z_m_s2, out.target_y_m_s2) if self.targets else (zero, zero)
        tz: dict[str, float | int] = {f"AccZ_{w}": self._limit(f"AccZ_{w}", az[i])
                                      for i, w in enumerate(WHEELS)}
        ty: dict[str, float | int] = {f"AccY_{w}": self._limit(f"AccY_{w}", ay[i])
                                      for i, w in enumerate(WHEELS)}
        tz["CycleIndex"] = ty["CycleIndex"] = cycle
        return [("CenterTargetsZ", tz), ("CenterTargetsY", ty)]

    def _limit(self, signal: str, value: float) -> float:
        """``value`` within the signal's declared range (counted when it was not)."""
        lo, hi = self.target_range[signal]
        if lo <= value <= hi:
            return value
        self.saturated_targets += 1
        return lo if value < lo else hi

    def stats(self) -> dict[str, object]:
        """Run statistics: the fraction of rounds each pre-estimate was clipped (0..1)."""
        names = ("heave", "pitch", "roll", "lateral", "yaw")
        frac = self.layer.clipped_fraction()
        return {"center_clipped_fraction": dict(zip(names, frac, strict=True)),
                "center_rounds": self.layer.state.rounds, "center_targets": self.targets,
                "center_saturated_targets": self.saturated_targets}

    def faults(self, now_ns: int) -> int:
        return center_report_faults([self.health[n] for n in REPORTS], now_ns)
