"""A network that is not ours: counters, CRCs identified from the log, CAN FD bus load,
29-bit ids, declared chains and unknown ids, against a DBC written here."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from hil.analysis.chains import ChainFileError, load_chains, parse_chains
from hil.analysis.network import Network
from hil.analysis.timing import TimingConfig, analyze
from hil.mcap_log import RawFrame

DBC = """VERSION ""
NS_ :
BS_:
BU_: ECU1 ECU2
BO_ 256 Wheel: 8 ECU1
 SG_ Wheel_CRC : 0|8@1+ (1,0) [0|255] "" ECU2
 SG_ Wheel_MsgCntr : 8|4@1+ (1,0) [0|15] "" ECU2
 SG_ Speed : 16|16@1+ (0.01,0) [0|655.35] "km/h" ECU2
BO_ 257 Brake: 8 ECU2
 SG_ WheelCnt : 0|4@1+ (1,0) [0|15] "" ECU1
 SG_ Pressure : 8|16@1+ (0.1,0) [0|6553.5] "bar" ECU1
 SG_ RollingCounter : 48|4@1+ (1,0) [0|15] "" ECU1
 SG_ Checksum : 56|8@1+ (1,0) [0|255] "" ECU1
BO_ 2566848768 Gateway: 8 ECU1
 SG_ Value : 0|32@1+ (1,0) [0|4294967295] "" ECU2
BO_ 512 Camera: 64 ECU1
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" ECU2
 SG_ AliveCounter : 8|8@1+ (1,0) [0|255] "" ECU2
 SG_ Objects : 16|32@1+ (1,0) [0|4294967295] "" ECU2
BO_ 513 Radar: 8 ECU1
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" ECU2
 SG_ Range : 8|16@1+ (1,0) [0|65535] "" ECU2
BA_DEF_ "Baudrate" INT 0 1000000;
BA_DEF_ "BaudrateCANFD" INT 0 8000000;
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_ "E2EDataID" INT 0 65535;
BA_DEF_DEF_ "Baudrate" 500000;
BA_DEF_DEF_ "BaudrateCANFD" 2000000;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_DEF_DEF_ "E2EDataID" 0;
BA_ "Baudrate" 250000;
BA_ "BaudrateCANFD" 1000000;
BA_ "GenMsgCycleTime" BO_ 256 10;
BA_ "GenMsgCycleTime" BO_ 257 10;
BA_ "GenMsgCycleTime" BO_ 2566848768 100;
BA_ "GenMsgCycleTime" BO_ 512 20;
BA_ "GenMsgCycleTime" BO_ 513 50;
BA_ "E2EDataID" BO_ 512 4660;
"""

CHAINS = """
[[chain]]
name = "wheel_to_brake"
trigger = "Wheel"
response = "Brake"
match = "WheelCnt"
"""

MS = 1_000_000
T0 = 1_700_000_000 * 10**9


def crc8(data: bytes, poly: int) -> int:
    """Bitwise CRC-8, init 0xFF, final XOR 0xFF: the reference the tables must match."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@pytest.fixture()
def dbc(tmp_path: Path) -> Path:
    path = tmp_path / "foreign.dbc"
    path.write_text(DBC)
    return path


