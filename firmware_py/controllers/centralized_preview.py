"""Centralized LQG with wheelbase preview (the fair baseline of 4WICS), pure.

Reads what the centralized LQG reads (four wheel sensors, the body IMU) plus the front
road preview 4WICS's center layer reads. Per round the preview goes into a history
(newest last, the road before the start flat: zeros); the road chains of the design
(:mod:`design.central_preview`) are read from it at this speed's delays: the front road
at ``now + j T`` is the preview ``lookahead / v - j T`` ago, the rear road ``(wheelbase +
lookahead) / v - j T`` ago (linear interpolation, :func:`.preview.fold_taps`; a sample
the sensor has not seen yet, at speeds above the design's range, reads the newest).
One state-space block maps ``[measurements; chains]`` to the four forces, then the
actuator limits apply. Plain classes, no dataclasses (MicroPython-friendly).
"""

from __future__ import annotations

import math
from operator import mul

from firmware_py.calibration import CentralPreviewCalibration, ForceLimits
from firmware_py.controllers.centralized import measurement_vector
from firmware_py.controllers.preview import Folded, fold_taps, folded_rows, window_length
from firmware_py.limits import limit_force
from firmware_py.linalg import Vector
from firmware_py.signals import BodySensors, RoadPreview, WheelSensors


class CentralPreviewInputs:
    """The round's sensors and the preview (``None`` when stale: the last one is held)."""

    __slots__ = ("body", "preview", "wheels")

    def __init__(self, wheels: tuple[WheelSensors, WheelSensors, WheelSensors, WheelSensors],
                 body: BodySensors, preview: RoadPreview | None) -> None:
        self.wheels = wheels
        self.body = body
        self.preview = preview


class CentralPreviewState:
    """Controller state, front preview histories (m, newest last), last forces (N)."""

    __slots__ = ("hist_left", "hist_right", "last_force_N", "last_preview", "rounds",
                 "stale_previews", "x")

    def __init__(self, x: Vector, window: int) -> None:
        self.x = x
        self.hist_right = [0.0] * window
        self.hist_left = [0.0] * window
        self.last_force_N = (0.0, 0.0, 0.0, 0.0)
        self.last_preview: RoadPreview | None = None
        self.rounds = 0
        self.stale_previews = 0  # rounds that held the last preview


class CentralizedPreviewController:
    """``step(inputs, now_ns)`` -> the four forces (N); ``speed_m_s`` sets the delays."""

    def __init__(self, cal: CentralPreviewCalibration, limits: ForceLimits, speed_m_s: float
                 ) -> None:
        if not (speed_m_s > 0.0 and math.isfinite(speed_m_s)):
            raise ValueError(f"vehicle speed must be > 0 m/s, got {speed_m_s}")
        self.cal = cal
        self.limits = limits
        self.speed_m_s = speed_m_s
        period_s = cal.controller.dt_s
        lag_f = cal.lookahead_m / speed_m_s
        lag_r = (cal.wheelbase_m + cal.lookahead_m) / speed_m_s
        rows: list[Folded] = []
        clamped = 0
        try:
            for n, lag0 in ((cal.n_front, lag_f), (cal.n_rear, lag_r)):
                for j in range(n):
                    for track in (0, 1):
                        f, c = fold_taps([j * period_s], [1.0], [0.0], own_track=track,
                                         lag0_s=lag0, period_s=period_s,
                                         history=cal.preview_history)
                        rows.append(f)
                        clamped += c > 0.0
        except ValueError as exc:
            raise ValueError(f"vehicle speed {speed_m_s:.3g} m/s is too low for the "
                             f"calibration: the rear delay {lag_r:.3f} s exceeds the preview "
                             f"history ({exc})") from exc
        self.window = window_length(rows)
        self.W = folded_rows(rows, self.window)
        # chain samples beyond what the sensor has seen (they read the newest sample)
        self.clamped_samples = clamped
        self.step_N = limits.force_rate_max_N_s * period_s
        self.state = CentralPreviewState(cal.controller.zero_state(), self.window)
        self.reset()

    def reset(self) -> None:
        self.state = CentralPreviewState(self.cal.controller.zero_state(), self.window)

    def step(self, inp: CentralPreviewInputs, now_ns: int) -> tuple[float, float, float, float]:
        """One round; rounds are periodic (``now_ns`` is kept for the firmware signature)."""
        v = measurement_vector(inp.wheels, inp.body, "centralized preview controller")
        s = self.state
        pv = inp.preview
        if pv is None or not math.isfinite(pv.z_fr_m + pv.z_fl_m):
            s.stale_previews += 1
            pv = s.last_preview or RoadPreview(0.0, 0.0, 0.0, 0.0)
        s.last_preview = pv
        hr, hl = s.hist_right, s.hist_left
        del hr[0], hl[0]
        hr.append(pv.z_fr_m)
        hl.append(pv.z_fl_m)
        window = hr + hl
        chains = tuple([sum(map(mul, row, window)) for row in self.W])
        s.x, u = self.cal.controller.step(s.x, v + chains)
        lim = self.limits
        last = s.last_force_N
        f0 = limit_force(u[0], last[0], lim.force_max_N, self.step_N)[0]
        f1 = limit_force(u[1], last[1], lim.force_max_N, self.step_N)[0]
        f2 = limit_force(u[2], last[2], lim.force_max_N, self.step_N)[0]
        f3 = limit_force(u[3], last[3], lim.force_max_N, self.step_N)[0]
        s.last_force_N = (f0, f1, f2, f3)
        s.rounds += 1
        return s.last_force_N
