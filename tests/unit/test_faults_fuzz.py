"""Fuzzing: random frames into the codec and the ECU input paths (hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.comm.codec import Decoder, get_database
from firmware_py.comm.e2e import e2e_crc
from hil.faults.fuzz import (
    CodecTarget,
    FrameSource,
    center_target,
    decode_status_histogram,
    fuzz_all,
    fuzz_target,
    local_target,
    wheel_target,
)

DB = get_database()
DBC_IDS = [s.frame_id for s in DB.messages]
frame_ids = st.one_of(st.integers(0, 0x7FF), st.sampled_from(DBC_IDS))
payloads = st.binary(min_size=0, max_size=32)


def _authentic(fid: int, data: bytes) -> bytes:
    spec = DB.by_id.get(fid)
    if spec is None or len(data) != spec.dlc:
        return data
    i = spec.crc_byte_index
    return data[:i] + bytes((e2e_crc(spec.data_id, data, i),)) + data[i + 1:]


@settings(max_examples=400, deadline=None)
@given(fid=frame_ids, data=payloads, fix_crc=st.booleans())
def test_codec_never_raises_and_good_frames_are_in_range(fid: int, data: bytes,
                                                         fix_crc: bool) -> None:
    raw = _authentic(fid, data) if fix_crc else data
    d = Decoder().decode(fid, raw)
    if d.ok:
        for sig, lo, hi, tol in DB.ranges(d.name):
            v = float(d.signals[sig])
            assert math.isfinite(v) and lo - tol <= v <= hi + tol


frame_lists = st.lists(st.tuples(frame_ids, payloads, st.booleans(), st.integers(0, 60_000_000)),
                       min_size=1, max_size=60)


@settings(max_examples=150, deadline=None)
@given(frames=frame_lists)
def test_ecu_input_paths_keep_actuator_commands_finite_and_limited(frames: list) -> None:
    targets = [CodecTarget(), wheel_target("FR"), local_target("FR"), local_target("RL"),
               center_target()]
    now = 0
    for fid, data, fix, dt in frames:
        now += dt
        raw = _authentic(fid, data) if fix else data
        for t in targets:
            for _, value, limit in t.feed(fid, raw, now):  # must not raise
                assert math.isfinite(value) and abs(value) <= limit


def test_authentic_frames_have_the_real_length_and_a_valid_mac() -> None:
    wheel = wheel_target("FR")
    wheel.feed(0x700, bytes(8), 0)  # its own sensor frame of cycle 0 went out
    src = FrameSource(5, wheel.rx_ids, wheel.authentic)
    statuses = [wheel.decoder.decode(*src.frame()).status.value for _ in range(400)]
    assert "ok" in statuses and "bad_mac" in statuses and "bad_crc" in statuses
    frames = [src.frame() for _ in range(600)]
    real = sum(1 for f, d in frames if f in DB.by_id and len(d) == DB.by_id[f].dlc)
    assert real > 0.6 * len(frames)  # most at the real length (12-32 bytes for FD ones)
    assert any(len(d) > 8 for _f, d in frames)


def test_generator_mix_reaches_every_decoder_outcome() -> None:
    hist = decode_status_histogram(5000, seed=1)
    assert all(hist[k] > 0 for k in ("ok", "unknown_id", "bad_dlc", "bad_crc",
                                     "out_of_range", "skipped"))


def test_harness_counts_escapes_and_violations() -> None:
    class Bad:
        name = "bad"
        rx_ids = (0x80,)

        def __init__(self) -> None:
            self.n = 0

        def feed(self, fid: int, data: bytes, now_ns: int) -> list:
            self.n += 1
            if self.n % 2:
                raise RuntimeError("boom")
            return [("ForceCmd", math.nan, 10.0), ("ForceCmd", 11.0, 10.0)]

    r = fuzz_target(Bad(), 100)
    assert (r.escapes, r.violations, r.outputs) == (50, 100, 100) and "boom" in r.first_problem


def test_short_campaign_over_all_targets_is_clean_and_reaches_the_valid_path() -> None:
    results = fuzz_all(3000, seed=7)
    assert {r.target for r in results} >= {"codec", "wheel_fr", "local_rl", "center"}
    assert all(r.escapes == 0 and r.violations == 0 for r in results)
    assert all(r.outputs > 0 for r in results)  # the paths were actually exercised
    # authentic frames of the real length (MAC and CRC valid) got through: some frames
    # were applied by every target (a wheel's command, a local's command, the targets)
    assert all(r.applied > 0 for r in results), {r.target: r.applied for r in results}
    assert FrameSource(3).frame() == FrameSource(3).frame()  # reproducible
