"""hil.logs.CanLog: every python-can format and our MCAP read to the same frames."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import can
import numpy as np
import pytest

from hil.logs import FORMATS, CanLog, LogError, apply_channel_map, parse_channel_map
from hil.mcap_log import McapCanWriter

T0_S = 1_700_000_000.0


def messages(fd: bool) -> list[can.Message]:
    """Classic 11/29-bit frames, a remote frame and (``fd``) CAN FD frames up to 64 bytes."""
    rng = np.random.default_rng(1)
    out = []
    for k in range(120):
        t = T0_S + k * 0.000731 + (k % 7) * 1e-6
        if fd and k % 4 == 3:
            n = (12, 20, 64)[k % 3]
            out.append(can.Message(timestamp=t, arbitration_id=0x100 + k % 5, is_fd=True,
                                   bitrate_switch=True, channel=0, is_extended_id=False,
                                   data=rng.integers(0, 256, n, dtype=np.uint8).tobytes()))
        elif k % 10 == 5:
            out.append(can.Message(timestamp=t, arbitration_id=0x18FF0000 + k, channel=0,
                                   is_extended_id=True,
                                   data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes()))
        elif k == 41 and not fd:
            out.append(can.Message(timestamp=t, arbitration_id=0x222, is_remote_frame=True,
                                   dlc=4, channel=0, is_extended_id=False))
        else:
            n = int(k % 9)
            out.append(can.Message(timestamp=t, arbitration_id=0x80 + k % 11, channel=0,
                                   is_extended_id=False,
                                   data=rng.integers(0, 256, n, dtype=np.uint8).tobytes()))
    return out


def write(path: Path, msgs: list[can.Message]) -> Path:
    if path.suffix == ".mcap":
        with McapCanWriter(path) as w:
            for m in msgs:
                w.write_message(m)
        return path
    with can.Logger(str(path)) as logger:
        for m in msgs:
            logger.on_message_received(m)
    return path


FD_FORMATS = [".mcap", ".log", ".blf", ".asc", ".mf4", ".csv"]


@pytest.mark.parametrize("suffix", FD_FORMATS + [".trc"])
def test_every_format_reads_back_the_frames_written(tmp_path: Path, suffix: str) -> None:
    fd = suffix != ".trc"  # python-can's TRC writer has no CAN FD, no remote frames
    msgs = [m for m in messages(fd) if fd or not m.is_remote_frame]
    log = CanLog(write(tmp_path / f"x{suffix}", msgs))
    fa = log.read_arrays()
    assert log.info.stopped_early is None and fa.status.finished
    assert len(fa) == len(msgs)
    res = FORMATS[suffix].resolution_ns
    t = fa.log_time_ns - fa.log_time_ns[0]
    want_t = np.array([round((m.timestamp - msgs[0].timestamp) * 1e9) for m in msgs])
    assert np.max(np.abs(t - want_t)) <= res + 500  # + the float seconds of python-can
    for i, m in enumerate(msgs):
        assert fa.arbitration_id[i] == m.arbitration_id, i
        assert bool(fa.is_extended[i]) == m.is_extended_id, i
        assert bool(fa.is_remote_frame[i]) == m.is_remote_frame, i
        if not m.is_remote_frame:
            assert bytes(fa.data[i, : fa.length[i]]) == bytes(m.data), i
        assert bool(fa.is_fd[i]) == m.is_fd, i
    if fd:
        assert fa.data.shape[1] == 64 and int(fa.is_fd.sum()) == 30
    frames = list(log.frames())
    assert [f.data for f in frames] == [bytes(fa.data[i, : fa.length[i]]) for i in range(len(fa))]


def test_candump_parser_equals_python_can(tmp_path: Path) -> None:
    text = "\n".join([
        "(1700000000.000001) can0 123#DEADBEEF",
        "(1700000000.000100) can1 1ABCDEF0#0011",
        "(1700000000.000200) can0 00000123#01 R",
        "(1700000000.000300) can0 456##1" + "11" * 12,
        "(1700000000.000400) can0 456##0" + "22" * 64 + " T",
        "(1700000000.000500) can0 321#R",
        "(1700000000.000600) can0 321#R3",
        "(1700000000.000700) vcan0 7FF#",
        "",
    ]) + "\n"
    path = tmp_path / "x.log"
    path.write_text(text)
    ours = list(CanLog(path).frames())
    theirs = list(can.LogReader(str(path)))
    assert len(ours) == len(theirs) == 8
    for a, b in zip(ours, theirs, strict=True):
        assert a.log_time_ns == round(b.timestamp * 1e6) * 1000
        assert (a.arbitration_id, a.is_extended, a.is_remote_frame, a.is_fd, a.bitrate_switch,
                a.dlc, a.data, a.channel) == (b.arbitration_id, b.is_extended_id,
                                              b.is_remote_frame, b.is_fd, b.bitrate_switch,
                                              b.dlc, bytes(b.data or b""), b.channel)


def test_compressed_logs_read_like_plain_ones(tmp_path: Path) -> None:
    msgs = messages(True)
    for suffix in (".log", ".blf", ".asc"):
        plain = write(tmp_path / f"x{suffix}", msgs)
        packed = tmp_path / f"x{suffix}.gz"
        with plain.open("rb") as src, gzip.open(packed, "wb") as dst:
            shutil.copyfileobj(src, dst)
        a, b = CanLog(plain).read_arrays(), CanLog(packed).read_arrays()
        assert CanLog(packed).info.compressed
        assert np.array_equal(a.log_time_ns, b.log_time_ns)
        assert np.array_equal(a.data, b.data), suffix


def test_a_cut_file_is_read_up_to_the_cut(tmp_path: Path) -> None:
    msgs = messages(True)
    for suffix in (".log", ".asc", ".blf"):
        full = write(tmp_path / f"full{suffix}", msgs)
        raw = full.read_bytes()
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(raw[: int(len(raw) * 0.6) + 3])
        log = CanLog(cut)
        fa = log.read_arrays()
        assert 0 < len(fa) < len(msgs), suffix
        # what was read is the start of the file, frame for frame
        ref = CanLog(full).read_arrays()
        assert np.array_equal(fa.arbitration_id, ref.arbitration_id[: len(fa)]), suffix
        assert log.info.stopped_early is not None and fa.status.truncated, suffix


def test_refusals_are_one_line(tmp_path: Path) -> None:
    cases = {
        "x.xyz": b"hello",
        "noext": b"hello",
        "x.mcap": b"not an mcap file",
        "x.blf": b"not a blf file at all, really not",
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(LogError) as err:
            CanLog(tmp_path / name).read_arrays()
        assert "\n" not in str(err.value), name
    with pytest.raises(LogError, match="no such file"):
        CanLog(tmp_path / "missing.log")
    with pytest.raises(LogError, match="unknown log format"):
        CanLog(tmp_path / "x.xyz")
    (tmp_path / "garbage.log").write_text("this is\nnot candump\n")
    with pytest.raises(LogError, match="no frame could be read"):
        CanLog(tmp_path / "garbage.log").read_arrays()


def test_channel_map_renames_and_merges(tmp_path: Path) -> None:
    path = tmp_path / "x.log"
    path.write_text("(1.000000) can0 001#00\n(1.000100) can1 002#00\n(1.000200) can2 003#00\n")
    fa = CanLog(path).read_arrays()
    mapped = apply_channel_map(fa, parse_channel_map("can0=chassis, can2=chassis"))
    assert mapped.channels == ("chassis", "can1")
    assert mapped.channel_index.tolist() == [0, 1, 0]
    for bad in ("can0", "=x", "can0=a,can0=b", ""):
        with pytest.raises(ValueError):
            parse_channel_map(bad)


def test_trc_writer_keeps_can_fd_frames(tmp_path: Path) -> None:
    """python-can's TRC writer drops CAN FD frames; ours writes them, and CanLog reads
    them back with their bytes, length, FD and BRS flags and times."""
    from hil.logs.trc import FdTrcWriter

    msgs = [can.Message(timestamp=1.0 + k * 0.02, arbitration_id=0x80 + k % 3,
                        data=bytes((k + i) % 256 for i in range(n)), is_fd=n > 8,
                        bitrate_switch=n > 8 and k % 2 == 0, is_extended_id=False, channel=0)
            for k, n in enumerate((12, 8, 20, 64, 3, 12))]
    path = tmp_path / "fd.trc"
    with FdTrcWriter(path) as w:
        for m in msgs:
            w.on_message_received(m)
    back = list(can.TRCReader(str(path)))
    assert len(back) == len(msgs)
    for m, b in zip(msgs, back, strict=True):
        assert bytes(b.data) == bytes(m.data) and b.is_fd == m.is_fd
        assert b.bitrate_switch == m.bitrate_switch
        assert b.timestamp == pytest.approx(m.timestamp, abs=1e-6)
    fa = CanLog(path).read_arrays()
    assert fa.length.tolist() == [len(m.data) for m in msgs]
    assert fa.is_fd.tolist() == [m.is_fd for m in msgs]
