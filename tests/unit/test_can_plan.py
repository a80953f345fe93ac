"""Codec plan against cantools, the reference: every message of dbc/fourwics.dbc and of a
CAN FD test DBC (12..64 bytes, Motorola, signals beyond byte 8, value tables, integer
and negative scales, offsets, IEEE floats, a 29-bit id, a CRC in the last byte).

Bytes equal cantools' ``Message.encode(values, scaling=True, padding=False,
strict=False)`` (the E2E CRC byte filled in), values and types equal
``Message.decode_simple(data, decode_choices=False)``; the project codec gives the same
frames, statuses and errors on the plan as on cantools (``engine="cantools"``),
including range edges, values just outside (saturation), ties at .5 raw and NaN.
"""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path
from typing import Any

import pytest
from cantools.database.can import Database, Message
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.comm import codec
from firmware_py.comm import plan as rt
from firmware_py.comm import plan_build as pb
from firmware_py.comm.e2e import e2e_crc

# the CAN FD test DBC (also run under MicroPython by tests/process)
FD_PATH = Path(__file__).resolve().parents[1] / "data" / "fd_test.dbc"
FD_DBC = FD_PATH.read_text()


FD_DB: Database = codec.get_database(FD_PATH).db
OURS: Database = codec.get_database().db
CASES = [(m, pb.build_message(m)) for db in (OURS, FD_DB) for m in db.messages]
IDS = [m.name for m, _ in CASES]


def _reference_bytes(m: Message, mp: tuple, values: dict[str, Any]) -> bytes:
    raw = m.encode(values, scaling=True, padding=False, strict=False)
    i = mp[rt.M_CRC]
    return raw if i < 0 else raw[:i] + bytes((rt.e2e_crc(mp, raw),)) + raw[i + 1:]


