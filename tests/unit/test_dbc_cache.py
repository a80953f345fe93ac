"""The compiled DBC cache: a hit gives the same codec as a parse, an edited DBC or a bad
entry is never read, and an unwritable cache only costs time."""

from __future__ import annotations

import shutil
from pathlib import Path

import cantools
import pytest

from firmware_py.comm import codec, dbc_cache

SIGNAL_LINE = ' SG_ ForceCmd : 16|16@1- (0.2,0) [-6000|6000] "N" WHEEL_FR,LOGGER'


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "cache"
    monkeypatch.setenv("FOURWICS_CACHE_DIR", str(d))
    monkeypatch.delenv("FOURWICS_DBC_CACHE", raising=False)
    return d


def _dbc(tmp_path: Path, name: str = "copy.dbc") -> Path:
    path = tmp_path / name
    shutil.copy(codec.DBC_PATH, path)
    return path


def _load(path: Path) -> codec.CanDatabase:
    return codec._load.__wrapped__(path)  # type: ignore[attr-defined]  # no in-process cache


def _key(path: Path) -> str:
    return dbc_cache.entry_key(path.read_bytes(), cantools.__version__)


def _frames(db: codec.CanDatabase) -> list[tuple[int, bytes]]:
    enc = codec.Encoder(db=db)
    return [enc.encode(s.name, codec.example_signals(s.name, 0.37), strict=False)
            for s in db.messages]


def test_a_hit_gives_the_frames_of_a_fresh_parse(cache: Path, tmp_path: Path) -> None:
    path = _dbc(tmp_path)
    assert dbc_cache.load(_key(path)) is None
    fresh = _load(path)
    entries = list(cache.glob("*.pickle"))
    assert len(entries) == 1
    assert dbc_cache.load(_key(path)) is not None
    cached = _load(path)
    assert cached.db is not fresh.db
    assert [s.plan for s in cached.messages] == [s.plan for s in fresh.messages]
    reference = codec.CanDatabase(cantools.database.load_file(str(path)), path, "cantools")
    assert _frames(cached) == _frames(fresh) == _frames(reference)
    assert cached.bitrate_bps == fresh.bitrate_bps == 500_000


def test_an_edited_dbc_is_not_read_from_the_old_entry(cache: Path, tmp_path: Path) -> None:
    path = _dbc(tmp_path)
    before = _load(path)
    text = path.read_text()
    assert SIGNAL_LINE in text
    path.write_text(text.replace(SIGNAL_LINE, SIGNAL_LINE.replace("6000|6000", "5000|5000"), 1))
    after = _load(path)
    assert len(list(cache.glob("*.pickle"))) == 2
    force = {s.name: s for s in after.spec("LocalCmd_FR").signals}["ForceCmd"]
    assert force.maximum == 5000.0
    assert {s.name: s for s in before.spec("LocalCmd_FR").signals}["ForceCmd"].maximum == 6000.0
    enc = codec.Encoder(db=after)
    sig = dict(codec.example_signals("LocalCmd_FR", 0.5), ForceCmd=5800.0)
    _fid, data = enc.encode("LocalCmd_FR", sig, strict=False)  # saturated at the new max
    assert codec.Decoder(db=after).decode(0x80, data).signals["ForceCmd"] == 5000.0


@pytest.mark.parametrize("damage", ["truncate", "flip", "other key"])
def test_a_bad_entry_is_a_miss_and_is_rewritten(cache: Path, tmp_path: Path,
                                                damage: str) -> None:
    path = _dbc(tmp_path)
    fresh = _load(path)
    (entry,) = cache.glob("*.pickle")
    blob = entry.read_bytes()
    if damage == "truncate":
        entry.write_bytes(blob[:100])
    elif damage == "flip":
        entry.write_bytes(blob[:-1] + bytes((blob[-1] ^ 1,)))
    else:  # a good entry of another key under this key's name
        other = _dbc(tmp_path, "other.dbc")
        other.write_text(other.read_text() + "\n")
        _load(other)
        (o,) = (p for p in cache.glob("*.pickle") if p != entry)
        entry.write_bytes(o.read_bytes())
    assert dbc_cache.load(_key(path)) is None
    again = _load(path)
    assert _frames(again) == _frames(fresh)
    assert dbc_cache.load(_key(path)) is not None  # rewritten


def test_an_unwritable_cache_leaves_the_codec_working(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would be")
    monkeypatch.setenv("FOURWICS_CACHE_DIR", str(blocker))
    path = _dbc(tmp_path)
    assert dbc_cache.store(_key(path), None, {}) is False
    db = _load(path)
    assert _frames(db) == _frames(codec.get_database())
    assert dbc_cache.load(_key(path)) is None


def test_the_cache_can_be_turned_off(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FOURWICS_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setenv("FOURWICS_DBC_CACHE", "0")
    assert dbc_cache.cache_dir() is None
    _load(_dbc(tmp_path))
    assert not (tmp_path / "c").exists()
    monkeypatch.delenv("FOURWICS_CACHE_DIR")
    monkeypatch.setenv("FOURWICS_DBC_CACHE", "1")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert dbc_cache.cache_dir() == tmp_path / "xdg" / "fourwics"
