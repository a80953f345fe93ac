"""Targets that cannot pass on missing data: the log's coverage of the messages a run's
nodes send, the LET records, the observer of the nodes' misses, the byte comparison over
every complete cycle, and a mostly-fallback run is inconclusive."""

from __future__ import annotations

from typing import Any

import pytest

from firmware_py.comm.let import let_table
from hil.analysis.coverage import (
    OBSERVER_TOLERANCE_NS,
    complete_cycles,
    coverage,
    expected_messages,
    observe_misses,
)
from hil.analysis.let import compare_frames
from hil.reports.hil_run import evaluate_targets
from hil.runtime.config import DBC_NODES, RunConfig

T_NS = 20_000_000
D_NS = 7_000_000
TABLE = let_table(T_NS, D_NS)
MS = 1_000_000


def test_expected_messages_follow_the_nodes_that_ran() -> None:
    plant = expected_messages(TABLE, DBC_NODES["plant"])
    assert {"BodyImu1", "BodyPreview", "WheelSensor_FR"} <= set(plant)
    assert "LocalCmd_FR" not in plant and "CenterTargetsZ" not in plant
    # a wheel's status answers a command: none without a controller (passive)
    assert not any(m.startswith("WheelStatus") for m in plant)
    central = expected_messages(TABLE, [*DBC_NODES["plant"], *DBC_NODES["centralized"]])
    assert {"CentralCmd_FR", "WheelStatus_FR"} <= set(central)
    full = expected_messages(TABLE, [*DBC_NODES["plant"], *DBC_NODES["center"],
                                     *DBC_NODES["local_fr"]])
    assert {"CenterTargetsZ", "CenterTargetsY", "LocalCmd_FR", "LocalReport_FR"} <= set(full)
    assert "LocalCmd_FL" not in full and "CentralCmd_FR" not in full


def test_coverage_fails_below_99_percent_and_names_absent_messages() -> None:
    n = 301  # 300 complete cycles: 297 is 99 %
    by_cycle = {"BodyImu1": range(300), "LocalCmd_FR": range(297), "LocalCmd_FL": range(296)}
    got = coverage(by_cycle, ("BodyImu1", "LocalCmd_FR", "LocalCmd_FL", "LocalCmd_RR"), n,
                   {"sensor_to_command": {"FR": 300, "FL": 290}})
    assert got["complete_cycles"] == 300
    assert got["missing"] == ["LocalCmd_FL: in 296 of 300 complete cycles",
                              "LocalCmd_RR: in 0 of 300 complete cycles (absent from the log)",
                              "chain sensor_to_command FL: 290 of 300 cycles"]
    assert got["passed"] is False
    assert coverage(by_cycle, ("BodyImu1", "LocalCmd_FR"), n)["passed"] is True
    # a cycle outside the run (or the last, cut by its end) does not count
    assert coverage({"A": [-1, 300, 301]}, ("A",), n)["messages"]["A"]["cycles"] == 0
    # no complete cycle: nothing to pass on
    assert coverage({}, (), 1)["passed"] is False and complete_cycles(1) == 0


def _records(**misses: list[tuple[int, str]]) -> dict[str, Any]:
    return {node: {"node": node, "misses": [{"cycle": k, "frame": f, "lateness_ms": None}
                                            for k, f in m], "not_recorded": 0}
            for node, m in misses.items()}