def _same(a: Any, b: Any) -> bool:
    """Equal value and type (NaN equals NaN; -0.0 differs from 0.0)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a)
                                                     == math.copysign(1, b))
    return bool(a == b)


def _raw_limits(sig: tuple) -> tuple[int, int]:
    n = sig[rt.S_LEN]
    return (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig[rt.S_SIGNED] else (0, (1 << n) - 1)


def _value(sig: tuple, wild: bool = False) -> st.SearchStrategy[Any]:
    """Physical values of one signal: grid points, .5 ties, range edges and just outside,
    uniform floats, value-table names; ``wild`` adds far outside, NaN and infinities."""
    scale, offset, lo, hi = sig[rt.S_SCALE], sig[rt.S_OFFSET], sig[rt.S_MIN], sig[rt.S_MAX]
    kind = sig[rt.S_KIND]
    if kind >= rt.K_FLOAT32:
        parts = [st.floats(lo, hi, width=32 if kind == rt.K_FLOAT32 else 64),
                 st.sampled_from([lo, hi, 0.0, -0.0])]
    else:
        rmin, rmax = _raw_limits(sig)
        tol = abs(scale) * 1e-6
        parts = [
            st.integers(rmin, rmax).map(lambda r: rt.physical(sig, r)),
            st.integers(rmin, rmax - 1).map(lambda r: (r + 0.5) * scale + offset),
            st.sampled_from([lo, hi, lo - tol / 2, hi + tol / 2, lo - 2 * tol, hi + 2 * tol,
                             lo - abs(scale), hi + abs(scale), math.nextafter(lo, -math.inf),
                             math.nextafter(hi, math.inf)]),
            st.floats(lo, hi),
        ]
        if kind in (rt.K_IDENTITY, rt.K_INT_LINEAR):
            parts.append(st.integers(int(math.ceil(lo)), int(math.floor(hi))))
    if wild:
        parts.append(st.sampled_from([math.nan, math.inf, -math.inf, 1e12, -1e12]))
    return st.one_of(parts)


def _values(mp: tuple, wild: bool = False) -> st.SearchStrategy[list[Any]]:
    return st.tuples(*(_value(s, wild) for s in mp[rt.M_SIGNALS])).map(list)


def _outcome(fn: Any, *args: Any) -> tuple[str, Any]:
    try:
        return "ok", bytes(fn(*args))
    except (OverflowError, ValueError) as exc:
        return "error", type(exc).__name__


@pytest.mark.parametrize(("m", "mp"), CASES, ids=IDS)
def test_encode_equals_cantools(m: Message, mp: tuple) -> None:
    fast = pb.Specialized(mp)
    names = [s.name for s in m.signals]

    @settings(max_examples=80, deadline=None)
    @given(values=_values(mp))
    def check(values: list[Any]) -> None:
        if mp[rt.M_CRC_SIGNAL] >= 0:
            values[mp[rt.M_CRC_SIGNAL]] = 0  # filled in by the plan (its value is ignored)
        want = _outcome(_reference_bytes, m, mp, dict(zip(names, values, strict=True)))
        assert _outcome(rt.encode_into, mp, list(values), bytearray(mp[rt.M_LEN])) == want
        assert _outcome(fast.encode, list(values), bytearray(mp[rt.M_LEN])) == want
        if want[0] == "ok":
            d = {n: v for n, v in zip(names, values, strict=True) if n != pb.CRC_SIGNAL}
            assert rt.encode(mp, d) == want[1]

    check()


@pytest.mark.parametrize(("m", "mp"), CASES, ids=IDS)
def test_decode_equals_cantools(m: Message, mp: tuple) -> None:
    fast = pb.Specialized(mp)
    n = len(mp[rt.M_SIGNALS])

    @settings(max_examples=80, deadline=None)
    @given(data=st.binary(min_size=m.length, max_size=m.length))
    def check(data: bytes) -> None:
        want = m.decode_simple(data, decode_choices=False)
        out: list[Any] = [None] * n
        out2: list[Any] = [None] * n
        bad = rt.decode_into(mp, data, out)
        assert fast.decode(data, out2) == bad
        for s, a, b in zip(m.signals, out, out2, strict=True):
            assert _same(a, want[s.name]) and _same(b, want[s.name]), (s.name, a, b)
        assert bad == len(rt.out_of_range(mp, out))
        with_names = m.decode_simple(data, decode_choices=True)
        mine = rt.decode(mp, data, choices=True)
        assert mine.keys() == with_names.keys()
        for k, ref in with_names.items():  # a NamedSignalValue equals its name
            assert mine[k] == ref if isinstance(mine[k], str) else _same(mine[k], ref), k
        if mp[rt.M_CRC] >= 0:
            assert fast.crc(data) == rt.e2e_crc(mp, data)
            assert rt.crc_ok(mp, data) == (rt.e2e_crc(mp, data) == data[mp[rt.M_CRC]])

    check()


NAMED = [c for c in CASES if any(s.choices for s in c[0].signals)]


@pytest.mark.parametrize(("m", "mp"), NAMED, ids=[m.name for m, _ in NAMED])
def test_value_table_names_encode_like_cantools(m: Message, mp: tuple) -> None:
    sigs = mp[rt.M_SIGNALS]
    named = [i for i, s in enumerate(sigs) if s[rt.S_CHOICES]]

    @settings(max_examples=40, deadline=None)
    @given(values=_values(mp), pick=st.data())
    def check(values: list[Any], pick: st.DataObject) -> None:
        if mp[rt.M_CRC_SIGNAL] >= 0:
            values[mp[rt.M_CRC_SIGNAL]] = 0
        d = {s[rt.S_NAME]: v for s, v in zip(sigs, values, strict=True)}
        for i in named:
            table = sigs[i][rt.S_CHOICES]
            d[sigs[i][rt.S_NAME]] = pick.draw(st.sampled_from(sorted(table.values())))
        want = _outcome(_reference_bytes, m, mp, d)
        d.pop(pb.CRC_SIGNAL)
        assert _outcome(rt.encode, mp, d) == want

    check()


def test_plan_layout_of_a_motorola_signal() -> None:
    # Speed 23|16@0+: MSB bit 7 of byte 2, LSB bit 0 of byte 3 (low byte last)
    sig = next(s for s in pb.build_message(FD_DB.get_message_by_name("Fd16Moto"))[rt.M_SIGNALS]
               if s[rt.S_NAME] == "Speed")
    assert sig[rt.S_PIECES] == (3, 0, 0xFF, 0, 2, 0, 0xFF, 8)
    assert sig[rt.S_BIG_ENDIAN] == 1
    # Intel 12 bits from bit 12: the high nibble of byte 1, then all of byte 2
    assert pb.pieces(12, 12, False) == (1, 4, 0xF, 0, 2, 0, 0xFF, 4)


def test_raw_bounds_are_the_physical_acceptance() -> None:
    for _, mp in CASES:
        for s in mp[rt.M_SIGNALS]:
            if s[rt.S_KIND] >= rt.K_FLOAT32:
                assert s[rt.S_RAW_LO] is None
                continue
            lo, hi = s[rt.S_RAW_LO], s[rt.S_RAW_HI]
            rmin, rmax = _raw_limits(s)
            for r in {lo - 1, lo, hi, hi + 1, rmin, rmax}:
                if rmin <= r <= rmax:
                    inside = s[rt.S_LO] <= rt.physical(s, r) <= s[rt.S_HI]
                    assert inside == (lo <= r <= hi), (s[rt.S_NAME], r)


# -- the project codec: plan engine against the cantools engine --------------------------
CODEC_DBS = {
    "fourwics": (codec.get_database(), codec.get_database(engine="cantools")),
    "fd": (codec.get_database(FD_PATH), codec.get_database(FD_PATH, engine="cantools")),
}
CODEC_CASES = [(label, spec.name) for label, (db, _) in CODEC_DBS.items() for spec in db.messages]


def _result(fn: Any, *args: Any, **kwargs: Any) -> tuple[str, Any]:
    try:
        return "ok", fn(*args, **kwargs)
    except codec.CodecError as exc:
        return type(exc).__name__, str(exc)


@pytest.mark.parametrize(("label", "name"), CODEC_CASES, ids=[n for _, n in CODEC_CASES])
def test_codec_encode_same_on_both_engines(label: str, name: str) -> None:
    dbs = CODEC_DBS[label]
    spec = dbs[0].spec(name)
    app = [s for s in spec.plan[rt.M_SIGNALS] if s[rt.S_CHECKED]]

    @settings(max_examples=60, deadline=None)
    @given(values=st.tuples(*(_value(s, wild=True) for s in app)), strict=st.booleans(),
           counter=st.integers(0, 15))
    def check(values: tuple[Any, ...], strict: bool, counter: int) -> None:
        sig = {s[rt.S_NAME]: v for s, v in zip(app, values, strict=True)}
        tx = [codec.TxCounters(), codec.TxCounters()]
        for t in tx:
            for _ in range(counter):
                t.advance(name)
        got = [_result(codec.encode, name, sig, t, strict=strict, db=d)
               for d, t in zip(dbs, tx, strict=True)]
        assert got[0] == got[1]
        assert tx[0].peek(name) == tx[1].peek(name)
        explicit = sig | {codec.COUNTER_SIGNAL: counter}
        assert (_result(codec.encode, spec.frame_id, explicit, strict=strict, db=dbs[0])
                == _result(codec.encode, spec.frame_id, explicit, strict=strict, db=dbs[1]))

    check()


@pytest.mark.parametrize("label", sorted(CODEC_DBS))
def test_codec_decode_same_on_both_engines(label: str) -> None:
    plan_db, ref_db = CODEC_DBS[label]

    @settings(max_examples=200, deadline=None)
    @given(frames=st.lists(st.tuples(st.sampled_from(plan_db.messages), st.binary(max_size=64),
                                     st.integers(0, 3)), min_size=1, max_size=8))
    def check(frames: list[tuple[codec.MessageSpec, bytes, int]]) -> None:
        rx = [codec.RxCounters(), codec.RxCounters()]
        for spec, raw, how in frames:
            data = (raw + bytes(64))[:spec.dlc] if how else raw  # mostly the right DLC
            if how >= 2:  # a good CRC
                i = spec.crc_byte_index
                data = data[:i] + bytes((e2e_crc(spec.data_id, data, i),)) + data[i + 1:]
            a = codec.decode(spec.frame_id, data, rx[0], db=plan_db)
            b = codec.decode(spec.frame_id, data, rx[1], db=ref_db)
            assert (a.name, a.frame_id, a.status, a.counter, a.lost, a.out_of_range) == (
                b.name, b.frame_id, b.status, b.counter, b.lost, b.out_of_range)
            assert a.signals.keys() == b.signals.keys()
            assert all(_same(a.signals[k], b.signals[k]) for k in a.signals), spec.name

    check()


def test_codec_error_edges_same_on_both_engines() -> None:
    sig = codec.example_signals("LocalCmd_FR")
    less = {k: v for k, v in sig.items() if k != "Mode"}
    cases = [sig | {"ForceCmd": 6000.0 + 0.2 * 1e-6 / 2}, sig | {"ForceCmd": 6000.0001},
             sig | {"ForceCmd": -math.inf}, sig | {"ForceCmd": math.nan}, sig | {"Mode": 4},
             less, sig | {"Typo": 1}, less | {"Typo": 1}, sig | {"AliveCounter": 3}]
    for values in cases:
        for strict in (True, False):
            got = [_result(codec.encode, "LocalCmd_FR", values, codec.TxCounters(),
                           strict=strict, db=d) for d in CODEC_DBS["fourwics"]]
            assert got[0] == got[1], (values, strict, got)
    saturated = codec.encode("LocalCmd_FR", sig | {"ForceCmd": 1e9}, strict=False,
                             counters=codec.TxCounters())
    assert saturated == codec.encode("LocalCmd_FR", sig | {"ForceCmd": 6000.0},
                                     codec.TxCounters())


def test_fast_decoded_equals_the_dataclass() -> None:
    d = codec._decoded("LocalCmd_FR", 0x80, codec.DecodeStatus.SKIPPED, {"a": 1.0}, 3, 2, ("x",))
    ref = codec.Decoded("LocalCmd_FR", 0x80, codec.DecodeStatus.SKIPPED, {"a": 1.0}, 3, 2, ("x",))
    assert d == ref and repr(d) == repr(ref) and d.ok and hash(d.status) == hash(ref.status)
    assert set(vars(d)) == {f for f in codec.Decoded.__dataclass_fields__}
    with pytest.raises(AttributeError):
        d.lost = 0  # type: ignore[misc]


def test_unknown_engine_is_refused() -> None:
    with pytest.raises(ValueError, match="engine"):
        codec.get_database(engine="bitstruct")


# -- the emitted portable module -----------------------------------------------------------
def test_emitted_module_reproduces_the_plan_and_its_functions(tmp_path: Path) -> None:
    plan = pb.build_plan(FD_DB) + pb.build_plan(OURS)
    (tmp_path / "fd_plan.py").write_text(pb.emit_module(plan, source="a test DBC",
                                                        dbc_text=FD_DBC, specialized=True))
    (tmp_path / "plan.py").write_text(Path(rt.__file__).read_text())
    sys.path.insert(0, str(tmp_path))
    try:
        mod = importlib.import_module("fd_plan")
        runtime = importlib.import_module("plan")
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("fd_plan", None)
        sys.modules.pop("plan", None)
    assert plan == mod.MESSAGES
    mod.verify()  # the float literals parsed to CPython's doubles
    assert "DBC SHA-256" in (mod.__doc__ or "")
    for (m, _), mp in zip([(m, 0) for db in (FD_DB, OURS) for m in db.messages], plan,
                          strict=True):
        crc, dec, enc = mod.FUNCTIONS[mp[rt.M_ID]]
        values = [rt.physical(s, 1) if s[rt.S_KIND] < rt.K_FLOAT32 else 1.5
                  for s in mp[rt.M_SIGNALS]]
        names = [s.name for s in m.signals]
        want = _reference_bytes(m, mp, dict(zip(names, values, strict=True)))
        assert bytes(enc(values, bytearray(m.length))) == want
        assert bytes(runtime.encode_into(mp, values, bytearray(m.length))) == want
        out: list[Any] = [None] * len(values)
        dec(want, out)
        crc_signal = mp[rt.M_CRC_SIGNAL]
        assert all(_same(a, b) for i, (a, b) in enumerate(zip(out, values, strict=True))
                   if i != crc_signal)
        if crc_signal >= 0:
            assert crc(want) == want[mp[rt.M_CRC]] == out[crc_signal]


def test_lookup_helpers_of_the_runtime() -> None:
    plan = pb.build_plan(OURS)
    assert rt.by_id(plan)[0x80][rt.M_NAME] == "LocalCmd_FR"
    msg = rt.by_name(plan)["LocalCmd_FR"]
    assert msg[rt.M_ID] == 0x80 and msg[rt.M_LEN] == 12 and msg[rt.M_CRC] == 0
    i = rt.signal_index(msg, "ForceCmd")
    assert msg[rt.M_SIGNALS][i][rt.S_NAME] == "ForceCmd" and i == 3
    assert msg[rt.M_SIGNALS][msg[rt.M_COUNTER]][rt.S_NAME] == "AliveCounter"
    with pytest.raises(ValueError, match="no signal"):
        rt.signal_index(msg, "Nope")
    with pytest.raises(ValueError, match="not given"):
        rt.encode(msg, {"AliveCounter": 1})