def build(dbc: Path) -> tuple[list[RawFrame], dict[str, object]]:
    db = cantools.database.load_file(str(dbc), strict=False)
    rng = np.random.default_rng(4)
    frames: list[RawFrame] = []
    expect: dict[str, object] = {"wheel_lost": 0, "wheel_crc": 0, "latency_ns": []}

    def add(name: str, t: int, values: dict[str, int | float], fix=None) -> None:  # noqa: ANN001
        msg = db.get_message_by_name(name)
        data = bytearray(msg.encode(values, strict=False))
        if fix is not None:
            fix(data)
        frames.append(RawFrame(t, t, msg.frame_id, msg.is_extended_frame, len(data),
                               bytes(data), "can0", is_fd=len(data) > 8,
                               bitrate_switch=len(data) > 8))

    for k in range(400):
        t = T0 + k * 10 * MS + int(rng.integers(0, 300_000))
        if 100 <= k < 103:
            expect["wheel_lost"] = int(expect["wheel_lost"]) + 1  # type: ignore[call-overload]
        else:
            bad = k in (50, 250)

            def j1850(d: bytearray, bad: bool = bad) -> None:
                d[0] = crc8(bytes(d[1:]), 0x1D) ^ (0x01 if bad else 0)

            add("Wheel", t, {"Wheel_CRC": 0, "Wheel_MsgCntr": k % 16, "Speed": 50.0}, j1850)
            expect["wheel_crc"] = int(expect["wheel_crc"]) + int(bad)  # type: ignore[call-overload]
            if not bad:
                lat = 2 * MS + (k % 5) * 100_000
                expect["latency_ns"].append(lat)  # type: ignore[attr-defined]

                def h2f(d: bytearray) -> None:
                    d[7] = crc8(bytes(d[:7]), 0x2F)

                add("Brake", t + lat, {"WheelCnt": k % 16, "Pressure": 10.0,
                                       "RollingCounter": k % 16, "Checksum": 0}, h2f)
        if k % 2 == 0:
            def e2e(d: bytearray) -> None:
                d[0] = crc8(bytes((0x34, 0x12)) + bytes(d[1:]), 0x1D)

            add("Camera", t + 3 * MS, {"CRC": 0, "AliveCounter": (k // 2) % 256,
                                       "Objects": k}, e2e)
        if k % 10 == 0 and k != 200:  # one frame missing: a 200 ms gap in a 100 ms message
            add("Gateway", t + 5 * MS, {"Value": k})
        if k % 5 == 0:
            add("Radar", t + 7 * MS, {"CRC": int(rng.integers(0, 256)), "Range": k})
        if k % 40 == 0:
            frames.append(RawFrame(t + 8 * MS, t + 8 * MS, 0x7AB, False, 2, b"\x00\x01", "can0"))
    frames.sort(key=lambda f: f.log_time_ns)
    return frames, expect


def test_counters_crcs_chains_and_fd_of_a_foreign_network(dbc: Path) -> None:
    frames, expect = build(dbc)
    net = Network.load(dbc)
    assert not net.fourwics and net.bitrate_bps == 250_000 and net.data_bitrate_bps == 1_000_000
    rep = analyze(frames, networks={None: net}, chains=parse_chains(
        __import__("tomllib").loads(CHAINS), "test"))
    m = rep["messages"]
    wheel = m["Wheel"]
    assert wheel["counter"] == "Wheel_MsgCntr"
    assert wheel["crc"] == "CRC-8 SAE J1850 over the payload (identified)"
    assert wheel["crc_errors"] == expect["wheel_crc"]
    assert wheel["lost_frames"] == expect["wheel_lost"] and wheel["counter_gaps"] == 1
    assert m["Brake"]["crc"] == "CRC-8H2F (AUTOSAR) over the payload (identified)"
    assert m["Brake"]["crc_errors"] == 0 and m["Brake"]["counter"] == "RollingCounter"
    cam = m["Camera"]
    assert cam["crc"].startswith("CRC-8 SAE J1850 over data ID") and cam["crc_errors"] == 0
    assert cam["counter"] == "AliveCounter" and cam["lost_frames"] == 0  # 8-bit counter
    gw = m["Gateway"]
    assert gw["is_extended"] and gw["counter"] is None and gw["crc_errors"] is None
    assert gw["gaps"] == 1 and gw["deadline_misses"] == 1 and gw["lost_frames"] is None
    assert m["Radar"]["crc_errors"] is None and "not checked" in m["Radar"]["crc"]
    assert rep["unknown_ids"] == {"0x7AB": 10}
    assert 0 < rep["unknown_share"] < 0.2 and not rep["warnings"]

    chain = rep["chains"]["wheel_to_brake"]["Brake"]
    lat_us = np.array(expect["latency_ns"]) / 1e3
    assert chain["count"] == lat_us.size and chain["unmatched"] == 0
    assert chain["p50_us"] == pytest.approx(np.percentile(lat_us, 50))
    assert chain["p99_us"] == pytest.approx(np.percentile(lat_us, 99))

    # bus load: a 64-byte FD frame with BRS counts 34 bits at 250 kbit/s and 678 bits at
    # 1 Mbit/s; an 8-byte classic frame 135 bits, a 29-bit one 160, a 2-byte one 75
    load = rep["bus_load"]["channels"]["can0"]
    assert load["bitrate_bps"] == 250_000 and load["data_bitrate_bps"] == 1_000_000
    counts = {n: m[n]["count"] for n in m}
    busy_s = (counts["Camera"] * (34 / 250e3 + 678 / 1e6)
              + (counts["Wheel"] + counts["Brake"] + counts["Radar"]) * 135 / 250e3
              + counts["Gateway"] * 160 / 250e3 + 10 * 75 / 250e3)
    assert load["mean_percent"] == pytest.approx(100 * busy_s / rep["duration_s"], rel=1e-9)
    assert load["fd_frames"] == counts["Camera"]
    slower = analyze(frames, networks={None: net}, chains=(),
                     config=TimingConfig(data_bitrate_bps=250_000))
    assert slower["bus_load"]["mean_percent"] > load["mean_percent"]


def test_our_dbc_on_a_foreign_log_warns_about_unknown_ids(dbc: Path) -> None:
    frames, _ = build(dbc)
    rep = analyze(frames)  # our DBC: none of these ids
    assert rep["unknown_share"] > 0.9 and rep["messages"] == {}
    assert any("ids the DBC does not define" in w for w in rep["warnings"])


def test_chains_file_errors_are_one_line(tmp_path: Path) -> None:
    cases = {
        "syntax.toml": "[[chain]\nname=",
        "missing.toml": '[[chain]]\nname = "x"\ntrigger = "A"\nresponse = "B"\n',
        "extra.toml": '[[chain]]\nname="x"\ntrigger="A"\nresponse="B"\nmatch="C"\nfoo=1\n',
        "placeholder.toml": ('[[chain]]\nname="x"\ntrigger="A_{w}"\nresponse="B"\n'
                             'match="C"\n'),
        "periods.toml": ('[[chain]]\nname="x"\ntrigger="A"\nresponse="B"\nmatch="C"\n'
                         'search_periods=-1\n'),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ChainFileError) as err:
            load_chains(tmp_path / name)
        assert "\n" not in str(err.value), name
    with pytest.raises(ChainFileError, match="no such chains file"):
        load_chains(tmp_path / "absent.toml")


def test_chains_naming_absent_messages_are_reported_as_skipped(dbc: Path) -> None:
    frames, _ = build(dbc)
    chains = parse_chains({"chain": [
        {"name": "ghost", "trigger": "Nope", "response": "Brake", "match": "WheelCnt"},
        {"name": "nosignal", "trigger": "Wheel", "response": "Brake", "match": "Absent"},
    ]}, "test")
    rep = analyze(frames, networks={None: Network.load(dbc)}, chains=chains)
    assert rep["chains"] == {}
    reasons = {s["chain"]: s["reason"] for s in rep["chains_skipped"]}
    assert reasons == {"ghost": "no Nope frames in the log",
                       "nosignal": "Brake has no signal Absent"}
