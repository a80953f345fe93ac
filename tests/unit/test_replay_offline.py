"""``fourwics replay`` on ``fourwics sim --mcap`` logs: exact on an unchanged firmware,
the first differences and exit 1 after a calibration change, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_py.calibration import default_calibration_path
from hil.cli import main


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("replay")
    out = {}
    for controller in ("4wics", "centralized"):
        path = d / f"{controller}.mcap"
        assert main(["sim", "--scenario", "bump", "--controller", controller, "--duration",
                     "1.0", "--quiet", "--mcap", str(path)]) == 0
        out[controller] = path
    return out


@pytest.mark.parametrize("node", ["center", "local_fr", "local_rl"])
def test_unchanged_firmware_replays_exactly(logs: dict[str, Path], node: str,
                                            tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    assert main(["replay", str(logs["4wics"]), "--node", node, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["ok"] and doc["match_rate"] == 1.0 and doc["compared"] == 100
    assert doc["clock"] == "lockstep" and doc["differences"] == []


def test_centralized_replays_exactly(logs: dict[str, Path]) -> None:
    assert main(["replay", str(logs["centralized"]), "--node", "centralized"]) == 0


def test_a_calibration_change_is_found(logs: dict[str, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    cal = json.loads(default_calibration_path("4wics").read_text())
    cal["local"]["FR"]["comp_gain"] += 0.1  # another step (c) gain
    changed = tmp_path / "4wics-changed.json"
    changed.write_text(json.dumps(cal))
    out = tmp_path / "r.json"
    rc = main(["replay", str(logs["4wics"]), "--node", "local_fr", "--calibration",
               str(changed), "--json", str(out)])
    assert rc == 1
    doc = json.loads(out.read_text())
    assert not doc["ok"] and 0 < doc["match_rate"] < 1.0
    first = doc["differences"][0]
    assert first["message"] in ("LocalCmd_FR", "LocalReport_FR")
    assert first["logged"] != first["replayed"]
    assert "first differences" in capsys.readouterr().out
    # the other corners do not use the FR gains
    assert main(["replay", str(logs["4wics"]), "--node", "local_rl", "--calibration",
                 str(changed)]) == 0


def test_bad_input_is_one_line(logs: dict[str, Path], tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(logs["centralized"]), "--node", "center"]) == 2
    assert "centralized" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "none.mcap"), "--node", "center"]) == 2
    with pytest.raises(SystemExit):
        main(["replay", str(logs["4wics"]), "--node", "plant"])
