"""MCAP writer and fast reader: round trip, decoded topics, metadata, bad frames."""

from __future__ import annotations

import hashlib
import json
from fractions import Fraction
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from firmware_py.comm import codec
from hil.mcap_log import (
    CodecFrameDecoder,
    McapCanWriter,
    McapFormatError,
    RawFrame,
    iter_frames,
    read_frame_arrays,
    read_metadata,
    seconds_to_ns,
)

T0 = 1_700_000_000_123_456_789  # ns, epoch-sized on purpose


def _frames(n: int = 40) -> list[tuple[int, bytes]]:
    enc = codec.Encoder()
    out = []
    names = ("WheelSensor_FR", "LocalCmd_FL", "BodyImu1", "Status_CENTER")
    for i in range(n):
        name = names[i % len(names)]
        out.append(enc.encode(name, codec.example_signals(name, (i % 7) / 7)))
    return out


def test_round_trip_raw_fields_and_times(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    frames = _frames()
    with McapCanWriter(path, metadata={"scenario": "bump"}, decoder=CodecFrameDecoder()) as w:
        for i, (fid, data) in enumerate(frames):
            # Every third frame carries a send time 150 us before receipt.
            pub = T0 + i * 1_000_000 - 150_000 if i % 3 == 0 else None
            w.write_frame(fid, data, log_time_ns=T0 + i * 1_000_000, publish_time_ns=pub,
                          channel="chassis")
        w.write_frame(0x1ABCDE, b"\x01\x02", log_time_ns=T0 + 10**9, is_extended=True,
                      channel=1)
    got = list(iter_frames(path))
    assert len(got) == len(frames) + 1
    for i, (fid, data) in enumerate(frames):
        expect_pub = T0 + i * 1_000_000 - (150_000 if i % 3 == 0 else 0)
        fd = len(data) > 8  # CAN FD (with bit rate switch) inferred from the length
        assert got[i] == RawFrame(T0 + i * 1_000_000, expect_pub, fid, False, len(data), data,
                                  "chassis", is_fd=fd, bitrate_switch=fd)
    assert got[-1] == RawFrame(T0 + 10**9, T0 + 10**9, 0x1ABCDE, True, 2, b"\x01\x02", 1)
    arrays = read_frame_arrays(path)
    assert arrays.log_time_ns.tolist() == [f.log_time_ns for f in got]
    assert bytes(arrays.data[3, :8]) == frames[3][1]
    assert arrays.status.finished and not arrays.status.truncated


def test_decoded_topics_match_codec_and_are_foxglove_json(tmp_path: Path) -> None:
    path = tmp_path / "d.mcap"
    frames = _frames(12)
    with McapCanWriter(path, decoder=CodecFrameDecoder()) as w:
        for i, (fid, data) in enumerate(frames):
            w.write_frame(fid, data, log_time_ns=T0 + i * 1000)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert {"/can/raw", "/can/WheelSensor_FR", "/can/LocalCmd_FL"} <= set(topics)
        for ch in topics.values():
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
        schema = json.loads(summary.schemas[topics["/can/WheelSensor_FR"].schema_id].data)
        assert "[m/s^2]" in schema["properties"]["SprungAcc"]["description"]
        decoded = [
            (ch.topic, m.log_time, json.loads(m.data))
            for _, ch, m in reader.iter_messages(topics=["/can/WheelSensor_FR"])
        ]
    sent = [(T0 + i * 1000, d) for i, (fid, d) in enumerate(frames) if fid == frames[0][0]]
    assert len(decoded) == len(sent)
    for (_, log_time, body), (t, data) in zip(decoded, sent, strict=True):
        ref = codec.decode(frames[0][0], data)
        assert log_time == t
        for sig, value in ref.signals.items():
            assert body[sig] == pytest.approx(value)
        assert body["e2e_crc_ok"] is True
    assert [b["e2e_status"] for _, _, b in decoded] == ["first"] + ["ok"] * (len(sent) - 1)


def test_bad_frames_go_raw_only_and_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    fid, data = _frames(1)[0]
    corrupt = bytes([data[0] ^ 0xFF]) + data[1:]
    with McapCanWriter(path, decoder=CodecFrameDecoder()) as w:
        w.write_frame(fid, data, log_time_ns=T0)
        w.write_frame(0x7FF, b"\x00" * 8, log_time_ns=T0 + 1)  # not in the DBC
        w.write_frame(fid, data[:3], log_time_ns=T0 + 2)  # too short
        w.write_frame(fid, corrupt, log_time_ns=T0 + 3)  # CRC wrong
        w.write_message(can.Message(is_error_frame=True, timestamp=1.0))
    assert (w.stats.frames, w.stats.unknown, w.stats.malformed, w.stats.crc_errors) == (5, 1, 1, 1)
    assert [f.arbitration_id for f in iter_frames(path)] == [fid, 0x7FF, fid, fid, 0]
    with path.open("rb") as f:
        bodies = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages()
                  if ch.topic != "/can/raw"]
    assert [b["e2e_status"] for b in bodies] == ["first", "bad_crc"]


