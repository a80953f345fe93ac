"""SecOC: HMAC-SHA256 written over hashlib, the freshness value, the codec's MAC step,
key files (KCV, missing and wrong keys) and what a spoofer or a replayer gets."""

from __future__ import annotations

import hashlib
import hmac
import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_py.comm import secoc
from firmware_py.comm.codec import Decoder, DecodeStatus, Encoder, get_database
from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.keys import (
    KeyFileError,
    development_key,
    development_keys,
    key_file_data,
    load_keys,
    node_pairs,
    random_key_data,
    required_pairs,
)
from firmware_py.comm.secoc import Freshness, KeyRing, MacKey, reconstruct

KEYS = development_keys()
CMD = {"ForceCmd": 812.4, "TargetCounter": 3, "SensorCounter": 9, "Mode": 0}


@given(key=st.binary(min_size=0, max_size=100), msg=st.binary(max_size=200))
def test_hmac_sha256_equals_the_standard_library(key: bytes, msg: bytes) -> None:
    assert secoc.hmac_sha256(key, msg) == hmac.new(key, msg, hashlib.sha256).digest()


@given(key=st.binary(min_size=16, max_size=16), msg=st.binary(max_size=64),
       n=st.integers(1, 32))
def test_mac_key_truncates_the_hmac(key: bytes, msg: bytes, n: int) -> None:
    assert MacKey(key).mac(msg, n) == hmac.new(key, msg, hashlib.sha256).digest()[:n]


@given(key=st.binary(min_size=16, max_size=16), msg=st.binary(max_size=64),
       n=st.integers(1, 32))
def test_mac_key_without_hash_copies_gives_the_same_mac(key: bytes, msg: bytes, n: int
                                                       ) -> None:
    # MicroPython's hashlib has no copy(): the key then hashes its padded blocks each time
    copied = MacKey(key)
    portable = MacKey(key)
    portable._inner_state = portable._outer_state = None
    assert copied._inner_state is not None  # CPython: the keyed states are kept
    want = hmac.new(key, msg, hashlib.sha256).digest()[:n]
    assert copied.mac(msg, n) == portable.mac(bytearray(msg), n) == want
    assert copied.mac(msg, n) == want  # the kept states are copied, never consumed


@given(frame=st.binary(min_size=12, max_size=12),
       skip=st.sets(st.integers(0, 11), max_size=12), trip=st.integers(0, 2**32 - 1),
       cycle=st.integers(0, 2**32 - 1))
def test_auth_buffer_equals_authenticated_data(frame: bytes, skip: set[int], trip: int,
                                               cycle: int) -> None:
    kept = tuple(sorted(skip))
    buf = secoc.AuthBuffer(0x4080, len(frame), kept)
    other = bytes(b ^ 0xFF for b in frame)
    buf.fill((cycle, trip), other)  # a frame before: everything is rewritten
    got = bytes(buf.fill((trip, cycle), frame))
    assert got == secoc.authenticated_data(0x4080, (trip, cycle), frame, kept)


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 100])
def test_hmac_key_lengths_around_the_block(n: int) -> None:
    key = bytes(range(n))
    assert secoc.hmac_sha256(key, b"m") == hmac.new(key, b"m", hashlib.sha256).digest()


def test_key_check_value_and_key_length() -> None:
    key = bytes(range(16))
    assert MacKey(key).key == key
    ring = KeyRing({("A", "B"): key, ("C", "D"): bytes(16)}, "car")
    sub = ring.for_nodes(("B",))
    assert (ring.name, sub.name, sub.pairs()) == ("car", "car", [("A", "B")])
    assert KeyRing({}).name == "" and ring.get("A", "B").key == key  # type: ignore[union-attr]
    assert secoc.key_check_value(key) == hmac.new(key, bytes(16), "sha256").digest()[:3].hex()
    with pytest.raises(ValueError, match="^a key must be 16 bytes, got 15$"):
        MacKey(bytes(15))


