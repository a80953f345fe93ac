"""The ECU applications directly (no bus), stepped as a runner steps them on logical
execution time (a cycle's frames at its instant, the give-up instant with no frames):
pairing of a cycle's inputs, give-ups and their fallbacks, the local safety gate
(garbage, lost target, stale sensor, limits), the wheel command gate, the center's
reports and faults and the centralized cycle sets (centralized and centralized-preview).
Frames go through the real codec."""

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
            "AccZ_FR": acc, "AccZ_FL": acc, "AccZ_RR": acc, "AccZ_RL": acc,
            "CycleIndex": k % 16})

    def target_y(self, k: int, acc: float = 0.0) -> Decoded:
        return self.make("CENTER", "CenterTargetsY", {
            "AccY_FR": acc, "AccY_FL": acc, "AccY_RR": acc, "AccY_RL": acc,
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


# the locals' give-up instant with the shipped D_apply: one hop (1 ms) before it
GIVE_UP = load_calibration(default_calibration_path("4wics")).apply_delay_ns - MS


def cycle(f: Frames, k: int, acc: float = 0.0, wheel: str = "FR", target: bool = True,
          sensor: bool = True, sensor_acc: float = 0.0) -> list[Decoded]:
    """Cycle k's inputs of a local, in the order target Z, target Y, sensor."""
    out = [f.target(k, acc), f.target_y(k)] if target else []
    return out + ([f.sensor(k, sensor_acc, wheel)] if sensor else [])


def run_cycle(ecu: LocalEcu, frames: list[Decoded], k: int) -> list[Any]:
    """Step cycle k's frames at t_k, one by one, then the give-up instant."""
    tx = []
    for d in frames:
        tx += ecu.step([d], k * CYCLE)
    return tx + ecu.step([], k * CYCLE + ecu.give_up_ns)


def test_local_give_up_instant_comes_from_d_apply() -> None:
    assert LocalEcu("FR", cal4()).give_up_ns == GIVE_UP  # one hop before t_k + D_apply
    late = dataclasses.replace(cal4(), apply_delay_s=0.015)
    assert LocalEcu("FR", late).give_up_ns == 14 * MS
    with pytest.raises(ValueError, match="give_up_ns"):
        LocalEcu("FR", cal4(), give_up_ns=CYCLE)


def test_local_runs_as_soon_as_a_cycle_is_complete_in_any_order() -> None:
    def run(order: tuple[int, ...]) -> list[Any]:
        f = Frames()
        ecu = LocalEcu("RL", cal4())
        sent = []
        for k in range(10):
            frames = cycle(f, k, 0.3 * k, "RL", sensor_acc=0.1)
            for i in order:
                sent.append(ecu.step([frames[i]], k * CYCLE))
            assert ecu.step([], k * CYCLE + GIVE_UP) == []  # nothing left to give up
        return sent

    base = run((0, 1, 2))
    assert [len(tx) for tx in base] == [0, 0, 2] * 10  # report and command on the last
    for order in ((2, 1, 0), (1, 2, 0), (0, 2, 1)):
        got = run(order)
        assert [tx for tx in got if tx] == [tx for tx in base if tx]


def test_local_holds_a_missing_target_at_the_give_up_instant() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4())
    for k in range(2):
        run_cycle(ecu, cycle(f, k, 0.5), k)
    f.target(2, 9.0)  # cycle 2's Z is lost on the bus (its counter moves on)
    assert ecu.step([f.target_y(2)], 2 * CYCLE) == []
    assert ecu.step([f.sensor(2)], 2 * CYCLE) == [] and ecu.waiting
    assert ecu.deadline_ns() == 2 * CYCLE + GIVE_UP
    assert ecu.step([], 2 * CYCLE + GIVE_UP - 1) == []
    tx = ecu.step([], 2 * CYCLE + GIVE_UP)
    assert cmd_of(tx)["CycleIndex"] == 2 and cmd_of(tx)["Mode"] == Mode.ACTIVE
    assert ecu.take_misses() == [(2, "CenterTargetsZ")] and ecu.take_misses() == []
    assert ecu.given_up == 1 and not ecu.waiting


def test_local_gives_a_cycle_up_when_a_later_one_starts_and_ignores_its_late_inputs() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4())
    run_cycle(ecu, cycle(f, 0, 0.5), 0)
    assert ecu.step([f.sensor(1)], CYCLE) == []  # cycle 1: its targets are late
    tx = ecu.step([f.target(2, 0.5)], 2 * CYCLE)  # cycle 2 begins: 1 is given up first
    assert cmd_of(tx)["CycleIndex"] == 1
    assert ecu.step([f.target(1, 7.0), f.target_y(1)], CYCLE) == []  # too late: ignored
    assert ecu.health["CenterTargetsZ"].last_good_ns == 2 * CYCLE
    tx = ecu.step([f.target_y(2), f.sensor(2)], 2 * CYCLE)
    assert cmd_of(tx)["CycleIndex"] == 2
    assert sorted(ecu.take_misses()) == [(1, "CenterTargetsY"), (1, "CenterTargetsZ")]


