"""The fault campaign: its plan, its onset rule, and a quick campaign end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_py.comm.codec import DecodeStatus
from hil.cli import main
from hil.faults.campaign import CASES, LogView, fault_onset, markdown, plan

ROW_KEYS = {"fault", "injected", "rejected", "time_to_safe_ms", "time_to_recover_ms",
            "max_travel_m", "frames_lost", "crashed_nodes", "pass", "mac_rejected",
            "limit_violations"}


def test_all_fourteen_fault_kinds_are_planned() -> None:
    assert len(CASES) == 14 and len({c.name for c in CASES}) == 14
    for quick in (True, False):
        runs = plan(CASES, quick=quick)
        assert sorted(pf.case.name for r in runs for pf in r.faults) == sorted(
            c.name for c in CASES)
        for r in runs:
            assert {pf.case.clock for pf in r.faults} == {r.clock}
            windows = sorted((pf.start_s, pf.start_s + 0.5) for pf in r.faults)
            assert all(a[1] <= b[0] for a, b in zip(windows, windows[1:], strict=False))
            assert r.duration_s > max(pf.start_s for pf in r.faults)
    quick_rt = next(r for r in plan(CASES, quick=True) if r.clock == "realtime")
    assert quick_rt.faults[-1].case.name == "kill_logger"  # nothing after the logger dies
    assert len(plan(CASES, quick=False)) == 14


def _view(frames: list[tuple[float, str, DecodeStatus]]) -> LogView:
    n = len(frames)
    return LogView([f[0] for f in frames], [f[1] for f in frames], [f[2] for f in frames],
                   [{}] * n, [0] * n, [0] * n, 0, [0] * n)


def test_onset_is_the_first_frame_the_fault_touched() -> None:
    case = next(c for c in CASES if c.name == "delay")
    ok = DecodeStatus.OK
    # commands every 20 ms up to 1.003 (one slipped past the nominal start), then a gap
    frames = [(0.903 + 0.02 * k, "LocalCmd_FR", ok) for k in range(6)]
    frames += [(1.2, "LocalCmd_FR", ok)]
    assert fault_onset(_view(frames), case, 1.0, 1.5) == pytest.approx(1.023)
    bad = [(0.983, "LocalCmd_FR", ok), (1.004, "LocalCmd_FR", DecodeStatus.BAD_CRC)]
    assert fault_onset(_view(bad), case, 1.0, 1.5) == pytest.approx(1.004)
    assert fault_onset(_view([]), case, 1.0, 1.5) == 1.0
    # a killed sender: its last frame came before the nominal start, nothing after
    dead = [(0.95, "LocalCmd_FR", ok), (0.966, "LocalCmd_FR", ok)]
    assert fault_onset(_view(dead), case, 1.029, 1.5) == pytest.approx(0.986)


def test_markdown_lists_failed_checks() -> None:
    row = {"fault": "spoof", "clock": "realtime", "injected": 25, "rejected": 2, "flagged": 0,
           "status_faults": 3, "time_to_safe_ms": None, "time_to_recover_ms": None,
           "max_travel_m": 0.12, "frames_lost": 0, "crashed_nodes": [], "pass": False,
           "spec": "spoof:ids=LocalCmd_FR", "checks": {"no_spoofed_command_applied": False,
                                                       "no_crash": True}}
    text = markdown({"quick": True, "passed": 0, "total": 1, "freshness_timeout_ms": 65.0,
                     "faults": [{**row, "mac_rejected": 24, "limit_violations": 1}]})
    assert "| spoof | realtime | 25 | 2 | 24 | 1 |" in text
    assert "no_spoofed_command_applied" in text
    assert "no_crash" not in text.split("| spoof")[1].split("\n")[0]


# Every fault's verdict, pinned: a fix and a regression both show here. All 14 pass
# (a case that may fail must be listed False here, with the reason, never skipped).
EXPECTED_PASS: dict[str, bool] = {c.name: True for c in CASES}


def check_rows(rows: dict[str, dict]) -> None:
    """The per-fault assertions shared by the udp and the SocketCAN (vcan) campaigns."""
    for name, r in rows.items():
        assert set(r) >= ROW_KEYS, r
        assert r["crashed_nodes"] == [], r  # only the killed node may die
        assert r["pass"] == all(r["checks"].values())
        failed = [k for k, v in r["checks"].items() if not v]
        assert r["pass"] is EXPECTED_PASS[name], f"{name}: failed checks {failed}: {r}"
        if r["time_to_safe_ms"] is not None:  # observed by the log or the plant, never inferred
            assert r["safe_evidence"] == "log or plant" and r["checks"]["safe_observed"], r
    for name in ("bitflip", "wrong_dlc"):
        if name in rows:
            r = rows[name]
            assert r["injected"] >= 20 and r["rejected"] >= r["injected"] * 0.8
            assert r["time_to_safe_ms"] is not None and r["time_to_safe_ms"] <= 60.0
    if "drop" in rows:
        assert rows["drop"]["time_to_safe_ms"] <= 60.0 and rows["drop"]["injected"] >= 20
    if "spoof" in rows:  # a sender without the key: every frame fails its MAC
        r = rows["spoof"]
        assert r["injected"] > 0 and r["spoofed_applied"] == 0
        assert r["mac_rejected"] >= r["injected"]
    if "kill_local" in rows:
        assert rows["kill_local"]["time_to_safe_ms"] <= 60.0


@pytest.mark.process
@pytest.mark.slow
def test_quick_campaign_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["faults", "--out", str(tmp_path), "--quick"])
    data = json.loads((tmp_path / "faults.json").read_text())
    rows = {r["fault"]: r for r in data["faults"]}
    assert set(rows) == {c.name for c in CASES}
    check_rows(rows)
    assert code == (0 if all(EXPECTED_PASS.values()) else 1)
    # lockstep frame faults: exact, cycle-quantised behaviour
    assert rows["duplicate"]["rejected"] >= 20  # every copy is a repeated counter (or late)
    assert rows["duplicate"]["status_faults"] > 0  # and shows in the Status fault bits
    assert rows["replay"]["mac_rejected"] >= rows["replay"]["injected"] > 0  # old FV
    assert rows["unknown_ids"]["rejected"] > 0
    assert rows["kill_center"]["time_to_safe_ms"] <= 60.0
    assert rows["kill_logger"]["log_tail_ms"] <= 100.0
    assert rows["kill_logger"]["checks"]["analyze_reads_log"]
    assert rows["babble"]["injected"] > 100 and rows["babble"]["rejected"] > 100
    assert all(r["max_travel_m"] < 0.1 for r in rows.values())
    md = (tmp_path / "faults.md").read_text()
    assert "| bitflip | lockstep |" in md and "MAC rejected" in md
    figs = list((tmp_path / "figures").glob("*.png"))
    assert len(figs) == 14
    assert "faults pass" in capsys.readouterr().out
