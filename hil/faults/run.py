"""Glue between ``fourwics hil --fault`` and the orchestrator: options in, summary out."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.faults.injector import write_plans
from hil.faults.schedule import ROGUE_LEAD_S, FaultSchedule
from hil.faults.spec import FaultSpec, load_scenario, parse_spec
from hil.harness.orchestrator import OrchestratorOptions
from hil.runtime.config import RunConfig

FAULTS_RUN_NAME = "faults_run.json"


def collect_specs(texts: Sequence[str], files: Sequence[str | Path] = ()) -> list[FaultSpec]:
    """Specs from ``--fault`` texts and scenario files (FaultSpecError on bad input)."""
    specs = [parse_spec(t) for t in texts]
    for f in files:
        specs.extend(load_scenario(f))
    return specs


def fault_options(specs: Sequence[FaultSpec], cfg: RunConfig,
                  base: OrchestratorOptions | None = None,
                  rogue_lead_s: float = ROGUE_LEAD_S) -> OrchestratorOptions:
    """Orchestrator options that inject ``specs`` into the run of (prepared) ``cfg``
    (rogue processes spawned ``rogue_lead_s`` before their start: Python start-up)."""
    from dataclasses import replace

    opts = base or OrchestratorOptions()
    for stale in Path(cfg.out_dir).glob("faults_*.json"):  # an earlier run's counts
        stale.unlink(missing_ok=True)
    if not specs:
        return opts
    node_bus = write_plans(specs, cfg.bus, cfg.topology, cfg.clock, Path(cfg.out_dir))
    return replace(opts, node_bus=tuple(sorted(node_bus.items())),
                   schedule=FaultSchedule(specs, cfg.bus, node_bus, rogue_lead_s))


def fault_summary(out_dir: Path, specs: Sequence[FaultSpec],
                  options: OrchestratorOptions) -> dict[str, Any]:
    """What the faults did: per-node injector counts and the schedule's events; written to
    ``OUT/faults_run.json``."""
    injectors: dict[str, Any] = {}
    for path in sorted(Path(out_dir).glob("faults_*.json")):
        if path.name == FAULTS_RUN_NAME:
            continue
        key = path.stem[len("faults_"):]  # NODE.PID
        try:
            injectors[key] = json.loads(path.read_text())
        except (OSError, ValueError):
            injectors[key] = None
    sched = options.schedule
    events = sched.events if isinstance(sched, FaultSchedule) else []
    data = {"specs": [s.to_dict() for s in specs], "injectors": injectors, "events": events}
    (Path(out_dir) / FAULTS_RUN_NAME).write_text(json.dumps(data, indent=1) + "\n")
    return data


def summary_lines(data: dict[str, Any]) -> list[str]:
    """Short lines for the terminal."""
    lines = []
    for node, rep in data["injectors"].items():
        for f in (rep or {}).get("faults", []):
            lines.append(f"  fault {f['spec']} on {node}: {f['injected']} frames injected "
                         f"of {f['matched']} matching")
    for e in data["events"]:
        lines.append(f"  fault event: {e['action']} {e['node']}")
    return lines