def test_authenticated_data_layout() -> None:
    frame = bytes(range(10, 22))
    got = secoc.authenticated_data(0x4080, (0x0A0B0C0D, 0x01020304), frame, (0, 8, 9, 10, 11))
    assert got == bytes([0x40, 0x80, 10, 11, 12, 13, 1, 2, 3, 4]) + frame[1:8]


@given(latest=st.integers(8, 10**6), delta=st.integers(-8, 7))
def test_reconstruct_finds_the_nearest_count_with_those_low_bits(latest: int, delta: int
                                                                ) -> None:
    assert reconstruct(latest, (latest + delta) % 16) == latest + delta


def _entry(kind: int, source: str = "WHEEL_FR") -> list:
    return ["X", 1, 0, 12, [], (0,), 60, 4, source, kind]


def test_freshness_windows_trips_and_the_highest_accepted() -> None:
    f = Freshness()
    answer, count, sync = _entry(secoc.ANSWER), _entry(secoc.COUNT), _entry(secoc.SYNC)
    with pytest.raises(secoc.FreshnessError, match="no trip counter of WHEEL_FR"):
        f.sender_fv(answer, 3)
    assert f.receiver_fv(1, answer, 3, (0, 0)) is None  # no trip known: nothing is fresh
    assert f.start_trip("WHEEL_FR") == 1 and f.persist_due
    with pytest.raises(secoc.FreshnessError, match="no cycle count"):
        f.sender_fv(answer, 3)
    f.observe(35)  # CycleIndex 3
    assert f.sender_fv(answer, 3) == (1, 35) and f.sender_fv(answer, 4) == (1, 36)
    assert f.receiver_fv(1, answer, 3, (0, 0)) == (1, 35)
    assert f.receiver_fv(1, answer, 2, (0, 0)) is None
    assert f.receiver_fv(1, answer, 2, (1, 1)) == (1, 34)
    assert f.receiver_fv(1, answer, 5, (1, 1)) is None
    assert f.receiver_fv(1, count, 9, (0, 0)) == (1, 9)  # a count is the frame's own
    f.persisted()
    f.accept(1, answer, (1, 35))
    assert f.highest[1] == (1, 35) and f.bound[1] == (1, 35 + secoc.RESERVE_CYCLES)
    assert f.persist_due  # a new bound: written before the next frame goes out
    assert f.receiver_fv(1, answer, 3, (0, 0)) is None  # at the highest: a replay
    f.persisted()
    f.accept(1, answer, (1, 36))
    assert not f.persist_due  # within the stored bound: nothing to write
    # a restart: the stored bound is the highest (nothing below it passes)
    g = Freshness()
    assert not g.persist_due
    g.load({})  # an empty state: a first start
    assert (g.trips, g.highest, g.persist_due) == ({}, {}, False)
    g.load(f.state())
    assert not g.persist_due
    assert g.trips == {"WHEEL_FR": 1} and g.highest[1] == (1, 35 + secoc.RESERVE_CYCLES)
    g.observe(36)
    assert g.receiver_fv(1, answer, 36 % 16, (0, 0)) is None
    # a sync: an older trip is refused, the same is a repetition, a higher one is adopted
    assert g.receiver_fv(2, sync, 0, (0, 0)) is None and g.receiver_fv(2, sync, 1, (0, 0))
    g.accept(2, sync, (1, 0))  # the same trip again: nothing to write
    assert not g.persist_due
    g.accept(2, sync, (5, 0))
    assert g.trips["WHEEL_FR"] == 5 and g.persist_due
    assert g.receiver_fv(1, answer, 36 % 16, (0, 0)) == (5, 36)  # a new trip is higher
    g.accept(2, sync, (3, 0))
    assert g.trips["WHEEL_FR"] == 5  # never back
    g.reset()
    assert g.latest is None and g.trips["WHEEL_FR"] == 5  # volatile vs non-volatile


