"""Comfort against road holding: a sweep of the one cost's tire-load weight, every design.

Every design is stated against one cost (:class:`design.full_vehicle.CentralWeights`);
this sweeps one scalar of it, the tire-deflection weight ``q_tire`` (per m^2), for all of
them at once: the centralized designs' full-vehicle cost, the 4WICS locals' quarter-car
form of it (:data:`design.quarter_car.LocalWeights.q_tire`) and the 4WICS feed-forward's
tap fit (which minimises the one cost on the coupled car). Each weight re-designs every
calibration into a scratch directory (for the shipped D_apply), then 4WICS, the
``locals-only`` ablation, ``centralized`` and ``centralized-preview`` run over the same
road. Each point is (worst-corner dynamic tire load ratio, max travel, driver RMS), with
the one cost at the shipped weights (``reference_cost``): the front of each design
family. The passive car is one point.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from design.calibrate import DesignSettings, write_calibrations
from design.full_vehicle import CentralWeights
from design.quarter_car import LocalWeights
from hil.sim.offline import SimConfig, result_metrics, run_offline
from plant_sim.params import PAPER, VehicleParams
from plant_sim.roads import make_road

DEFAULT_WEIGHTS: tuple[float, ...] = (5e3, 1e4, 2e4, 4e4, 8e4)
# each controller and the calibration file it runs on
SWEPT: tuple[tuple[str, str], ...] = (("4wics", "4wics"), ("locals-only", "4wics"),
                                      ("centralized", "centralized"),
                                      ("centralized-preview", "centralized-preview"))


def _point(cfg: SimConfig, road: Any) -> dict[str, Any]:
    from hil.reports.offline import reference_cost

    res = run_offline(cfg, road=road)
    m = result_metrics(res)
    dyn = m["dynamic_tire_load_ratio"]
    return {"driver_rms": m["rms"]["driver"], "heave_rms": m["rms"]["heave"],
            "pitch_rms": m["rms"]["pitch"], "roll_rms": m["rms"]["roll"],
            "dynamic_tire_load_ratio": dyn, "worst_dynamic_tire_load_ratio": max(dyn.values()),
            "max_travel_m": m["max_travel_m"], "lift_off_steps": int(sum(m["lift_off_steps"])),
            "reference_cost": reference_cost(res)["total"]}


def run_tradeoff(weights: Sequence[float] = DEFAULT_WEIGHTS, *, params: VehicleParams = PAPER,
                 scenario: str = "c-road", duration_s: float = 60.0, seed: int = 0,
                 progress: Callable[[str], None] | None = None,
                 sensor_noise: bool = True) -> dict[str, Any]:
    """Design and run every weight; returns the ``tradeoff.json`` document."""
    if not weights or any(not w > 0.0 for w in weights):
        raise ValueError("road-holding weights must be > 0")
    road = make_road(scenario, duration_s=duration_s, seed=seed, params=params)
    base = SimConfig(scenario=scenario, controller="passive", duration_s=duration_s, seed=seed,
                     params=params, sensor_noise=sensor_noise)
    passive = _point(base, road)
    shipped = DesignSettings()
    points = []
    failed: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="fourwics-tradeoff-") as tmp:
        for w in weights:
            if progress:
                progress(f"q_tire {w:g}: design and run")
            s = dataclasses.replace(shipped, local=dataclasses.replace(shipped.local, q_tire=w),
                                    central=dataclasses.replace(shipped.central, q_tire=w))
            out = Path(tmp) / f"q{w:g}"
            try:
                write_calibrations(params, out, s)
            except RuntimeError as exc:  # e.g. no H-infinity controller at this weight
                failed.append({"q_tire": w, "error": str(exc)})
                if progress:
                    progress(f"q_tire {w:g}: design failed ({exc}); skipped")
                continue
            point: dict[str, Any] = {"q_tire": w}
            for name, kind in SWEPT:
                point[name] = _point(dataclasses.replace(
                    base, controller=name, calibration_path=out / f"{kind}.json"), road)
            points.append(point)
    return {"format": "fourwics-tradeoff", "scenario": scenario, "road": road.name,
            "duration_s": duration_s, "seed": seed, "vehicle": params.name,
            "sensor_noise": sensor_noise, "apply_delay_s": shipped.apply_delay_s,
            "weight": "q_tire (tire deflection, per m^2) of the one cost: every design's "
                      "(the 4WICS locals' quarter-car cost and feed-forward fit, the "
                      "centralized designs' cost)",
            "controllers": [name for name, _ in SWEPT],
            "shipped_q_tire": CentralWeights().q_tire,
            "shipped_q_tire_local": LocalWeights().q_tire, "passive": passive,
            "points": points, "failed": failed}


STYLES = {"4wics": "o-", "locals-only": "s--", "centralized": "^:",
          "centralized-preview": "D-."}


def write_tradeoff_figure(doc: dict[str, Any], path: Path) -> Path:
    """Driver RMS against the worst corner's dynamic tire load ratio (left) and the max
    suspension travel (right), one line per controller, labels q_tire, passive marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.4), sharey=True)
    pv = doc["passive"]
    for ax, key, label in ((axes[0], "worst_dynamic_tire_load_ratio",
                            "worst-corner dynamic tire load RMS / static load (-)"),
                           (axes[1], "max_travel_m", "max suspension travel (m)")):
        for name in doc.get("controllers", ["4wics", "locals-only"]):
            pts = [p for p in doc["points"] if name in p]
            xs = [p[name][key] for p in pts]
            ys = [p[name]["driver_rms"] for p in pts]
            ax.plot(xs, ys, STYLES.get(name, "x-"), label=name)
            for p, x, y in zip(pts, xs, ys, strict=True):
                ax.annotate(f"{p['q_tire']:g}", (x, y), textcoords="offset points",
                            xytext=(4, 4), fontsize=6)
        ax.plot([pv[key]], [pv["driver_rms"]], "k*", ms=12, label="passive")
        ax.set_xlabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("driver RMS acceleration (m/s^2)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Comfort vs road holding ({doc['road']}, {doc['vehicle']}); labels: q_tire",
                 fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