def test_observer_agrees_with_honest_records() -> None:
    n = 11  # 10 complete cycles
    on_time = {k: 3 * MS for k in range(n)}
    late = {**on_time, 4: D_NS + 2 * MS}  # a late command, beyond the tolerance
    got = observe_misses(TABLE, {"LocalCmd_FR": late},
                         _records(WHEEL_FR=[(4, "LocalCmd_FR")]), ("LocalCmd_FR",), n)
    assert got["passed"] is True and got["checked"] == 10 and got["disagreements"] == 0
    # within the tolerance of the give-up instant either verdict is the receiver's
    edge = {**on_time, 4: D_NS + OBSERVER_TOLERANCE_NS // 2}
    for recs in (_records(WHEEL_FR=[(4, "LocalCmd_FR")]), _records(WHEEL_FR=[])):
        assert observe_misses(TABLE, {"LocalCmd_FR": edge}, recs, ("LocalCmd_FR",),
                              n)["passed"] is True


def test_observer_fails_where_log_and_records_disagree() -> None:
    n = 11
    on_time = {k: 3 * MS for k in range(n)}
    # a logger that dropped cycle 6's command, where the wheel recorded no miss
    dropped = {k: v for k, v in on_time.items() if k != 6}
    got = observe_misses(TABLE, {"LocalCmd_FR": dropped}, _records(WHEEL_FR=[]),
                         ("LocalCmd_FR",), n)
    assert got["passed"] is False and got["by_kind"]["absent_not_recorded"] == 1
    assert got["listed"][0] == {"node": "WHEEL_FR", "cycle": 6, "frame": "LocalCmd_FR",
                                "kind": "absent_not_recorded", "log_ms_after_instant": None,
                                "give_up_ms": 7.0}
    # a late frame the wheel says was in time
    late = {**on_time, 2: D_NS + 3 * MS}
    got = observe_misses(TABLE, {"LocalCmd_FR": late}, _records(WHEEL_FR=[]),
                         ("LocalCmd_FR",), n)
    assert got["by_kind"]["late_not_recorded"] == 1 and got["passed"] is False
    # a miss recorded for a frame the log saw well in time
    got = observe_misses(TABLE, {"LocalCmd_FR": on_time},
                         _records(WHEEL_FR=[(3, "LocalCmd_FR")]), ("LocalCmd_FR",), n)
    assert got["by_kind"]["in_time_but_recorded"] == 1 and got["passed"] is False
    # a truncated record list cannot show a miss absent: only the third kind is judged
    recs = _records(WHEEL_FR=[])
    recs["WHEEL_FR"]["not_recorded"] = 5
    assert observe_misses(TABLE, {"LocalCmd_FR": dropped}, recs, ("LocalCmd_FR",),
                          n)["passed"] is True


def test_observer_checks_every_receiver_of_every_input() -> None:
    n = 3
    arrivals = {m: {k: 1 * MS for k in range(n)} for m in TABLE.messages()}
    got = observe_misses(TABLE, arrivals, _records(LOCAL_FR=[], CENTER=[]),
                         TABLE.messages(), n)
    per_cycle = (len(TABLE.inputs["LOCAL_FR"] | TABLE.feedback["LOCAL_FR"])
                 + len(TABLE.inputs["CENTER"] | TABLE.feedback["CENTER"]))
    assert got["checked"] == per_cycle * complete_cycles(n) and got["passed"] is True
    assert observe_misses(TABLE, arrivals, {}, TABLE.messages(), n)["passed"] is False


def test_byte_comparison_needs_every_complete_cycle_on_both_sides() -> None:
    n = 5
    ref = {"LocalCmd_FR": {k: b"x" for k in range(n)}, "CenterTargetsZ":
           {k: b"z" for k in range(n)}}
    run = {m: dict(f) for m, f in ref.items()}
    assert compare_frames(run, ref, n)["identical"] is True
    cut = {m: {k: v for k, v in f.items() if k < n - 1} for m, f in run.items()}
    assert compare_frames(cut, ref, n)["identical"] is True  # the last cycle may be cut
    holed = {**run, "LocalCmd_FR": {k: v for k, v in run["LocalCmd_FR"].items() if k != 2}}
    got = compare_frames(holed, ref, n)
    assert got["compared"] == got["equal"] and got["identical"] is False
    assert got["one_sided"] == 1
    assert got["messages"]["LocalCmd_FR"]["one_sided_complete_cycles"] == 1
    # a cycle neither side has (a sender silent in both) is no difference, but counted
    both = {m: {k: v for k, v in f.items() if k != 3} for m, f in ref.items()}
    got = compare_frames(both, both, n)
    assert got["identical"] is True and got["absent_both"] == 2
    # without the cycle count only the common cycles count (the old check)
    assert compare_frames(holed, ref)["identical"] is True


def _good_report() -> dict[str, Any]:
    return {
        "messages": {"CenterTargetsZ": {"jitter_ms": {"p99": 0.1, "max": 1.5}}},
        "chains": {"sensor_to_command": {"FR": {"p99_us": 800.0}},
                   "command_to_applied": {"FR": {"p99_us": 300.0}}},
        "processes": {n: {"cpu_percent_run": 3.0} for n in
                      ("center", "local_fr", "local_fl", "local_rr", "local_rl")},
        "offline": {"max_abs_rms_difference_percent": 0.0},
        "schedule": {"total_misses": 0},
        "let": {"miss_count": 0, "explained": True, "missed_cycle_fraction": 0.0,
                "vs_offline": {"equal": 6, "compared": 6}},
        "coverage": {"passed": True, "missing": [],
                     "let_records": {"present": ["CENTER"], "missing": []},
                     "observer": {"passed": True, "checked": 10, "disagreements": 0}},
    }


RT = RunConfig(clock="realtime", duration_s=6.0)


def test_a_report_with_everything_measured_passes() -> None:
    t = evaluate_targets(_good_report(), RT)
    assert t["all_pass"] is True
    assert all(v["pass"] is True for v in t.values() if isinstance(v, dict)), t


def test_no_controller_messages_and_no_offline_comparison_fails() -> None:
    # what a run whose controllers all stayed silent gives with --no-offline
    report = {"messages": {}, "chains": {}, "processes": {}, "schedule": {"total_misses": 0},
              "let": {"miss_count": 0, "explained": None},
              "offline": {"skipped": True, "samples_compared": 0},
              "coverage": {"passed": False, "missing": ["LocalCmd_FR: in 0 of 299 complete "
                                                        "cycles (absent from the log)"],
                           "let_records": {"present": [], "missing": ["center: no LET record"]},
                           "observer": {"passed": False, "checked": 0}}}
    t = evaluate_targets(report, RT)
    assert t["all_pass"] is False
    for name in ("center_target_jitter_p99_ms", "sensor_to_command_p99_ms",
                 "controller_cpu_percent", "log_coverage", "let_records", "let_observer"):
        assert t[name]["pass"] is False, name
    assert t["center_target_jitter_p99_ms"]["note"] == "no data: CenterTargetsZ absent from the log"
    assert "LocalCmd_FR" in t["log_coverage"]["note"]
    # not asked for: the offline comparison does not apply, and says why
    assert t["offline_bytes"]["pass"] is None
    assert t["offline_bytes"]["note"] == "no offline comparison (--no-offline)"


@pytest.mark.parametrize("broken", ["silent_local", "missing_record", "dropping_logger",
                                    "no_cpu_figure", "no_schedule"])
def test_each_kind_of_missing_data_fails(broken: str) -> None:
    report = _good_report()
    cov = report["coverage"]
    if broken == "silent_local":
        cov.update(passed=False, missing=["LocalCmd_RL: in 0 of 299 complete cycles "
                                          "(absent from the log)"])
        name = "log_coverage"
    elif broken == "missing_record":
        cov["let_records"]["missing"] = ["local_rl: no LET record"]
        name = "let_records"
    elif broken == "dropping_logger":
        cov["observer"] = {"passed": False, "checked": 10, "disagreements": 1}
        name = "let_observer"
    elif broken == "no_cpu_figure":
        del report["processes"]["local_fl"]
        name = "controller_cpu_percent"
    else:
        report["schedule"] = {"total_misses": 0, "note": "no BodyPreview frames"}
        del report["schedule"]["total_misses"]
        name = "slot_misses"
    t = evaluate_targets(report, RT)
    assert t[name]["pass"] is False and t["all_pass"] is False, t[name]


def test_mostly_fallback_run_is_inconclusive() -> None:
    report = _good_report()
    report["let"].update(miss_count=9, missed_cycle_fraction=0.03)
    t = evaluate_targets(report, RT)
    assert t["offline_bytes"]["pass"] is False
    assert t["offline_bytes"]["verdict"] == "inconclusive"
    report["let"]["missed_cycle_fraction"] = 0.005
    assert evaluate_targets(report, RT)["offline_bytes"]["pass"] is True


def test_what_does_not_apply_is_named() -> None:
    passive = RunConfig(clock="lockstep", controller="passive", duration_s=6.0)
    report = _good_report()
    report["coverage"]["let_records"] = {"present": [], "missing": []}
    t = evaluate_targets(report, passive)
    for name in ("sensor_to_command_p99_ms", "let_records", "let_observer", "offline_bytes",
                 "controller_cpu_percent", "slot_misses"):
        assert t[name]["pass"] is None and t[name]["note"], name
    assert t["log_coverage"]["pass"] is True and t["all_pass"] is True


def test_observer_judges_the_inputs_a_record_names_and_no_absent_feedback() -> None:
    n = 11
    on_time = {k: 3 * MS for k in range(n)}
    # a local names its inputs: the wheel status (feedback, given up at 20 ms) is sent only
    # for an applied command, so its absence is not a disagreement; the targets' is
    rec = _records(LOCAL_FR=[])
    rec["LOCAL_FR"]["give_up_ms"] = {"CenterTargetsZ": 6.0, "WheelStatus_FR": 20.0}
    holed = {k: v for k, v in on_time.items() if k != 5}
    got = observe_misses(TABLE, {"CenterTargetsZ": on_time, "WheelStatus_FR": holed}, rec,
                         ("CenterTargetsZ", "WheelStatus_FR", "CenterTargetsY"), n)
    assert got["passed"] is True and got["checked"] == 2 * 10
    got = observe_misses(TABLE, {"CenterTargetsZ": holed, "WheelStatus_FR": on_time}, rec,
                         ("CenterTargetsZ", "WheelStatus_FR"), n)
    assert got["by_kind"]["absent_not_recorded"] == 1
    # a feedback frame later than the period's end that the record does not show fails
    late = {**on_time, 7: 20 * MS + 2 * MS}
    got = observe_misses(TABLE, {"WheelStatus_FR": late}, rec, ("WheelStatus_FR",), n)
    assert got["by_kind"]["late_not_recorded"] == 1
