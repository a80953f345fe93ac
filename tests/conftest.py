"""Shared fixtures."""

from __future__ import annotations

import pytest

import hil.harness.orchestrator as orch


@pytest.fixture
def no_processes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fail a test that starts a node process; the names it tried to start."""
    started: list[str] = []

    def refuse(name: str, *args: object, **kwargs: object) -> None:
        started.append(name)
        raise AssertionError(f"process {name} started despite bad input")

    monkeypatch.setattr(orch, "start_child", refuse)
    return started
