"""A test that needs a capability skips without it, but fails where FOURWICS_REQUIRE (set
by .ci/run) lists it: CI cannot pass with the MicroPython, Dask or gcc test skipped."""

from __future__ import annotations

from collections.abc import Callable

import pytest


def test_a_listed_capability_fails_a_missing_one_skips(
        require: Callable[[str, str | None], None], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FOURWICS_REQUIRE", "micropython, dask,gcc")
    with pytest.raises(pytest.fail.Exception, match="dask must run here"):
        require("dask", "the cluster extra is missing")
    with pytest.raises(pytest.skip.Exception, match="no vcan0"):
        require("vcan", "no vcan0")
    require("gcc", None)  # there: the test goes on
    monkeypatch.delenv("FOURWICS_REQUIRE")
    with pytest.raises(pytest.skip.Exception):
        require("dask", "the cluster extra is missing")