def test_metadata_and_dbc_hash(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    with McapCanWriter(path, metadata={"controller": "4wics", "road": "bump"},
                       decoder=CodecFrameDecoder()):
        pass
    meta = read_metadata(path)["fourwics.run"]
    assert meta["controller"] == "4wics" and meta["road"] == "bump"
    assert meta["dbc_sha256"] == hashlib.sha256(codec.DBC_PATH.read_bytes()).hexdigest()
    with pytest.raises(ValueError):
        McapCanWriter(tmp_path / "x.mcap", metadata={"gain": 1.5})  # type: ignore[dict-item]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_compressions_readable_by_official_reader(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"c_{compression}.mcap"
    with McapCanWriter(path, compression=compression, chunk_size=2048) as w:  # type: ignore[arg-type]
        for i, (fid, data) in enumerate(_frames(200)):
            w.write_frame(fid, data, log_time_ns=T0 + i)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 200
        assert summary.statistics.chunk_count > 1
        assert {ci.compression for ci in summary.chunk_indexes} == {
            "" if compression == "none" else compression
        }
    assert len(list(iter_frames(path, recover=False))) == 200


def test_close_is_idempotent_and_late_frames_are_dropped(tmp_path: Path) -> None:
    w = McapCanWriter(tmp_path / "i.mcap")
    w.write_frame(0x90, bytes(8), log_time_ns=T0)
    w.close()
    w.close()
    w.write_frame(0x90, bytes(8), log_time_ns=T0 + 1)
    assert w.stats.dropped_after_close == 1
    assert len(list(iter_frames(tmp_path / "i.mcap", recover=False))) == 1


def test_flush_interval_closes_chunks_by_log_time(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    with McapCanWriter(path, flush_interval_s=0.1) as w:
        for i in range(100):  # 1 s of frames at 10 ms: about ten 0.1 s chunks
            w.write_frame(0x90, bytes(8), log_time_ns=T0 + i * 10_000_000)
    assert 9 <= read_frame_arrays(path).status.chunks <= 11


def test_seconds_to_ns_is_exact_for_epoch_floats() -> None:
    for ts in (1_700_000_000.123456789, 0.5, 1e-9, 12345.000000001, 1_765_000_000.999999):
        exact = Fraction(ts) * 1_000_000_000  # the float's exact value, in ns
        assert abs(seconds_to_ns(ts) - exact) <= Fraction(1, 2)
    with pytest.raises(ValueError):
        seconds_to_ns(float("nan"))


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        list(iter_frames(tmp_path / "missing.mcap"))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"date,id\n1,2\n")
    with pytest.raises(McapFormatError):
        list(iter_frames(junk))
