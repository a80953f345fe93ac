"""Node objects by name, as a node process builds them (also the orchestrator's pre-flight)."""

from __future__ import annotations

from typing import Any

from hil.runtime.config import NODE_NAMES, RunConfig


def build_node(name: str, cfg: RunConfig) -> Any:
    """The node object for ``name``; opens nothing (configuration errors raise ValueError)."""
    if name == "plant":
        from hil.nodes.plant import PlantNode
        return PlantNode(cfg)
    if name == "logger":
        from hil.nodes.logger import LoggerNode
        return LoggerNode(cfg)
    if name in NODE_NAMES:
        from hil.nodes.controller import ControllerNode
        return ControllerNode(cfg, name)
    raise ValueError(f"unknown node {name!r}; nodes: {', '.join(NODE_NAMES)}")