def test_counter_ends_are_defined() -> None:
    f = Freshness()
    answer, count = _entry(secoc.ANSWER), _entry(secoc.COUNT)
    f.trips["WHEEL_FR"] = secoc.TRIP_MAX
    with pytest.raises(secoc.FreshnessError, match="exhausted"):
        f.start_trip("WHEEL_FR")  # the trip counter saturates: provision new keys
    assert f.trips["WHEEL_FR"] == secoc.TRIP_MAX
    f.observe(secoc.CYCLE_MAX)
    assert f.sender_fv(count, secoc.CYCLE_MAX) == (secoc.TRIP_MAX, secoc.CYCLE_MAX)
    with pytest.raises(secoc.FreshnessError, match="outside the trip"):
        f.sender_fv(answer, 0)  # the next cycle does not exist in this trip
    assert f.receiver_fv(1, answer, 0, (1, 1)) is None
    f.observe(0)
    with pytest.raises(secoc.FreshnessError, match="outside the trip"):
        f.sender_fv(answer, 15)  # cycle -1
    assert f.receiver_fv(1, answer, 15, (1, 1)) is None


def _pair(fv: int) -> tuple[Encoder, Decoder]:
    enc = Encoder("LOCAL_FR", keys=KEYS.for_nodes(("LOCAL_FR",)))
    dec = Decoder(keys=KEYS.for_nodes(("WHEEL_FR",)), nodes=("WHEEL_FR",))
    for f in (enc.auth.freshness, dec.auth.freshness):
        f.trips["WHEEL_FR"] = 1
        f.observe(fv)
    return enc, dec


def test_encoder_fills_the_mac_and_the_crc_covers_it() -> None:
    enc, dec = _pair(37)
    fid, data = enc.encode("LocalCmd_FR", {**CMD, "CycleIndex": 37 % 16})
    spec = get_database().spec(fid)
    assert len(data) == 12 and data[0] == e2e_crc(spec.data_id, data, 0)
    key = MacKey(development_key("LOCAL_FR", "WHEEL_FR"))
    want = key.mac(secoc.authenticated_data(spec.data_id, (1, 37), data, (0, 8, 9, 10, 11)),
                   4)
    assert data[8:12] == want
    d = dec.decode(fid, data)
    assert d.status is DecodeStatus.OK and d.signals["Mac"] == int.from_bytes(want, "little")
    flipped = data[:8] + bytes([data[8] ^ 1]) + data[9:]  # a MAC bit: the CRC catches it
    assert Decoder().decode(fid, flipped).status is DecodeStatus.BAD_CRC


