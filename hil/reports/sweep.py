"""Sweep outputs: ``sweep.csv`` (and ``sweep.parquet`` with the same columns when pyarrow is
installed, the ``parquet`` extra), the 4WICS ratios per condition (``sweep.md``) and
heatmaps.

The figure of merit is the driver RMS acceleration (``rms.driver``, m/s^2, what
``fourwics sim`` reports). For each condition (road, speed, payload) and seed the
ratio ``4WICS / baseline`` compares runs on the same road realisation; below 1 is
better. ``sweep.md`` gives its median and spread (min, max) over the seeds; the
heatmaps show the improvement ``(1 - median ratio) * 100 %`` by road and speed, one
figure per payload and baseline.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fourwics_contract import WHEELS
from hil.analysis.stats import median

RMS_SIGNALS = ("driver", "heave", "pitch", "roll", "lateral", "yaw")
METRIC = "driver"  # the rms entry the ratios compare
BASELINES = ("passive", "centralized", "centralized-preview")  # the last: the fair one
SUBJECT = "4wics"

Condition = tuple[str, float, float]  # road as given, speed km/h, payload kg


def csv_columns() -> list[str]:
    return (["road", "speed_kmh", "payload_kg", "seed", "controller", "duration_s"]
            + [f"rms_{s}" for s in RMS_SIGNALS]
            + ["weighted_rms_driver", "max_travel_m"]
            + [f"dynamic_tire_load_ratio_{w}" for w in WHEELS]
            + [f"lift_off_steps_{w}" for w in WHEELS]
            + [f"bump_stop_steps_{w}" for w in WHEELS])


def table_rows(rows: Sequence[dict[str, Any]]) -> list[list[Any]]:
    """The rows flattened in :func:`csv_columns` order (``rms_driver``,
    ``lift_off_steps_FR``, ...)."""
    out = []
    for r in rows:
        dtlr = r["dynamic_tire_load_ratio"]
        out.append([r["road"], r["speed_kmh"], r["payload_kg"], r["seed"], r["controller"],
                    r["duration_s"], *(r["rms"].get(s) for s in RMS_SIGNALS),
                    r["weighted_rms_driver"], r["max_travel_m"],
                    *(dtlr[k] for k in WHEELS), *r["lift_off_steps"], *r["bump_stop_steps"]])
    return out


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """One line per row, nested metrics flattened (see :func:`table_rows`)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(csv_columns())
        w.writerows(table_rows(rows))


