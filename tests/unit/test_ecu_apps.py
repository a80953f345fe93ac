"""The ECU applications directly (no bus): pairing by CycleIndex, the local safety gate
(garbage, lost target, stale sensor, limits), the wheel command gate, center faults and
the centralized cycle sets. Frames go through the real codec."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from firmware_py.calibration import (
    Calibration,
    ForceLimits,
    default_calibration_path,
    load_calibration,
)
from firmware_py.comm.codec import (
    Decoded,
    Decoder,
    DecodeStatus,
    Encoder,
    Mode,
    NodeState,
    WheelFault,
)
from firmware_py.ecu import CenterEcu, CentralizedEcu, CentralizedPreviewEcu, LocalEcu, WheelEcu
from firmware_py.ecu.table import NODE_NAMES, build_ecu, calibration_kind, controller_nodes, node

MS = 1_000_000
CYCLE = 20 * MS


def cal4(**limits: float) -> Calibration:
    cal = load_calibration(default_calibration_path("4wics"))
    if limits:
        cal = dataclasses.replace(cal, limits=ForceLimits(**limits))
    return cal


class Frames:
    """Encode as the DBC sender would, decode as a receiver: real codec frames."""

    def __init__(self) -> None:
        self.enc: dict[str, Encoder] = {}
        self.dec = Decoder()

    def make(self, sender: str, message: str, signals: dict[str, Any]) -> Decoded:
        enc = self.enc.setdefault(sender, Encoder(sender))
        return self.dec.decode(*enc.encode(message, signals, strict=False))

    def sensor(self, k: int, acc: float = 0.0, wheel: str = "FR") -> Decoded:
        return self.make(f"WHEEL_{wheel}", f"WheelSensor_{wheel}", {
            "SprungAcc": acc, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
            "SprungAccY": 0.0, "CycleIndex": k % 16, "CycleCount": k})

    def target(self, k: int, acc: float = 0.0) -> Decoded:
        return self.make("CENTER", "CenterTargetsZ", {
            "AccZ_FR": acc, "AccZ_FL": 0.0, "AccZ_RR": 0.0, "AccZ_RL": 0.0,
            "CycleIndex": k % 16})


def cmd_of(tx: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    cmds = [s for n, s in tx if n.startswith("LocalCmd_")]
    assert len(cmds) == 1, tx
    return cmds[0]


def test_node_table_drives_the_process_sets() -> None:
    assert controller_nodes("4wics") == ("center", "local_fr", "local_fl", "local_rr",
                                         "local_rl")
    assert controller_nodes("centralized") == ("centralized",)
    assert controller_nodes("passive") == ()
    assert NODE_NAMES[0] == "plant" and "logger" in NODE_NAMES
    with pytest.raises(ValueError, match="unknown controller"):
        controller_nodes("lqr")


def test_local_pairs_sensor_and_target_by_cycle_index_across_a_lost_frame() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(), wait_ns=None)
    out = []
    for k in range(6):
        if k != 2:  # the target of cycle 2 is lost on the bus
            assert ecu.step([f.target(k, 0.5)], k * CYCLE) == []
        tx = ecu.step([f.sensor(k)], k * CYCLE)
        if k == 2:  # waits for its target; the next sensor frame releases it
            assert tx == [] and ecu.waiting
            continue
        out.append((k, tx))
    # cycle 2 ran when cycle 3's sensor frame came, with the latest (cycle 1) target
    k3 = dict(out)[3]
    assert [cmd_of(k3[:2])["CycleIndex"], cmd_of(k3[2:])["CycleIndex"]] == [2, 3]
    assert ecu.target_wait_timeouts == 1
    for k, tx in out:
        if k != 3:
            assert cmd_of(tx)["CycleIndex"] == k and cmd_of(tx)["Mode"] == Mode.ACTIVE


def test_local_target_first_or_sensor_first_gives_the_same_command() -> None:
    def run(target_first: bool) -> list[Any]:
        f = Frames()
        ecu = LocalEcu("RL", cal4(), wait_ns=None)
        sent = []
        for k in range(10):
            frames = [f.target(k, 0.3 * k), f.sensor(k, 0.1, "RL")]
            if not target_first:
                frames.reverse()
            sent += ecu.step(frames, k * CYCLE)
        return sent

    assert run(True) == run(False)


def test_local_timed_wait_runs_with_the_latest_target_at_its_deadline() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(), wait_ns=4 * MS)
    ecu.step([f.target(0), f.sensor(0)], 0)
    assert ecu.step([f.sensor(1)], CYCLE) == [] and ecu.deadline_ns() == CYCLE + 4 * MS
    assert ecu.step([], CYCLE + 3 * MS) == []
    tx = ecu.step([], CYCLE + 4 * MS)
    assert cmd_of(tx)["CycleIndex"] == 1 and ecu.misses_in_row == 1
    for k in range(2, 4):  # two more misses: then it stops waiting (center gone)
        ecu.step([f.sensor(k)], k * CYCLE)
        ecu.step([], k * CYCLE + 5 * MS)
    assert ecu.misses_in_row == 3
    assert cmd_of(ecu.step([f.sensor(4)], 4 * CYCLE))["CycleIndex"] == 4  # at once


def test_local_lost_target_holds_then_decays_then_goes_passive() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(), wait_ns=0)
    for k in range(5):
        ecu.step([f.target(k, 1.0)], k * CYCLE)
        cmd = cmd_of(ecu.step([f.sensor(k)], k * CYCLE))
        assert cmd["Mode"] == Mode.ACTIVE
    modes = []
    for k in range(5, 30):  # targets stop; stale 45 ms after the last one: at 60 ms
        modes.append(Mode(cmd_of(ecu.step([f.sensor(k)], k * CYCLE))["Mode"]))
    assert modes[:3] == [Mode.ACTIVE, Mode.ACTIVE, Mode.HOLD]  # 40 ms after the first miss
    assert Mode.HOLD in modes and Mode.DECAY in modes and modes[-1] is Mode.PASSIVE
    order = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] is not m]
    assert order == [Mode.ACTIVE, Mode.HOLD, Mode.DECAY, Mode.PASSIVE]
    assert ecu.faults(29 * CYCLE) & 0x1  # target stale bit
    assert ecu.state is NodeState.SAFE
    ecu.step([f.target(30, 1.0)], 30 * CYCLE)  # back: ACTIVE again
    assert cmd_of(ecu.step([f.sensor(30)], 30 * CYCLE))["Mode"] == Mode.ACTIVE


def test_local_garbage_and_stale_sensor() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(), wait_ns=0)
    for k in range(3):
        ecu.step([f.target(k, 1.0), f.sensor(k)], k * CYCLE)
    enc = f.enc["WHEEL_FR"]
    fid, data = enc.encode("WheelSensor_FR", {"SprungAcc": 0.0, "UnsprungAcc": 0.0,
                                              "SuspDefl": 0.0, "SuspDeflRate": 0.0,
                                              "SprungAccY": 0.0, "CycleIndex": 4,
                                              "CycleCount": 4})
    bad = f.dec.decode(fid, bytes([data[0] ^ 0x55]) + data[1:])
    assert not bad.ok
    # one bad frame while the sensor message is still valid: the cycle is skipped
    assert ecu.step([bad], 4 * CYCLE) == []
    # three in a row make the message invalid: PASSIVE zero force at once
    ecu.step([bad], 5 * CYCLE)
    cmd = cmd_of(ecu.step([bad], 6 * CYCLE))
    assert cmd["Mode"] == Mode.PASSIVE and cmd["ForceCmd"] == 0.0
    assert ecu.passive_commands == 1 and ecu.faults(6 * CYCLE) & 0x2  # sensor invalid
    assert ecu.state is NodeState.SAFE
    # a good frame again: back to work (target stale by now: HOLD keeps the last one)
    ecu.step([f.target(7, 1.0)], 7 * CYCLE)
    assert cmd_of(ecu.step([f.sensor(7)], 7 * CYCLE))["Mode"] == Mode.ACTIVE


def test_local_ecu_is_the_one_force_limiter() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(force_max_N=800.0, force_rate_max_N_s=15_000.0), wait_ns=0)
    last = 0.0
    forces = []
    limited = False
    for k in range(30):
        tx = ecu.step([f.target(k, 15.0), f.sensor(k)], k * CYCLE)
        force = cmd_of(tx)["ForceCmd"]
        assert abs(force) <= 800.0 + 1e-9 and abs(force - last) <= 300.0 + 1e-9
        last = force
        forces.append(force)
        limited |= bool(ecu.faults(k * CYCLE) & 0x8)
    assert max(abs(x) for x in forces) == pytest.approx(800.0) and limited


def test_local_reset_restarts_identically() -> None:
    f1, f2 = Frames(), Frames()
    ecu = LocalEcu("FL", cal4(), wait_ns=0)
    a = [ecu.step([f1.target(k, 0.2), f1.sensor(k, 0.05 * k, "FL")], k * CYCLE)
         for k in range(8)]
    ecu.reset()
    b = [ecu.step([f2.target(k, 0.2), f2.sensor(k, 0.05 * k, "FL")], k * CYCLE)
         for k in range(8)]
    assert a == b


def _cmd(f: Frames, k: int, force: float, mode: Mode = Mode.ACTIVE,
         sensor_counter: int | None = None) -> Decoded:
    return f.make("LOCAL_RR", "LocalCmd_RR", {"ForceCmd": force, "TargetCounter": 0,
                                               "SensorCounter": k % 16 if sensor_counter is None
                                               else sensor_counter, "Mode": int(mode),
                                               "CycleIndex": k % 16})


def _wheel(controller: str = "4wics") -> WheelEcu:
    return WheelEcu("RR", controller, cal4().limits, CYCLE)


def test_wheel_applies_commands_answering_its_sensor_frames_and_drops_to_zero_when_stale(
        ) -> None:
    f = Frames()
    ecu = _wheel()
    for k in range(5):
        ecu.step([f.sensor(k, wheel="RR")], k * CYCLE)  # its own frame, AliveCounter k
        tx = ecu.step([_cmd(f, k, 800.0)], k * CYCLE + MS)
        assert tx[0][0] == "WheelStatus_RR" and tx[0][1]["CycleIndex"] == k
        assert tx[0][1]["AppliedForce"] == pytest.approx(800.0)
    last = 4 * CYCLE + MS
    assert ecu.stale_at_ns() == last + 65 * MS + 1
    ecu.step([], last + 65 * MS)
    assert ecu.force_N == pytest.approx(800.0)
    ecu.step([], last + 65 * MS + 1)
    assert ecu.force_N == 0.0 and ecu.faults(last + 66 * MS) & WheelFault.COMMAND_TIMEOUT
    assert ecu.timeouts == 1
    ecu.step([f.sensor(9, wheel="RR")], 9 * CYCLE)  # its sixth frame: AliveCounter 5
    ecu.step([_cmd(f, 9, 300.0, sensor_counter=5)], 9 * CYCLE)
    assert ecu.force_N == 300.0
    ecu.step([f.sensor(10, wheel="RR")], 10 * CYCLE)
    ecu.step([_cmd(f, 10, 300.0, Mode.PASSIVE, sensor_counter=6)], 10 * CYCLE)
    assert ecu.force_N == 0.0 and ecu.applied == 7
    passive = WheelEcu("RR", "passive")
    assert passive.step([_cmd(f, 10, 300.0)], 0) == [] and passive.stale_at_ns() is None
    # the command message comes from the node table: who transmits in that configuration
    assert WheelEcu("FL", "centralized", cal4().limits).cmd_msg == "CentralCmd_FL"
    with pytest.raises(ValueError, match="unknown controller"):
        WheelEcu("FL", "lqr")
    with pytest.raises(ValueError, match="WHEEL_FL under '4wics' needs the calibration's "
                                         "actuator limits"):
        WheelEcu("FL", "4wics")
    with pytest.raises(ValueError, match="unknown wheel 'XX'; wheels: FR, FL, RR, RL"):
        WheelEcu("XX", "4wics", cal4().limits)


def test_wheel_rejects_and_clamps_independently_of_the_sender_and_reports_it() -> None:
    f = Frames()
    ecu = _wheel()
    assert ecu.dbc_node == "WHEEL_RR" and ecu.state is NodeState.RUNNING
    assert ecu.faults(0) == 0 and ecu.counters()["applied"] == 0
    ecu.step([f.sensor(0, wheel="RR")], 0)
    assert ecu.step([_cmd(f, 0, 900.0, sensor_counter=3)], MS) == []  # not its frame
    assert ecu.step([_cmd(f, 1, 900.0)], MS) == []  # a later cycle than it measured
    assert ecu.force_N == 0.0 and ecu.cmd_rejects == 2
    assert ecu.faults(MS) & WheelFault.COMMAND_REJECTED
    tx = ecu.step([_cmd(f, 0, 4321.0)], 2 * MS)  # the calibrated limit is 3000 N
    assert ecu.force_N == 3000.0 and ecu.limited == 1
    assert ecu.faults(2 * MS) == int(WheelFault.COMMAND_REJECTED | WheelFault.FORCE_SATURATED)
    st = tx[0][1]
    assert st["Faults"] == int(WheelFault.COMMAND_REJECTED | WheelFault.FORCE_SATURATED)
    assert st["CmdCounter"] == 2  # the AliveCounter of the applied command (its third)
    assert st["AppliedForce"] == 3000.0 and st["CmdRejects"] == 2 and st["LimitedCmds"] == 1
    assert st["Faults"] & WheelFault.COMMAND_REJECTED and st["Faults"] & WheelFault.FORCE_SATURATED
    ecu.step([f.sensor(1, wheel="RR")], CYCLE)
    st = ecu.step([_cmd(f, 1, 3000.0)], CYCLE + MS)[0][1]
    assert not st["Faults"] & (WheelFault.COMMAND_REJECTED | WheelFault.FORCE_SATURATED)
    # the Status frame keeps an event bit for one Status period (500 ms)
    assert ecu.faults(CYCLE + 400 * MS) & WheelFault.FORCE_SATURATED
    assert not ecu.faults(3 * MS + 501 * MS) & WheelFault.FORCE_SATURATED
    bad = Decoded("LocalCmd_RR", 0x82, DecodeStatus.BAD_MAC)
    ecu.step([bad, bad], CYCLE + 2 * MS)
    # an event 1 s into the run shows in Status for exactly one Status period
    assert ecu.faults(CYCLE + 2 * MS + 500 * MS) & WheelFault.MAC_ERROR
    assert not ecu.faults(CYCLE + 2 * MS + 500 * MS + 1) & WheelFault.MAC_ERROR
    assert ecu.mac_rejects == 2 and ecu.force_N == 3000.0  # a rejected frame changes nothing
    assert ecu.faults(CYCLE + 3 * MS) & WheelFault.MAC_ERROR
    assert ecu.counters() == {"applied": 2, "bad": 2, "timeouts": 0, "mac_rejected": 2,
                              "rejected": 2, "limited": 1}
    # several frames in one step, an ignored message among them; a second bad frame
    other = f.make("LOCAL_RR", "LocalReport_RR", {"TargetCounter": 0, "ActualAccZ": 0.0,
                                                    "ActualAccY": 0.0, "TrackingError": 0.0,
                                                    "CycleIndex": 2})
    crc = Decoded("LocalCmd_RR", 0x82, DecodeStatus.BAD_CRC)
    tx = ecu.step([other, crc, f.sensor(2, wheel="RR"), _cmd(f, 2, 2500.0)], 2 * CYCLE)
    assert [n for n, _ in tx] == ["WheelStatus_RR"] and ecu.force_N == 2500.0
    st = tx[0][1]
    assert ecu.bad_commands == 3 and st["MacRejects"] == 2
    # both bad frames since the last WheelStatus, latched into this one
    assert st["Faults"] == int(WheelFault.CRC_ERROR | WheelFault.MAC_ERROR)
    # a skipped counter is accepted and flagged; a second clamp is counted; a rejected
    # command does not stop the frames after it in the same step
    for _ in range(2):
        f.enc["LOCAL_RR"].counters.advance("LocalCmd_RR")  # two commands lost
    ecu.step([f.sensor(3, wheel="RR")], 3 * CYCLE)
    tx = ecu.step([_cmd(f, 2, 0.0), _cmd(f, 3, -3000.0)], 3 * CYCLE)
    assert ecu.cmd_rejects == 3 and ecu.force_N == -1500.0 and ecu.limited == 2
    assert tx[0][1]["Faults"] == int(WheelFault.COMMAND_REJECTED | WheelFault.FORCE_SATURATED
                                     | WheelFault.COUNTER_ERROR)
    assert ecu.faults(3 * CYCLE) & WheelFault.COUNTER_ERROR
    assert ecu.faults(3 * CYCLE) & WheelFault.MAC_ERROR  # both within the Status period
    ecu.step([], 3 * CYCLE + 66 * MS)  # stale: zero force, once
    ecu.step([f.sensor(9, wheel="RR")], 9 * CYCLE)  # its fifth sensor frame: AliveCounter 4
    ecu.step([_cmd(f, 9, 100.0, sensor_counter=4)], 9 * CYCLE)
    ecu.step([], 9 * CYCLE + 66 * MS)
    assert ecu.timeouts == 2 and ecu.faults(9 * CYCLE + 66 * MS) & WheelFault.COMMAND_TIMEOUT
    ecu.reset()
    assert ecu.counters() == dict.fromkeys(ecu.counters(), 0) and ecu.force_N == 0.0
    assert ecu.faults(2 * CYCLE) == 0
    # the first command after a reset, AliveCounter 0, is answered with CmdCounter 0
    g = Frames()
    ecu.step([g.sensor(0, wheel="RR")], 0)
    assert ecu.step([_cmd(g, 0, 10.0)], MS)[0][1]["CmdCounter"] == 0


def test_wheel_refuses_a_configuration_with_two_commands(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    import firmware_py.ecu.wheel as wheel

    monkeypatch.setattr(wheel, "transmitting_dbc_nodes",
                        lambda c: frozenset({"LOCAL_FR", "CENTRAL"}))
    with pytest.raises(ValueError, match=r"WHEEL_FR receives several commands in '4wics': "
                                         r"\['CentralCmd_FR', 'LocalCmd_FR'\]"):
        wheel.command_message("FR", "4wics")


def test_center_targets_carry_the_preview_cycle_and_faults_name_missing_reports() -> None:
    f = Frames()
    ecu = CenterEcu(cal4(), 60 / 3.6)
    pv = f.make("BODY", "BodyPreview", {"RoadZ_FR": 0.01, "RoadZ_FL": 0.0, "RoadY_FR": 0.0,
                                        "RoadY_FL": 0.0, "CycleIndex": 7, "CycleCount": 7})
    tx = ecu.step([pv], 0)
    assert [n for n, _ in tx] == ["CenterTargetsZ", "CenterTargetsY"]
    assert all(s["CycleIndex"] == 7 for _, s in tx)
    assert ecu.faults(0) == 0b1111
    rep = f.make("LOCAL_FL", "LocalReport_FL", {"TargetCounter": 0, "ActualAccZ": 0.0,
                                                "ActualAccY": 0.0, "TrackingError": 0.0,
                                                "CycleIndex": 7})
    ecu.step([rep], 0)
    assert ecu.faults(0) == 0b1101


def test_centralized_runs_on_a_complete_cycle_set_only() -> None:
    f = Frames()
    cal = load_calibration(default_calibration_path("centralized"))
    ecu = CentralizedEcu(cal)

    def cycle(k: int, skip: str = "") -> list[Decoded]:
        frames = [f.sensor(k, 0.1, w) for w in ("FR", "FL", "RR", "RL")]
        frames.append(f.make("BODY", "BodyImu1", {"AccZ": 0.1, "AccY": 0.0, "DriverAccZ": 0.1,
                                                  "CycleIndex": k % 16}))
        frames.append(f.make("BODY", "BodyImu2", {"PitchAcc": 0.0, "RollAcc": 0.0,
                                                  "YawAcc": 0.0, "CycleIndex": k % 16}))
        return [d for d in frames if d.name != skip]

    assert len(ecu.step(cycle(0), 0)) == 4
    assert ecu.step(cycle(1, skip="BodyImu2"), CYCLE) == []  # incomplete
    tx = ecu.step(cycle(2), 2 * CYCLE)
    assert [s["CycleIndex"] for _, s in tx] == [2] * 4 and ecu.incomplete_cycles == 1


def test_centralized_preview_needs_the_preview_in_its_cycle_set() -> None:
    cal = load_calibration(default_calibration_path("centralized-preview"))
    V = 60.0 / 3.6
    assert calibration_kind("centralized-preview") == "centralized-preview"
    assert controller_nodes("centralized-preview") == ("centralized_preview",)
    ecu = build_ecu(node("centralized_preview"), cal, V, controller="centralized-preview")
    assert isinstance(ecu, CentralizedPreviewEcu) and ecu.dbc_node == "CENTRAL"
    with pytest.raises(ValueError, match="centralized-preview"):
        CentralizedPreviewEcu(load_calibration(default_calibration_path("centralized")), V)
    f = Frames()

    def cycle(k: int, skip: str = "") -> list[Decoded]:
        frames = [f.sensor(k, 0.1, w) for w in ("FR", "FL", "RR", "RL")]
        frames.append(f.make("BODY", "BodyImu1", {"AccZ": 0.1, "AccY": 0.0, "DriverAccZ": 0.1,
                                                  "CycleIndex": k % 16}))
        frames.append(f.make("BODY", "BodyImu2", {"PitchAcc": 0.0, "RollAcc": 0.0,
                                                  "YawAcc": 0.0, "CycleIndex": k % 16}))
        frames.append(f.make("BODY", "BodyPreview", {"RoadZ_FR": 0.01, "RoadZ_FL": 0.0,
                                                     "RoadY_FR": 0.0, "RoadY_FL": 0.0,
                                                     "CycleIndex": k % 16, "CycleCount": k}))
        return [d for d in frames if d.name != skip]

    tx = ecu.step(cycle(0), 0)
    assert [n for n, _ in tx] == [f"CentralCmd_{w}" for w in ("FR", "FL", "RR", "RL")]
    assert ecu.step(cycle(1, skip="BodyPreview"), CYCLE) == []  # incomplete without it
    assert len(ecu.step(cycle(2), 2 * CYCLE)) == 4 and ecu.incomplete_cycles == 1
    assert ecu.preview_ctrl.state.hist_right[-1] == pytest.approx(0.01, abs=3e-5)
    ecu.reset()
    assert ecu.cycles == 0 and ecu.preview_ctrl.state.rounds == 0