def test_a_frame_without_the_key_or_for_another_cycle_is_bad_mac() -> None:
    enc, dec = _pair(37)
    good = enc.encode("LocalCmd_FR", {**CMD, "CycleIndex": 5})
    spoof = Encoder().encode("LocalCmd_FR", {**CMD, "CycleIndex": 5, "Mac": 0})
    assert Decoder().decode(*spoof).ok  # the codec without keys does not judge MACs
    assert dec.decode(*spoof).status is DecodeStatus.BAD_MAC
    assert dec.auth.mac_failures == 1 and dec.counters.last(spoof[0]) is None  # untouched
    wrong = KeyRing({("LOCAL_FR", "WHEEL_FR"): bytes(16)})
    forged = Encoder("LOCAL_FR", keys=wrong)
    forged.auth.freshness.trips["WHEEL_FR"] = 1
    forged.auth.freshness.observe(37)
    assert dec.decode(*forged.encode("LocalCmd_FR", {**CMD, "CycleIndex": 5})).status \
        is DecodeStatus.BAD_MAC
    assert dec.decode(*good).ok
    assert dec.decode(*good).status is DecodeStatus.BAD_MAC  # the same FV again: a replay
    dec.auth.freshness.highest.clear()
    dec.auth.freshness.observe(38)  # the wheel's next sensor frame went out
    assert dec.decode(*good).status is DecodeStatus.BAD_MAC  # a replay, 1 cycle old
    dec.auth.freshness.observe(37 + 16)  # same CycleIndex, 16 cycles later
    assert dec.decode(*good).status is DecodeStatus.BAD_MAC
    dec.reset()
    assert dec.decode(*good).status is DecodeStatus.BAD_MAC  # no cycle count: no verdict
    assert dec.auth.mac_failures == 6
    dec.auth.freshness.observe(37)
    short = (good[0], good[1][:11])
    assert dec.decode(*short).status is DecodeStatus.BAD_DLC  # the codec's verdict stands
    data_id = get_database().spec(good[0]).data_id
    crc_ok = bytes([e2e_crc(data_id, short[1], 0)]) + short[1][1:]  # short, valid CRC
    assert dec.decode(good[0], crc_ok).status is DecodeStatus.BAD_DLC
    crc = (good[0], bytes([good[1][0] ^ 1]) + good[1][1:])
    assert dec.decode(*crc).status is DecodeStatus.BAD_CRC and dec.auth.mac_failures == 6
    # a receiver asked to check a MAC it holds no key for: not authentic
    keyless = Decoder(keys=KeyRing({}), nodes=("WHEEL_FR",))
    keyless.auth.freshness.trips["WHEEL_FR"] = 1
    keyless.auth.freshness.observe(37)
    assert keyless.decode(*good).status is DecodeStatus.BAD_MAC


def test_targets_carry_one_mac_per_local_checked_by_that_local_only() -> None:
    center = Encoder("CENTER", keys=KEYS.for_nodes(("CENTER",)))
    center.auth.freshness.trips["BODY"] = 1
    center.auth.freshness.observe(100)
    sig = {"AccZ_FR": 1.0, "AccZ_FL": 0.5, "AccZ_RR": 0.0, "AccZ_RL": -1.0, "CycleIndex": 4}
    fid, data = center.encode("CenterTargetsZ", sig)
    assert len(data) == 20
    for w in ("FR", "FL", "RR", "RL"):
        node = f"LOCAL_{w}"
        dec = Decoder(keys=KEYS.for_nodes((node,)), nodes=(node,))
        dec.auth.freshness.trips["BODY"] = 1
        dec.auth.freshness.observe(99)  # the target may come before its sensor frame
        assert dec.decode(fid, data).ok, w
    # a local that holds a wrong FL key rejects, the others do not care
    ring = KeyRing({**{p: k.key for p, k in KEYS.keys.items()},
                    ("CENTER", "LOCAL_FL"): bytes(16)})
    fl = Decoder(keys=ring.for_nodes(("LOCAL_FL",)), nodes=("LOCAL_FL",))
    fr = Decoder(keys=ring.for_nodes(("LOCAL_FR",)), nodes=("LOCAL_FR",))
    for d in (fl, fr):
        d.auth.freshness.trips["BODY"] = 1
        d.auth.freshness.observe(100)
    assert fl.decode(fid, data).status is DecodeStatus.BAD_MAC and fr.decode(fid, data).ok


def test_cycle_count_frames_teach_the_freshness_manager() -> None:
    fresh = Freshness()
    wheel = Encoder("WHEEL_FR", freshness=fresh)
    wheel.encode("WheelSensor_FR", {"SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0,
                                     "SuspDeflRate": 0.0, "SprungAccY": 0.0,
                                     "CycleIndex": 7, "CycleCount": 4071})
    assert fresh.latest == 4071
    dec = Decoder()
    fid, data = Encoder("BODY").encode("BodyPreview", {
        "RoadZ_FR": 0.0, "RoadZ_FL": 0.0, "RoadY_FR": 0.0, "RoadY_FL": 0.0, "CycleIndex": 1,
        "CycleCount": 17})
    dec.decode(fid, data)
    assert dec.auth.freshness.latest == 17
    dec.decode(fid, bytes([data[0] ^ 0xFF]) + data[1:])  # a bad frame teaches nothing
    assert dec.auth.freshness.latest == 17