def test_local_without_its_sensor_frame_sends_nothing() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4())
    run_cycle(ecu, cycle(f, 0, 0.5), 0)
    assert run_cycle(ecu, cycle(f, 1, 0.5, sensor=False), 1) == []  # the wheel holds
    assert ecu.take_misses() == [(1, "WheelSensor_FR")]


def test_local_lost_target_holds_then_decays_then_goes_passive() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4())
    for k in range(5):
        assert cmd_of(run_cycle(ecu, cycle(f, k, 1.0), k))["Mode"] == Mode.ACTIVE
    modes = []
    for k in range(5, 30):  # targets stop; stale 45 ms after the last one (80 ms): at 125
        modes.append(Mode(cmd_of(run_cycle(ecu, cycle(f, k, target=False), k))["Mode"]))
    assert modes[:3] == [Mode.ACTIVE, Mode.ACTIVE, Mode.HOLD]  # 40 ms after the first miss
    assert Mode.HOLD in modes and Mode.DECAY in modes and modes[-1] is Mode.PASSIVE
    order = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] is not m]
    assert order == [Mode.ACTIVE, Mode.HOLD, Mode.DECAY, Mode.PASSIVE]
    assert ecu.faults(29 * CYCLE) & 0x1  # target stale bit
    assert ecu.state is NodeState.SAFE
    # back: ACTIVE again, at once (the cycle is complete)
    assert cmd_of(run_cycle(ecu, cycle(f, 30, 1.0), 30))["Mode"] == Mode.ACTIVE


def test_local_garbage_and_stale_sensor() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4())
    for k in range(3):
        run_cycle(ecu, cycle(f, k, 1.0), k)
    enc = f.enc["WHEEL_FR"]
    fid, data = enc.encode("WheelSensor_FR", {"SprungAcc": 0.0, "UnsprungAcc": 0.0,
                                              "SuspDefl": 0.0, "SuspDeflRate": 0.0,
                                              "SprungAccY": 0.0, "CycleIndex": 4,
                                              "CycleCount": 4})
    bad = f.dec.decode(fid, bytes([data[0] ^ 0x55]) + data[1:])
    assert not bad.ok

    def bad_cycle(k: int) -> list[Any]:  # a bad frame comes at the runner's time
        tx = ecu.step([f.target(k, 1.0), f.target_y(k)], k * CYCLE)
        tx += ecu.step([bad], k * CYCLE + 3 * MS)
        return tx + ecu.step([], k * CYCLE + GIVE_UP)

    # one bad frame while the sensor message is still valid: the cycle sends nothing
    assert bad_cycle(4) == []
    # three in a row make the message invalid: PASSIVE zero force at the give-up
    assert bad_cycle(5) == []
    cmd = cmd_of(bad_cycle(6))
    assert cmd["Mode"] == Mode.PASSIVE and cmd["ForceCmd"] == 0.0 and cmd["CycleIndex"] == 6
    assert ecu.passive_commands == 1 and ecu.faults(6 * CYCLE) & 0x2  # sensor invalid
    assert ecu.state is NodeState.SAFE
    # a good frame again: back to work
    assert cmd_of(run_cycle(ecu, cycle(f, 7, 1.0), 7))["Mode"] == Mode.ACTIVE


def test_local_ecu_is_the_one_force_limiter() -> None:
    f = Frames()
    ecu = LocalEcu("FR", cal4(force_max_N=300.0, force_rate_max_N_s=7_500.0))
    last = 0.0
    forces = []
    limited = False
    for k in range(30):
        force = cmd_of(run_cycle(ecu, cycle(f, k, 15.0), k))["ForceCmd"]
        assert abs(force) <= 300.0 + 1e-9 and abs(force - last) <= 150.0 + 1e-9
        last = force
        forces.append(force)
        limited |= bool(ecu.faults(k * CYCLE) & 0x8)
    assert max(abs(x) for x in forces) == pytest.approx(300.0) and limited


