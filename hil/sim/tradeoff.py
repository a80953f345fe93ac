"""Comfort against road holding: a sweep of the local layers' road-holding weight.

For each weight ``q_tire`` (the tire-deflection term of the quarter-car cost, per m^2;
the shipped design uses :data:`design.quarter_car.LocalWeights.q_tire`), the whole 4WICS
calibration is re-designed (locals, then the center's feed-forward on the coupled car with
those locals) into a scratch directory, and 4WICS and the ``locals-only`` ablation run over
the same road. Each point is (worst-corner dynamic tire load ratio, driver RMS): the
Pareto front of the design family. The passive car is one point.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from design.calibrate import DesignSettings, write_calibrations
from design.quarter_car import LocalWeights
from hil.sim.offline import SimConfig, result_metrics, run_offline
from plant_sim.params import PAPER, VehicleParams
from plant_sim.roads import make_road

DEFAULT_WEIGHTS: tuple[float, ...] = (2e4, 3e4, 4e4, 6e4, 1e5)


def _point(cfg: SimConfig, road: Any) -> dict[str, Any]:
    m = result_metrics(run_offline(cfg, road=road))
    dyn = m["dynamic_tire_load_ratio"]
    return {"driver_rms": m["rms"]["driver"], "heave_rms": m["rms"]["heave"],
            "pitch_rms": m["rms"]["pitch"], "roll_rms": m["rms"]["roll"],
            "dynamic_tire_load_ratio": dyn, "worst_dynamic_tire_load_ratio": max(dyn.values()),
            "lift_off_steps": int(sum(m["lift_off_steps"]))}


def run_tradeoff(weights: Sequence[float] = DEFAULT_WEIGHTS, *, params: VehicleParams = PAPER,
                 scenario: str = "c-road", duration_s: float = 60.0, seed: int = 0,
                 progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Design and run every weight; returns the ``tradeoff.json`` document."""
    if not weights or any(not w > 0.0 for w in weights):
        raise ValueError("road-holding weights must be > 0")
    road = make_road(scenario, duration_s=duration_s, seed=seed, params=params)
    base = SimConfig(scenario=scenario, controller="passive", duration_s=duration_s, seed=seed,
                     params=params)
    passive = _point(base, road)
    shipped = DesignSettings()
    points = []
    failed: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="fourwics-tradeoff-") as tmp:
        for w in weights:
            if progress:
                progress(f"q_tire {w:g}: design and run")
            s = dataclasses.replace(shipped, local=dataclasses.replace(shipped.local, q_tire=w))
            out = Path(tmp) / f"q{w:g}"
            try:
                write_calibrations(params, out, s)
            except RuntimeError as exc:  # e.g. no H-infinity controller at this weight
                failed.append({"q_tire": w, "error": str(exc)})
                if progress:
                    progress(f"q_tire {w:g}: design failed ({exc}); skipped")
                continue
            cal = out / "4wics.json"
            p4 = _point(dataclasses.replace(base, controller="4wics", calibration_path=cal), road)
            pl = _point(dataclasses.replace(base, controller="locals-only", calibration_path=cal),
                        road)
            points.append({"q_tire": w, "4wics": p4, "locals-only": pl})
    return {"format": "fourwics-tradeoff", "scenario": scenario, "road": road.name,
            "duration_s": duration_s, "seed": seed, "vehicle": params.name,
            "weight": "local q_tire (tire deflection, per m^2)",
            "shipped_q_tire": LocalWeights().q_tire, "passive": passive, "points": points,
            "failed": failed}


def write_tradeoff_figure(doc: dict[str, Any], path: Path) -> Path:
    """Driver RMS against worst-corner dynamic tire load ratio, passive marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for name, style in (("4wics", "o-"), ("locals-only", "s--")):
        xs = [p[name]["worst_dynamic_tire_load_ratio"] for p in doc["points"]]
        ys = [p[name]["driver_rms"] for p in doc["points"]]
        ax.plot(xs, ys, style, label=name)
        for p, x, y in zip(doc["points"], xs, ys, strict=True):
            if name == "4wics":
                ax.annotate(f"{p['q_tire']:g}", (x, y), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
    pv = doc["passive"]
    ax.plot([pv["worst_dynamic_tire_load_ratio"]], [pv["driver_rms"]], "k*", ms=12,
            label="passive")
    ax.set_xlabel("worst-corner dynamic tire load RMS / static load (-)")
    ax.set_ylabel("driver RMS acceleration (m/s^2)")
    ax.set_title(f"Comfort vs road holding ({doc['road']}, {doc['vehicle']}); "
                 "labels: q_tire", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
