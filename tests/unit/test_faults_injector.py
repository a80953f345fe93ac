"""Fault SPEC grammar, the pure fault engine and the bus wrapper over python-can virtual."""

from __future__ import annotations

import time
import uuid

import can
import pytest

from firmware_py.comm.codec import Decoder, DecodeStatus, Encoder, example_signals, frame_id_of
from hil.can.bus import open_bus
from hil.faults.engine import FaultEngine
from hil.faults.injector import FaultInjectorBus, FaultPlan, set_road_start, write_plans
from hil.faults.spec import FaultSpecError, load_scenario, parse_spec

CMD = "LocalCmd_FR"
MS = 1_000_000


def _frames(n: int, name: str = CMD) -> list[can.Message]:
    enc = Encoder("LOCAL_FR")
    out = []
    for _ in range(n):
        fid, data = enc.encode(name, example_signals(name))
        out.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    return out


def _run(spec: str, n: int = 100, *, direction: str = "tx") -> tuple[FaultEngine, list]:
    eng = FaultEngine([parse_spec(spec)])
    out = []
    for k, m in enumerate(_frames(n)):
        out.extend(eng.on_frame(direction, m, k * 20 * MS))
    return eng, out


def test_parse_spec_names_units_and_defaults() -> None:
    s = parse_spec("drop:ids=LocalCmd_FR+0x81,pct=50,start=5,dur=2")
    assert s.kind == "drop" and s.ids == (0x80, 0x81) and s.pct == 50.0
    assert (s.start_s, s.dur_s, s.end_s) == (5.0, 2.0, 7.0)
    assert s.node == "local_fr" and s.direction == "tx"
    assert parse_spec("bitflip:ids=WheelSensor_FL").node == "plant"
    assert parse_spec("delay:ids=CenterTargetsZ,ms=80").delay_ms == 80.0
    assert parse_spec("unknown:hz=50").frame_id == 0x7F0
    assert parse_spec("babble").frame_id == 0
    assert parse_spec("kill:node=center,start=1,dur=2").node == "center"


@pytest.mark.parametrize(("text", "needle"), [
    ("explode:ids=LocalCmd_FR", "unknown kind"),
    ("drop:ids=NoSuchMsg", "unknown message 'NoSuchMsg'"),
    ("drop:ids=LocalCmd_FR,pct=150", "pct must be in [0, 100]"),
    ("drop:ids=LocalCmd_FR,start=-1", "start must be >= 0"),
    ("drop:pct=5", "needs ids="),
    ("drop:ids=LocalCmd_FR,ms=3", "unknown key 'ms' for drop"),
    ("drop:ids=LocalCmd_FR,pct", "not key=value"),
    ("kill:start=1", "kill needs node="),
    ("drop:ids=LocalCmd_FR,node=nobody", "unknown node"),
    ("bitflip:ids=LocalCmd_FR,bits=1.5", "bits must be an integer"),
])
def test_parse_spec_errors_are_one_line(text: str, needle: str) -> None:
    with pytest.raises(FaultSpecError) as err:
        parse_spec(text)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_scenario_files(tmp_path) -> None:
    txt = tmp_path / "s.txt"
    txt.write_text("# comment\ndrop:ids=LocalCmd_FR,pct=10  # tail\n\nkill:node=center\n")
    assert [s.kind for s in load_scenario(txt)] == ["drop", "kill"]
    js = tmp_path / "s.json"
    js.write_text('{"faults": ["duplicate:ids=LocalCmd_FL"]}')
    assert load_scenario(js)[0].ids == (0x81,)
    js.write_text('{"faults": 3}')
    with pytest.raises(FaultSpecError, match="expected"):
        load_scenario(js)


def test_drop_percentage_and_window() -> None:
    eng, out = _run("drop:ids=LocalCmd_FR,pct=50,seed=3", 1000)
    assert 400 < eng.report()[0]["injected"] < 600
    assert len(out) == 1000 - eng.report()[0]["injected"]
    # window: frames at 0..1.98 s; start=0.5, dur=0.5 drops exactly 25 frames (cycles 25..49)
    eng, out = _run("drop:ids=LocalCmd_FR,start=0.5,dur=0.5", 100)
    assert len(out) == 75 and eng.report()[0]["injected"] == 25


def test_other_ids_and_directions_pass() -> None:
    _, out = _run("drop:ids=LocalCmd_FL", 50)
    assert len(out) == 50
    _, out = _run("drop:ids=LocalCmd_FR,dir=rx", 50)  # tx frames are not touched
    assert len(out) == 50


def test_delay_duplicate_reorder() -> None:
    _, out = _run("delay:ids=LocalCmd_FR,ms=30", 10)
    assert [r for r, _ in out] == [k * 20 * MS + 30 * MS for k in range(10)]
    dec = Decoder()
    _, out = _run("duplicate:ids=LocalCmd_FR", 10)
    statuses = [dec.decode(m.arbitration_id, m.data).status for _, m in out]
    assert len(out) == 20 and statuses.count(DecodeStatus.REPEATED) == 10
    _, out = _run("reorder:ids=LocalCmd_FR", 10)
    counters = [m.data[1] & 0x0F for _, m in out]
    assert counters == [1, 0, 3, 2, 5, 4, 7, 6, 9, 8]


def test_bitflip_breaks_the_crc_and_replay_repeats_old_counters() -> None:
    dec = Decoder()
    _, out = _run("bitflip:ids=LocalCmd_FR,bits=1", 50)
    assert all(dec.decode(m.arbitration_id, m.data).status is DecodeStatus.BAD_CRC
               for _, m in out)
    dec = Decoder()
    eng, out = _run("replay:ids=LocalCmd_FR,age=0.1,start=0.5", 50)
    assert eng.report()[0]["injected"] == 25
    ctr = [m.data[1] & 0x0F for _, m in out]
    assert ctr[25:30] == [(k - 5) % 16 for k in range(25, 30)]  # frames of 5 cycles ago
    assert all(dec.decode(m.arbitration_id, m.data).ok for _, m in out[:25])


