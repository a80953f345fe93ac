"""The frozen frame-level golden vectors (``tests/golden/NODE.jsonl``, made by
``fourwics firmware golden``): CPython's frame-level ECU reproduces every line byte for
byte, and the files cover what the issue lists (every mode, lost and repeated frames,
bad CRC, bad MAC, out-of-range values, counter wraps and a sender restart)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from firmware_py.comm.codec import Decoded, Decoder, DecodeStatus, get_database
from firmware_py.comm.keys import development_keys
from firmware_py.ecu.frames import build_frame_ecu
from hil.sim.golden import GOLDEN_DIR, GOLDEN_NODES, configuration, read_golden, replay

MAC_CHECKERS = ("local_fr", "local_fl", "local_rr", "local_rl", "wheel_fr")


def _path(node: str) -> Path:
    return GOLDEN_DIR / f"{node}.jsonl"


@pytest.mark.parametrize("node", GOLDEN_NODES)
def test_cpython_reproduces_the_golden_file(node: str) -> None:
    # frozen vectors: the public development keys, asked for by name
    ecu = build_frame_ecu(node, development_keys(), controller=configuration(node))
    statuses: Counter[DecodeStatus] = Counter()
    decode = ecu.decoder.decode

    def counted(frame_id: int, data: bytes | bytearray) -> Decoded:
        d = decode(frame_id, data)
        statuses[d.status] += 1
        return d

    ecu.decoder.decode = counted  # type: ignore[method-assign]
    n, bad = replay(ecu, _path(node))
    assert n >= 2000
    assert bad == [], f"{node}: {len(bad)} lines differ, first {bad[:5]}"
    want = {DecodeStatus.OK, DecodeStatus.SKIPPED, DecodeStatus.BAD_CRC,
            DecodeStatus.REPEATED, DecodeStatus.OUT_OF_RANGE}
    if node in MAC_CHECKERS:
        want.add(DecodeStatus.BAD_MAC)
    if node == "wheel_fr":  # its own sensor frames go out: repeated ones never come in
        want.discard(DecodeStatus.REPEATED)
        # its own ID from someone else: counted and reported in WheelStatus and Status
        dec = Decoder()
        seen = {(dec.decode(fid, data).name, sig)
                for _t, _i, outs, _tx in read_golden(_path(node)) for fid, data in outs
                for sig in ("SpoofedSensor", "SpoofedSensors")
                if dec.decode(fid, data).signals.get(sig)}
        assert seen == {("WheelStatus_FR", "SpoofedSensor"), ("Status_WHEEL_FR", "SpoofedSensors")}
    assert want <= set(statuses), f"{node}: {statuses}"


def test_a_changed_output_byte_is_seen() -> None:
    steps = list(read_golden(_path("local_fr")))
    ecu = build_frame_ecu("local_fr", development_keys())
    t_ns, inputs, outputs, _tx = steps[0]
    fid, data = outputs[0]
    assert ecu.step(inputs, t_ns) != [(fid, bytes((data[0] ^ 1,)) + data[1:]), *outputs[1:]]


@pytest.mark.parametrize("node", ("local_fr", "wheel_fr"))
def test_every_mode_and_counter_wraps(node: str) -> None:
    db = get_database()
    cmd = db.spec("LocalCmd_FR").frame_id
    dec = Decoder()
    modes: Counter[int] = Counter()
    counters: list[int] = []
    times = []
    for t_ns, inputs, outputs, _tx in read_golden(_path(node)):
        times.append(t_ns)
        frames = outputs if node == "local_fr" else inputs
        for fid, data in frames:
            if fid == cmd:
                d = dec.decode(fid, data)
                if d.signals:
                    modes[int(d.signals["Mode"])] += 1
                    counters.append(int(d.signals["AliveCounter"]))
    assert set(modes) == {0, 1, 2, 3}  # ACTIVE, HOLD, DECAY, PASSIVE
    assert any(a == 15 and b == 0 for a, b in zip(counters, counters[1:], strict=False))
    assert times == sorted(times) and len(set(times)) == len(times)


def test_sensor_restart_is_in_the_inputs() -> None:
    sensor = get_database().spec("WheelSensor_FR").frame_id
    dec = Decoder()
    counts = [int(dec.decode(fid, data).signals["CycleCount"])
              for _t, inputs, _o, _tx in read_golden(_path("local_fr"))
              for fid, data in inputs if fid == sensor and dec.decode(fid, data).signals]
    assert any(b < a for a, b in zip(counts, counts[1:], strict=False))  # back to 0
    # the restart is a new trip of every sensor ECU: its TripSync announces trip 2
    sync = get_database().spec("TripSync_WHEEL_FR").frame_id
    trips = {int(dec.decode(fid, data).signals["TripCounter"])
             for _t, inputs, _o, _tx in read_golden(_path("local_fr"))
             for fid, data in inputs if fid == sync}
    assert trips == {1, 2}
