"""The configuration of one HIL run, shared by the orchestrator and every node process.

The orchestrator writes it as ``DIR/run_config.json``; each node reads it with
``fourwics node NAME --config DIR/run_config.json``. Built once, frozen; times in the
names' units.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from firmware_py.comm.keys import KeyFileError, development_keys, load_keys
from firmware_py.comm.secoc import KeyRing
from firmware_py.ecu.table import CONTROLLERS, NODE_NAMES, NODES, controller_nodes
from hil.runtime.affinity import parse_affinity
from plant_sim.roads import check_scenario

CLOCKS = ("realtime", "lockstep")
# DBC node names of each process (the plant hosts the four wheel ECUs and the body ECU)
DBC_NODES: dict[str, tuple[str, ...]] = {n.name: n.dbc_nodes for n in NODES}
# keys of older run configurations that no longer mean anything (ignored when read):
# target_wait_ms, a local's wait for its target, is the LET give-up instant now
RETIRED_KEYS = frozenset({"target_wait_ms"})
# said wherever a run on the public development keys reports itself
DEVELOPMENT_WARNING = "DEVELOPMENT KEYS (public: anyone can forge these frames)"
__all__ = ["CLOCKS", "CONTROLLERS", "DBC_NODES", "NODE_NAMES", "RunConfig",
           "controller_nodes"]


@dataclass(frozen=True)
class RunConfig:
    scenario: str = "c-road"
    controller: str = "4wics"
    speed_kmh: float | None = None  # None: the scenario's default
    duration_s: float = 60.0
    seed: int = 0
    clock: str = "realtime"
    bus: str = "auto"  # hil.can.bus.open_bus spec, the same for every node
    out_dir: str = "out"  # node internals (ready files, stats, logs)
    mcap_path: str = ""  # the logger's MCAP file; "" = OUT_DIR/run.mcap
    params_path: str | None = None  # None: the paper set
    calibration_4wics: str | None = None  # None: the shipped file
    calibration_centralized: str | None = None
    external: tuple[str, ...] = ()  # nodes run by an outside process or a real ECU
    lockstep_timeout_ms: float = 200.0  # wall time the plant waits for a cycle's commands
    startup_timeout_s: float = 30.0  # for every expected node's status frame
    realtime_priority: int = 50  # SCHED_FIFO priority where permitted (0: do not try)
    # realtime: the plant sends its frames at their slots (hil.can.schedule) or all at once
    schedule: str = "time-triggered"
    # single: one bus; split: chassis + 4 corner buses; auto (``fourwics hil``'s default,
    # resolved before the nodes start): split where the bus allows, single otherwise
    topology: str = "single"
    cpu_affinity: str = ""  # realtime: node -> CPUs (hil.runtime.affinity); "" no pinning
    keys_path: str | None = None  # SecOC key file (firmware_py.comm.keys); None: see below
    # True: the public development keys (only when asked for: --development-keys)
    development_keys: bool = False
    # the ECUs' non-volatile SecOC state (NODE.json each); None: volatile
    state_dir: str | None = None
    # the sensors' measurement noise (plant_sim.sensors, seeded by ``seed``); False: ideal
    sensor_noise: bool = True

    def __post_init__(self) -> None:
        check_scenario(self.scenario)
        controller_nodes(self.controller)
        if self.clock not in CLOCKS:
            raise ValueError(f"unknown clock {self.clock!r}; choose from {', '.join(CLOCKS)}")
        if self.schedule not in ("time-triggered", "burst"):
            raise ValueError(f"unknown schedule {self.schedule!r}; choose from "
                             "time-triggered, burst")
        parse_affinity(self.cpu_affinity)
        if self.topology not in ("auto", "single", "split"):
            raise ValueError(f"unknown topology {self.topology!r}; choose from auto, single, "
                             "split")
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.speed_kmh is not None and not self.speed_kmh > 0:
            raise ValueError(f"speed must be > 0 km/h, got {self.speed_kmh}")
        unknown = [n for n in self.external if n not in NODE_NAMES]
        if unknown:
            raise ValueError(f"unknown external node(s) {', '.join(unknown)}; nodes: "
                             f"{', '.join(NODE_NAMES)}")

    @property
    def controller_nodes(self) -> tuple[str, ...]:
        return controller_nodes(self.controller)

    def key_ring(self, nodes: tuple[str, ...] | None = None) -> KeyRing:
        """The SecOC keys of DBC ``nodes`` (all: None): the key file's, or the public
        development set when asked for; KeyFileError (one line) without either."""
        if self.development_keys:
            ring = development_keys()
            return ring if nodes is None else ring.for_nodes(nodes)
        if not self.keys_path:
            raise KeyFileError("the run has no key file (fourwics hil provisions one per "
                               "run; --keys FILE or --development-keys)")
        return load_keys(self.keys_path, nodes)

    @property
    def keys_label(self) -> str:
        """What protects the run's frames, for status lines and reports."""
        if self.development_keys:
            return DEVELOPMENT_WARNING
        return f"key file {self.keys_path}" if self.keys_path else "no keys"

    def state_path(self, process: str) -> Path | None:
        """The non-volatile SecOC state file of node process ``process`` (None: none)."""
        return None if self.state_dir is None else Path(self.state_dir) / f"{process}.json"

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        known = {f.name for f in fields(cls)}
        data = {k: v for k, v in data.items() if k not in RETIRED_KEYS}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown run configuration key(s): {', '.join(unknown)}")
        if "external" in data:
            data = {**data, "external": tuple(data["external"])}
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> RunConfig:
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except FileNotFoundError as exc:
            raise ValueError(f"run configuration not found: {path}") from exc
        except json.JSONDecodeError as exc:
            raise ValueError(f"run configuration {path} is not valid JSON: {exc}") from exc
