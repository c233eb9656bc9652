"""franky-sim on loopback (a fresh simulator per test: a reflex or a kill must not leak), and
camera videos recorded by ``assistron run`` for the file-backed cameras."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from assistron.robots.franky_sim import FrankySim
from robots.helpers import HOST


@pytest.fixture
def franky_sim() -> Iterator[FrankySim]:
    sim = FrankySim(host=HOST).start()
    try:
        yield sim
    finally:
        sim.stop()


@pytest.fixture
def traced(tmp_path, request) -> Iterator[FrankySim]:
    """franky-sim recording its own arm (``FrankySim(trace=...)``); an indirect parameter is
    the emulated FR3 communication reflex in ms (None: franky-sim as published)."""
    reflex = getattr(request, "param", None)
    sim = FrankySim(host=HOST, trace=tmp_path / "arm.bin", communication_reflex_ms=reflex).start()
    try:
        yield sim
    finally:
        sim.stop()


@pytest.fixture(scope="session")
def recorded_videos(tmp_path_factory) -> dict[str, Path]:
    """``exterior`` / ``wrist`` mp4 files of a 2 s simulated run, as ``assistron run`` records
    them (LeRobotDataset v3 videos, H.264)."""
    out = tmp_path_factory.mktemp("recorded")
    cmd = [
        str(Path(sys.executable).parent / "assistron"),
        "run",
        "--method",
        "direct",
        "--device",
        "scripted",
        "--no-voice",
        "--seconds",
        "2",
        "--fast",
        "--viewer",
        "off",
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    videos = {
        v: next((out / "dataset" / "videos").glob(f"observation.images.{v}/*/*.mp4"))
        for v in ("exterior", "wrist")
    }
    return videos