def test_wrong_dlc_and_unknown_ids() -> None:
    dec = Decoder()
    _, out = _run("dlc:ids=LocalCmd_FR", 5)
    assert all(len(m.data) == 11 for _, m in out)  # the DBC length minus one
    assert all(dec.decode(m.arbitration_id, m.data).status is DecodeStatus.BAD_DLC
               for _, m in out)
    eng = FaultEngine([parse_spec("unknown:hz=100,start=0,dur=1")])
    assert eng.generated(0) == []  # before the road starts: nothing
    eng.on_frame("tx", _frames(1)[0], 0)
    gen = [m for t in range(0, 2000 * MS, 10 * MS) for m in eng.generated(t)]
    assert len(gen) == 100 and {m.arbitration_id for m in gen} == {0x7F0}
    assert dec.decode(0x7F0, gen[0].data).status is DecodeStatus.UNKNOWN_ID


def test_lockstep_clock_counts_cycles_not_wall_time() -> None:
    eng = FaultEngine([parse_spec("drop:ids=LocalCmd_FR,start=0.2,dur=0.1")], lockstep=True)
    kept = [len(eng.on_frame("tx", m, k)) for k, m in enumerate(_frames(40))]  # 1 ns apart
    assert kept[:10] == [1] * 10 and kept[10:15] == [0] * 5 and kept[15:] == [1] * 25


def _bus_pair() -> tuple[can.BusABC, can.BusABC]:
    ch = f"faults-{uuid.uuid4().hex}"
    return can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)


def test_injector_bus_tx_faults_over_virtual(tmp_path) -> None:
    inner, peer = _bus_pair()
    eng = FaultEngine([parse_spec("drop:ids=LocalCmd_FR,pct=100,start=0,dur=100"),
                       parse_spec("delay:ids=LocalCmd_FL,ms=50")])
    stats = tmp_path / "faults_x.json"
    bus = FaultInjectorBus(bus=inner, engine=eng, stats_path=stats)
    try:
        enc = Encoder()
        for name in (CMD, "LocalCmd_FL"):
            fid, data = enc.encode(name, example_signals(name))
            bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        t0 = time.monotonic()
        got = peer.recv(1.0)
        assert got is not None and got.arbitration_id == frame_id_of("LocalCmd_FL")
        assert time.monotonic() - t0 > 0.03  # held ~50 ms
        assert peer.recv(0.1) is None  # the FR command was dropped
    finally:
        bus.shutdown()
        peer.shutdown()
    assert '"injected": 1' in stats.read_text()


def test_injector_bus_rx_faults_and_filters() -> None:
    inner, peer = _bus_pair()
    eng = FaultEngine([parse_spec("delay:ids=LocalCmd_FR,ms=40,dir=rx,node=plant")])
    bus = FaultInjectorBus(bus=inner, engine=eng)
    try:
        for m in _frames(3):
            peer.send(m)
        t0 = time.monotonic()
        got = [bus.recv(1.0) for _ in range(3)]
        assert all(m is not None for m in got)
        assert time.monotonic() - t0 >= 0.035
        assert bus.recv(0.05) is None
    finally:
        bus.shutdown()
        peer.shutdown()


def test_fault_bus_spec_wraps_the_named_nodes_bus(tmp_path) -> None:
    """A node with faults gets a fourwics_faults spec: a python-can interface that opens
    the run's bus with the node's filters, in the run's clock, and counts into the run."""
    ch = f"faults-{uuid.uuid4().hex}"
    specs = [parse_spec("drop:ids=LocalCmd_FR,pct=100")]
    plans = write_plans(specs, f"virtual:{ch}", "single", "lockstep", tmp_path)
    assert list(plans) == ["local_fr"]  # the DBC sender of LocalCmd_FR; no plan for others
    assert plans["local_fr"].startswith("fourwics_faults:")
    keep = [{"can_id": frame_id_of(CMD), "can_mask": 0x7FF}]
    bus = open_bus(plans["local_fr"], can_filters=keep)
    peer = can.Bus(interface="virtual", channel=ch)
    try:
        assert isinstance(bus, FaultInjectorBus) and bus.engine.clock.lockstep
        enc = Encoder()
        fid, data = enc.encode(CMD, example_signals(CMD))
        bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        assert peer.recv(0.1) is None  # dropped on its way out
        peer.send(can.Message(arbitration_id=frame_id_of("LocalCmd_FL"), data=bytes(8),
                              is_extended_id=False))
        peer.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        got = bus.recv(1.0)  # the node's receive filter holds on the wrapped bus
        assert got is not None and got.arbitration_id == fid
    finally:
        bus.shutdown()
        peer.shutdown()
    assert len(list(tmp_path.glob("faults_local_fr.*.json"))) == 1
    set_road_start(plans["local_fr"], 123)  # a restarted node keeps the run's time axis
    assert FaultPlan.load(tmp_path / "local_fr.faults.json").t0_ns == 123


def test_cli_bad_fault_spec_is_a_one_line_error(tmp_path, capsys) -> None:
    from hil.cli import main

    assert main(["hil", "--out", str(tmp_path / "o"), "--fault", "drop:ids=Nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fourwics hil: error: bad fault spec") and "\n" not in err
    assert not (tmp_path / "o").exists()  # nothing was started or written
    assert main(["faults"]) == 2
    assert main(["faults", "--fuzz", "0"]) == 2
