"""The Foxglove layout only refers to panels it defines and to topics/signals the log has."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from firmware_py.comm import codec

LAYOUT = Path(__file__).resolve().parents[2] / "hil" / "foxglove_layout.json"


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_layout_panels_and_paths_exist() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    db = codec.get_database()
    plotted = set()
    for panel_id, cfg in panels.items():
        if panel_id.startswith("Plot!"):
            for path in cfg["paths"]:
                topic, signal = path["value"].rsplit(".", 1)
                name = topic.removeprefix("/can/")
                assert signal in {s.name for s in db.spec(name).message.signals}, path
                plotted.add(f"{name}.{signal}")
        elif panel_id.startswith("RawMessages!"):
            assert cfg["topicPath"] == "/can/raw"
    assert {"BodyImu1.AccZ", "LocalCmd_FR.ForceCmd", "LocalCmd_RL.ForceCmd"} <= plotted