def write_parquet(path: Path, rows: Sequence[dict[str, Any]]) -> bool:
    """The CSV's columns and rows as a Parquet file; False (nothing written) without
    pyarrow (``pip install -e ".[parquet]"``)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    columns = list(zip(*table_rows(rows), strict=True)) or [()] * len(csv_columns())
    table = pa.table({name: list(values) for name, values in zip(csv_columns(), columns,
                                                                 strict=True)})
    pq.write_table(table, path)
    return True


def ratios(rows: Sequence[dict[str, Any]], baseline: str, subject: str = SUBJECT
           ) -> dict[Condition, list[float]]:
    """Per condition, ``subject / baseline`` of ``rms[METRIC]`` for every seed with both."""
    value: dict[tuple[Condition, int, str], float] = {}
    for r in rows:
        value[((r["road"], r["speed_kmh"], r["payload_kg"]), r["seed"], r["controller"])] = \
            float(r["rms"][METRIC])
    out: dict[Condition, list[float]] = {}
    for (cond, seed, ctrl), v in value.items():
        if ctrl != subject:
            continue
        base = value.get((cond, seed, baseline))
        if base is not None and base > 0.0:
            out.setdefault(cond, []).append(v / base)
    return out


def ratio_summary(values: Sequence[float]) -> dict[str, float | int]:
    return {"median": median(values), "min": min(values), "max": max(values),
            "n_seeds": len(values)}


def summaries(rows: Sequence[dict[str, Any]]) -> dict[str, dict[Condition, dict[str, Any]]]:
    """Median and spread of the 4WICS ratio per baseline and condition."""
    return {b: {c: ratio_summary(v) for c, v in ratios(rows, b).items()} for b in BASELINES}


def _conditions(rows: Sequence[dict[str, Any]]) -> list[Condition]:
    seen: dict[Condition, None] = {}
    for r in rows:
        seen.setdefault((r["road"], r["speed_kmh"], r["payload_kg"]), None)
    return list(seen)


def sweep_markdown(rows: Sequence[dict[str, Any]], grid: dict[str, Any], stats: dict[str, Any],
                   figures: Sequence[Path] = ()) -> str:
    """``sweep.md``: the grid, then one line per condition with the ratios' median and spread."""
    summ = summaries(rows)
    dur = grid["duration_s"]
    duration = "the sim default per road" if dur is None else f"{dur:g} s"
    lines = [
        "# Sweep",
        "",
        f"{stats['cases_total']} cases ({stats['cases_run']} run, {stats['cases_skipped']} "
        f"already done, {stats['cases_failed']} failed): roads {', '.join(grid['roads'])}; "
        f"speeds {', '.join(f'{v:g}' for v in grid['speeds_kmh'])} km/h; payloads "
        f"{', '.join(f'{v:g}' for v in grid['payloads_kg'])} kg; {len(grid['seeds'])} seeds; "
        f"controllers {', '.join(grid['controllers'])}; duration {duration}.",
        "",
        "Driver RMS acceleration ratio 4WICS / baseline on the same road realisation "
        "(below 1 is better): median over seeds and spread [min, max].",
        "",
        "| road | speed (km/h) | payload (kg) | seeds | "
        + " | ".join(f"4WICS/{b} | spread" for b in BASELINES) + " |",
        "|" + "---|" * (4 + 2 * len(BASELINES)),
    ]
    for cond in _conditions(rows):
        cells = []
        n = 0
        for b in BASELINES:
            s = summ[b].get(cond)
            if s is None:
                cells += ["-", "-"]
            else:
                n = max(n, int(s["n_seeds"]))
                cells += [f"{s['median']:.3f}", f"[{s['min']:.3f}, {s['max']:.3f}]"]
        road, speed, payload = cond
        lines.append(f"| {road} | {speed:g} | {payload:g} | {n or '-'} | " + " | ".join(cells)
                     + " |")
    if figures:
        lines += ["", "Improvement of 4WICS, (1 - median ratio) x 100 %:", ""]
        lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"


def write_heatmaps(rows: Sequence[dict[str, Any]], grid: dict[str, Any], out: Path
                   ) -> list[Path]:
    """One PNG per payload and baseline: road (rows) by speed (columns), improvement in %."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    roads, speeds = list(grid["roads"]), list(grid["speeds_kmh"])
    written: list[Path] = []
    for baseline, summ in summaries(rows).items():
        for payload in grid["payloads_kg"]:
            grid_vals = np.full((len(roads), len(speeds)), np.nan)
            for (road, speed, p), s in summ.items():
                if p == payload and road in roads and speed in speeds:
                    grid_vals[roads.index(road), speeds.index(speed)] = \
                        (1.0 - float(s["median"])) * 100.0
            if np.all(np.isnan(grid_vals)):
                continue
            fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(speeds), 1.0 + 0.6 * len(roads)),
                                   dpi=80)
            lim = max(1.0, float(np.nanmax(np.abs(grid_vals))))
            im = ax.imshow(grid_vals, cmap="RdYlGn", vmin=-lim, vmax=lim, aspect="auto")
            for i in range(len(roads)):
                for j in range(len(speeds)):
                    if not np.isnan(grid_vals[i, j]):
                        ax.text(j, i, f"{grid_vals[i, j]:.1f}", ha="center", va="center",
                                fontsize=9)
            ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
            ax.set_yticks(range(len(roads)), roads)
            ax.set_xlabel("speed (km/h)")
            ax.set_ylabel("road")
            ax.set_title(f"4WICS vs {baseline}, driver RMS, payload {payload:g} kg\n"
                         "improvement %, median over seeds", fontsize=9)
            fig.colorbar(im, ax=ax, label="%")
            fig.tight_layout()
            path = out / f"heatmap_vs_{baseline}_payload_{payload:g}kg.png"
            fig.savefig(path)
            plt.close(fig)
            written.append(path)
    return written