def test_local_reset_restarts_identically() -> None:
    f1, f2 = Frames(), Frames()
    ecu = LocalEcu("FL", cal4())
    a = [run_cycle(ecu, cycle(f1, k, 0.2, "FL", sensor_acc=0.05 * k), k) for k in range(8)]
    ecu.reset()
    b = [run_cycle(ecu, cycle(f2, k, 0.2, "FL", sensor_acc=0.05 * k), k) for k in range(8)]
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
        ecu.own_sensor(f.sensor(k, wheel="RR"), k * CYCLE)  # its own frame, AliveCounter k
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
    ecu.own_sensor(f.sensor(9, wheel="RR"), 9 * CYCLE)  # its sixth frame: AliveCounter 5
    ecu.step([_cmd(f, 9, 300.0, sensor_counter=5)], 9 * CYCLE)
    assert ecu.force_N == 300.0
    ecu.own_sensor(f.sensor(10, wheel="RR"), 10 * CYCLE)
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
    ecu.own_sensor(f.sensor(0, wheel="RR"), 0)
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
    ecu.own_sensor(f.sensor(1, wheel="RR"), CYCLE)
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
                              "rejected": 2, "limited": 1, "spoofed_sensors": 0}
    # several frames in one step, an ignored message among them; a second bad frame
    other = f.make("LOCAL_RR", "LocalReport_RR", {"TargetCounter": 0, "ActualAccZ": 0.0,
                                                    "ActualAccY": 0.0, "TrackingError": 0.0,
                                                    "CycleIndex": 2})
    crc = Decoded("LocalCmd_RR", 0x82, DecodeStatus.BAD_CRC)
    ecu.own_sensor(f.sensor(2, wheel="RR"), 2 * CYCLE)
    tx = ecu.step([other, crc, _cmd(f, 2, 2500.0)], 2 * CYCLE)
    assert [n for n, _ in tx] == ["WheelStatus_RR"] and ecu.force_N == 2500.0
    st = tx[0][1]
    assert ecu.bad_commands == 3 and st["MacRejects"] == 2
    # both bad frames since the last WheelStatus, latched into this one
    assert st["Faults"] == int(WheelFault.CRC_ERROR | WheelFault.MAC_ERROR)
    # a skipped counter is accepted and flagged; a second clamp is counted; a rejected
    # command does not stop the frames after it in the same step
    for _ in range(2):
        f.enc["LOCAL_RR"].counters.advance("LocalCmd_RR")  # two commands lost
    ecu.own_sensor(f.sensor(3, wheel="RR"), 3 * CYCLE)
    tx = ecu.step([_cmd(f, 2, 0.0), _cmd(f, 3, -3000.0)], 3 * CYCLE)
    assert ecu.cmd_rejects == 3 and ecu.force_N == -1500.0 and ecu.limited == 2
    assert tx[0][1]["Faults"] == int(WheelFault.COMMAND_REJECTED | WheelFault.FORCE_SATURATED
                                     | WheelFault.COUNTER_ERROR)
    assert ecu.faults(3 * CYCLE) & WheelFault.COUNTER_ERROR
    assert ecu.faults(3 * CYCLE) & WheelFault.MAC_ERROR  # both within the Status period
    ecu.step([], 3 * CYCLE + 66 * MS)  # stale: zero force, once
    ecu.own_sensor(f.sensor(9, wheel="RR"), 9 * CYCLE)  # its fifth sensor frame: AliveCounter 4
    ecu.step([_cmd(f, 9, 100.0, sensor_counter=4)], 9 * CYCLE)
    ecu.step([], 9 * CYCLE + 66 * MS)
    assert ecu.timeouts == 2 and ecu.faults(9 * CYCLE + 66 * MS) & WheelFault.COMMAND_TIMEOUT
    ecu.reset()
    assert ecu.counters() == dict.fromkeys(ecu.counters(), 0) and ecu.force_N == 0.0
    assert ecu.faults(2 * CYCLE) == 0
    # the first command after a reset, AliveCounter 0, is answered with CmdCounter 0
    g = Frames()
    ecu.own_sensor(g.sensor(0, wheel="RR"), 0)
    assert ecu.step([_cmd(g, 0, 10.0)], MS)[0][1]["CmdCounter"] == 0