def test_key_files_round_trip_and_refuse_bad_keys(tmp_path: Path) -> None:
    assert len(required_pairs()) == 26
    assert node_pairs(("LOCAL_FR",)) == (("BODY", "LOCAL_FR"), ("CENTER", "LOCAL_FR"),
                                         ("LOCAL_FR", "WHEEL_FR"), ("WHEEL_FR", "LOCAL_FR"))
    data = random_key_data("car 1")
    path = tmp_path / "k.json"
    path.write_text(json.dumps(data))
    ring = load_keys(path, ("WHEEL_FR",))
    assert ring.pairs() == [("CENTRAL", "WHEEL_FR"), ("LOCAL_FR", "WHEEL_FR"),
                            ("WHEEL_FR", "CENTRAL"), ("WHEEL_FR", "LOCAL_FR")]
    with pytest.raises(KeyFileError, match="no key file given"):
        load_keys(None)  # type: ignore[arg-type]  # no default: never the public set
    dev = key_file_data({p: k.key for p, k in KEYS.keys.items()}, "development")
    assert dev["keys"][0]["kcv"] == secoc.key_check_value(bytes.fromhex(dev["keys"][0]["key"]))

    def refused(mutate: object, match: str, nodes: tuple[str, ...] | None = None) -> None:
        d = json.loads(json.dumps(data))
        mutate(d)  # type: ignore[operator]
        path.write_text(json.dumps(d))
        with pytest.raises(KeyFileError, match=match) as e:
            load_keys(path, nodes)
        assert "\n" not in str(e.value)  # one line

    refused(lambda d: d["keys"][0].update(kcv="000000"), "wrong key")
    refused(lambda d: d["keys"][0].update(key="zz"), "not hex")
    refused(lambda d: d["keys"][0].update(key="00" * 15), "15 bytes")
    refused(lambda d: d["keys"].remove(next(e for e in d["keys"] if e["sender"] == "CENTER"
                                            and e["receiver"] == "LOCAL_FL")),
            "no key for CENTER->LOCAL_FL", ("LOCAL_FL",))
    refused(lambda d: d["keys"].append(d["keys"][0]), "given twice")
    refused(lambda d: d["keys"][0].update(receiver="WHEEL_FR"), "no such pair")
    refused(lambda d: d.update(format="x"), "not a fourwics-keys file")
    refused(lambda d: d.update(version=2), "version")
    with pytest.raises(KeyFileError, match="No such file"):
        load_keys(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(KeyFileError, match="not JSON"):
        load_keys(tmp_path / "bad.json")


def test_mac_layouts_come_from_the_dbc() -> None:
    from firmware_py.comm import auth

    auth._PLANS.clear()  # built here, not at import time
    plans = auth.database_auth(get_database())
    db = get_database()
    assert {db.by_id[i].name for i, p in plans.items() if p.kind == secoc.COUNT} == {
        "BodyPreview", *(f"WheelSensor_{w}" for w in ("FR", "FL", "RR", "RL"))}
    assert auth.trip_sources(db) == ("BODY", "WHEEL_FL", "WHEEL_FR", "WHEEL_RL", "WHEEL_RR")
    cmd = plans[db.spec("LocalCmd_FR").frame_id]
    assert (cmd.name, cmd.sender, cmd.dlc, cmd.data_id, cmd.crc_index, cmd.source) == (
        "LocalCmd_FR", "LOCAL_FR", 12, 0x4080, 0, "WHEEL_FR")
    assert [(s.signal, s.receiver, s.offset, s.n_bytes) for s in cmd.slots] == [
        ("Mac", "WHEEL_FR", 8, 4)]
    assert cmd.skip == (0, 8, 9, 10, 11) and cmd.entry[4][0][3:] == [0, 0]
    tz = plans[db.spec("CenterTargetsZ").frame_id]
    assert [(s.receiver, s.offset, s.n_bytes) for s in tz.slots] == [
        ("LOCAL_FR", 8, 3), ("LOCAL_FL", 11, 3), ("LOCAL_RR", 14, 3), ("LOCAL_RL", 17, 3)]
    assert tz.skip == (0, *range(8, 20)) and tz.entry[4][2][3:] == [1, 1]
    assert tz.source == "BODY" and tz.kind == secoc.ANSWER
    frame = bytes(7) + bytes([0x50]) + bytes(12)  # CycleIndex: bits 60..63
    assert secoc.field_value(tz.entry, frame) == 5
    sensor = plans[db.spec("WheelSensor_FR").frame_id]
    assert [(s.receiver, s.offset) for s in sensor.slots] == [("LOCAL_FR", 12), ("CENTRAL", 16)]
    sync = plans[db.spec("TripSync_BODY").frame_id]
    assert sync.kind == secoc.SYNC and sync.field == (16, 32) and len(sync.slots) == 6
    assert set(plans) == {db.spec(n).frame_id for n in (
        "CenterTargetsZ", "CenterTargetsY", "BodyPreview", "TripSync_BODY",
        *(f"{p}_{w}" for p in ("LocalCmd", "CentralCmd", "WheelSensor", "TripSync_WHEEL")
          for w in ("FR", "FL", "RR", "RL")))}


BAD_DBC = """VERSION ""
BU_: A B
BO_ 1 M: 12 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" B
 SG_ AliveCounter : 8|4@1+ (1,0) [0|15] "" B
 SG_ {ci_name} : {ci_start}|4@{ci_order}+ (1,0) [0|15] "" B
 SG_ Mac : {start}|{length}@{order}{sign} ({scale},{offset}) [0|0] "" B
BA_DEF_ BO_  "E2EDataID" INT 0 65535;
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ SG_  "SecOCReceiver" STRING ;
BA_DEF_DEF_  "E2EDataID" 0;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "SecOCReceiver" "";
BA_ "E2EDataID" BO_ 1 16385;
BA_ "GenMsgCycleTime" BO_ 1 20;
BA_ "SecOCReceiver" SG_ 1 Mac "{receiver}";
"""


MAC_OK = {"start": 64, "length": 32, "order": 1, "sign": "+", "scale": 1, "offset": 0,
          "receiver": "B", "ci_name": "CycleIndex", "ci_start": 12, "ci_order": 1}


@pytest.mark.parametrize(("change", "match"), [
    ({"start": 68, "length": 24}, "byte-aligned unsigned little-endian raw field$"),
    ({"length": 20}, "byte-aligned"), ({"start": 71, "order": 0}, "byte-aligned"),
    ({"sign": "-"}, "byte-aligned"), ({"scale": 2}, "byte-aligned"),
    ({"offset": 1}, "byte-aligned"),
    ({"receiver": "C"}, "^DBC M.Mac: MAC receiver C does not receive the message$"),
    ({"ci_name": "Other"}, "^DBC M: an authenticated message needs a TripCounter, "
                           r"CycleCount or CycleIndex \(its freshness value\)$"),
    ({"ci_order": 0, "ci_start": 15}, "must be unsigned little-endian"),
    ({}, None)])
def test_mac_layout_rules(tmp_path: Path, change: dict, match: str | None) -> None:
    from firmware_py.comm import auth

    path = tmp_path / "m.dbc"
    path.write_text(BAD_DBC.format(**{**MAC_OK, **change}))
    db = get_database(path)
    if match is None:
        slot = auth.message_auth(db.spec("M")).slots[0]  # type: ignore[union-attr]
        assert (slot.signal, slot.receiver, slot.offset, slot.n_bytes) == ("Mac", "B", 8, 4)
        assert auth.message_auth(get_database().spec("BodyImu1")) is None
        return
    with pytest.raises(ValueError, match=match):
        auth.message_auth(db.spec("M"))
