"""Shared fixtures."""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest

import hil.harness.orchestrator as orch

# capabilities a run must have (comma-separated, e.g. "micropython,dask,gcc"; .ci/run sets
# them): a test that needs a listed one fails when it is missing instead of skipping
REQUIRE_ENV = "FOURWICS_REQUIRE"


@pytest.fixture
def require() -> Callable[[str, str | None], None]:
    """``require(capability, missing)``: ``missing`` (why the capability is not here, None
    when it is) skips the test, or fails it when :data:`REQUIRE_ENV` lists the capability."""
    def check(capability: str, missing: str | None) -> None:
        if missing is None:
            return
        wanted = {c.strip() for c in os.environ.get(REQUIRE_ENV, "").split(",")}
        if capability in wanted:
            pytest.fail(f"{capability} must run here ({REQUIRE_ENV}) but: {missing}",
                        pytrace=False)
        pytest.skip(missing)

    return check


@pytest.fixture
def no_processes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fail a test that starts a node process; the names it tried to start."""
    started: list[str] = []

    def refuse(name: str, *args: object, **kwargs: object) -> None:
        started.append(name)
        raise AssertionError(f"process {name} started despite bad input")

    monkeypatch.setattr(orch, "start_child", refuse)
    return started
