"""Byte identity of the offline runner: every frame of a short 4WICS run on the codec's
compiled plan equals the frame of the same run on cantools' encode/decode (the reference
engine), and so do the ride metrics."""

from __future__ import annotations

from typing import Any

import pytest

from firmware_py.comm import codec
from hil.sim.offline import SimConfig, result_metrics, run_offline


def _run(scenario: str, controller: str) -> tuple[list[tuple[int, str, int, bytes]], Any]:
    frames: list[tuple[int, str, int, bytes]] = []
    # the same keys in both runs (the bytes are compared): the public set, by name
    res = run_offline(SimConfig(scenario=scenario, controller=controller, duration_s=1.0,
                                development_keys=True),
                      on_frame=lambda t, sender, fid, data: frames.append((t, sender, fid, data)))
    return frames, result_metrics(res)


@pytest.mark.parametrize(("scenario", "controller"), [("c-road", "4wics"),
                                                      ("bump", "centralized")])
def test_runner_frames_equal_the_cantools_reference(monkeypatch: pytest.MonkeyPatch,
                                                    scenario: str, controller: str) -> None:
    frames, metrics = _run(scenario, controller)
    real = codec.get_database

    def reference(path: Any = None, *, engine: str = "plan") -> codec.CanDatabase:
        return real(path, engine="cantools")

    monkeypatch.setattr(codec, "get_database", reference)
    ref_frames, ref_metrics = _run(scenario, controller)
    assert codec.Encoder().db.engine == "cantools"  # the reference really ran
    assert len(frames) > 500
    assert {f[2] for f in frames} >= {codec.frame_id_of("LocalCmd_FR")
                                      if controller == "4wics"
                                      else codec.frame_id_of("CentralCmd_FR")}
    assert frames == ref_frames
    assert metrics == ref_metrics