def test_a_bus_frame_with_the_wheels_own_sensor_id_is_counted_and_never_used() -> None:
    f = Frames()
    ecu = _wheel()
    ecu.own_sensor(f.sensor(0, wheel="RR"), 0)
    assert ecu.step([_cmd(f, 0, 500.0)], MS)[0][1]["SpoofedSensor"] == 0
    forged = f.sensor(1, wheel="RR")  # someone else sends under WHEEL_RR's sensor ID
    assert ecu.step([forged], CYCLE) == []
    assert ecu.spoofed_sensors == 1 and ecu.status(CYCLE)["SpoofedSensors"] == 1
    # it did not become the wheel's sensor state: a command answering it is rejected
    assert ecu.step([_cmd(f, 1, 900.0, sensor_counter=1)], CYCLE + MS) == []
    assert ecu.force_N == 500.0 and ecu.cmd_rejects == 1
    with pytest.raises(ValueError, match="not its own sensor frame"):
        ecu.own_sensor(_cmd(f, 1, 1.0), CYCLE)
    ecu.own_sensor(f.sensor(2, wheel="RR"), 2 * CYCLE)  # its own: AliveCounter 2
    st = ecu.step([_cmd(f, 2, 500.0, sensor_counter=2)], 2 * CYCLE + MS)[0][1]
    assert st["SpoofedSensor"] == 1  # reported in the next WheelStatus, then cleared
    ecu.own_sensor(f.sensor(3, wheel="RR"), 3 * CYCLE)
    assert ecu.step([_cmd(f, 3, 500.0, sensor_counter=3)], 3 * CYCLE + MS)[0][1][
        "SpoofedSensor"] == 0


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

    def preview(k: int) -> Decoded:
        return f.make("BODY", "BodyPreview", {"RoadZ_FR": 0.01, "RoadZ_FL": 0.0,
                                              "RoadY_FR": 0.0, "RoadY_FL": 0.0,
                                              "CycleIndex": k % 16, "CycleCount": k})

    def report(k: int, wheel: str) -> Decoded:
        return f.make(f"LOCAL_{wheel}", f"LocalReport_{wheel}", {
            "TargetCounter": 0, "ActualAccZ": 0.5, "ActualAccY": 0.0, "TrackingError": 0.0,
            "CycleIndex": k % 16})

    tx = ecu.step([preview(7)], 7 * CYCLE)
    assert [n for n, _ in tx] == ["CenterTargetsZ", "CenterTargetsY"]
    assert all(s["CycleIndex"] == 7 for _, s in tx)
    assert ecu.faults(7 * CYCLE) == 0b1111
    ecu.take_misses()
    ecu.step([report(7, "FL")], 7 * CYCLE)
    assert ecu.faults(7 * CYCLE) == 0b1101
    # cycle 8 takes the reports of cycle 7: FL's is there, the others are missing
    ecu.step([preview(8)], 8 * CYCLE)
    assert sorted(ecu.take_misses()) == [(7, f"LocalReport_{w}") for w in ("FR", "RL", "RR")]
    # a report of an older cycle is no report of the previous one
    ecu.step([report(7, "FR")], 7 * CYCLE)
    ecu.step([preview(9)], 9 * CYCLE)
    assert (8, "LocalReport_FR") in ecu.take_misses()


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
    assert ecu.step(cycle(1, skip="BodyImu2"), CYCLE) == []  # incomplete: it waits
    assert ecu.deadline_ns() == CYCLE + ecu.give_up_ns == CYCLE + cal.apply_delay_ns - MS
    assert ecu.step([], CYCLE + ecu.give_up_ns) == []  # given up: no command, the wheels hold
    assert ecu.take_misses() == [(1, "BodyImu2")] and ecu.incomplete_cycles == 1
    tx = ecu.step(cycle(2), 2 * CYCLE)
    assert [s["CycleIndex"] for _, s in tx] == [2] * 4
    assert ecu.step(cycle(3, skip="WheelSensor_RL"), 3 * CYCLE) == []
    assert len(ecu.step(cycle(4), 4 * CYCLE)) == 4  # cycle 4 gives 3 up, then runs
    assert ecu.incomplete_cycles == 2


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
    assert ecu.step([], CYCLE + ecu.give_up_ns) == []  # given up at its instant
    assert ecu.take_misses() == [(1, "BodyPreview")]
    assert len(ecu.step(cycle(2), 2 * CYCLE)) == 4 and ecu.incomplete_cycles == 1
    assert ecu.preview_ctrl.state.hist_right[-1] == pytest.approx(0.01, abs=3e-5)
    ecu.reset()
    assert ecu.cycles == 0 and ecu.preview_ctrl.state.rounds == 0
