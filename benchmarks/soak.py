"""Soak: ``assistron run`` for an hour with a scripted gamepad; memory, tick rate and the log,
minute by minute. On demand, not in CI.

The command's own code runs (``assistron.app.cli.main(["run", ...])`` in this process): the system
:func:`assistron.assembly.system.build_system` makes (Assistron, the shipped embedded policy and
detector, DLS IK, safety, recording on, 1 torch thread, the detector only when it can change the
mode), paced to 15 Hz by :class:`assistron.assembly.realtime.RealtimeRunner` (``--fast``: the same
number of control periods, unpaced), the JSON-lines log and the LeRobot-layout dataset. The gamepad
is a :class:`~assistron.teleop.devices.ScriptedTeleop` looping a person who lets the robot work,
nudges the stick forward and back, grasps and releases (``run._device`` replaced, as the tests
do). The episode cut is the soak's length, so it is one episode of ``--minutes``.

A monitor thread samples, at the first tick and then every ``--every`` seconds: resident memory
(VmRSS), control periods so far, how many of them the robot side coasted (the loop was late),
the load average. At the end: the JSONL is read back against the loop's records (every tick,
in order, every line parsing), the dataset episode's frame count, and the memory the run keeps
by design per tick (the loop's records, the writer's buffered columns) is estimated, so that
growth from retention can be told from a leak.

Writes ``benchmarks/results/soak.json``. On a shared machine::

    nice -n 10 .venv/bin/python benchmarks/soak.py --minutes 60
"""

from __future__ import annotations

import argparse
import ast
import itertools
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "soak.json"


def rss_mb() -> float:
    """Resident set size of this process (VmRSS), MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def scripted_frames() -> list:
    """One 25-second block a person repeats: wait, nudge forward, grasp, wait, nudge back,
    release."""
    from assistron.teleop.mapping import axes_from_controls as ax

    idle = ax()
    block = [idle] * 75 + [ax(left=(0.3, 0.6))] * 30 + [idle] * 30 + [ax(pressed=("a",))] * 11
    block += [idle] * 30 + [ax(left=(-0.3, -0.6))] * 30 + [idle] * 30 + [ax(pressed=("b",))] * 11
    return block + [idle] * 128


def retention(ticks: int = 1500) -> dict[str, Any]:
    """Bytes per control period the run keeps by design, measured with :mod:`tracemalloc` on
    the same system (recording on, unpaced): the loop's records and events, the dataset
    writer's buffered columns, the runner's tick times; and what stays after they are dropped
    (a leak in Python objects would show there; memory outside Python's allocator does not)."""
    import gc
    import tracemalloc

    import torch

    from assistron.app import run
    from assistron.assembly.realtime import RealtimeRunner
    from assistron.assembly.system import build_system
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput

    torch.set_num_threads(1)
    config = run.system_config_of(["--seconds", "3600"])
    frames = scripted_frames()
    pad = ScriptedTeleop(frames, on_end="loop")
    system = build_system(config, lambda env: PersonInput(pad))
    loop = system.loop
    loop.reset(seed=0)
    with tempfile.TemporaryDirectory(prefix="assistron-retention-") as tmp:
        writer = run._episode_writer(Path(tmp) / "dataset")
        runner = RealtimeRunner(loop, fast=True)

        def tick() -> None:
            obs = loop.obs
            images = run._frame_images(obs)
            for rec in runner.tick():
                writer.add_frame(run._frame(obs, images, rec))

        for _ in range(50):  # warm: the first plans, renderers, encoders
            tick()
        gc.collect()
        tracemalloc.start()
        base, n0 = tracemalloc.get_traced_memory()[0], loop.ticks
        for _ in range(ticks):
            tick()
        periods = loop.ticks - n0

        def drop(what: Callable[[], None]) -> float:
            before = tracemalloc.get_traced_memory()[0]
            what()
            gc.collect()
            return (before - tracemalloc.get_traced_memory()[0]) / periods

        gc.collect()
        total = (tracemalloc.get_traced_memory()[0] - base) / periods
        out = {
            "periods": periods,
            "total_traced": total,
            "loop_records": drop(loop.records.clear),
            "loop_events": drop(loop.events.clear),
            "writer_buffer": drop(lambda: writer._buffer.clear()),
            "runner_tick_ms": drop(runner.stats.tick_ms.clear),
        }
        out["remaining_after_dropping_them"] = (tracemalloc.get_traced_memory()[0] - base) / periods
        tracemalloc.stop()
        writer.discard_episode()
        writer.close()
    system.close()
    return out


class Monitor(threading.Thread):
    """Samples memory, progress and load while the run goes on."""

    def __init__(self, every_s: float) -> None:
        super().__init__(daemon=True)
        self.every_s = every_s
        self.loop: Any = None
        self.samples: list[dict[str, Any]] = []
        self.stop = threading.Event()
        self._coasted, self._last_t = 0, -1.0

    def sample(self) -> dict[str, Any]:
        # the loop keeps a window of >= 900 records (a minute): every period since the last
        # sample (every_s <= 60 s) is still in it
        records = list(self.loop.records) if self.loop is not None else []
        n = self.loop.ticks if self.loop is not None else 0
        for r in records:
            if r.t > self._last_t:
                self._coasted += "robot side" in r.reason
        self._last_t = records[-1].t if records else self._last_t
        row = {
            "wall_s": time.monotonic() - self.t0,
            "rss_mb": rss_mb(),
            "periods": n,
            "coasted": self._coasted,
            "load_1min": os.getloadavg()[0],
        }
        self.samples.append(row)
        return row

    def run(self) -> None:
        self.t0 = time.monotonic()
        while not self.stop.is_set() and (self.loop is None or not self.loop.records):
            time.sleep(0.2)
        self.t0 = time.monotonic()  # the clock starts at the first tick
        self.sample()
        while not self.stop.wait(self.every_s):
            self.sample()


class Capture(logging.Handler):
    """Keeps ``assistron.app.run``'s messages: the real-time summary and a count of the rest."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.count, self.summary, self.last = 0, None, []

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        self.count += 1
        if msg.startswith("real time: "):
            self.summary = ast.literal_eval(msg[len("real time: ") :])
        self.last = [*self.last[-4:], msg]


def check_log(path: Path, records: list, ticks: int) -> dict[str, Any]:
    """The JSONL against the loop: one line per period, each whole, ending with the loop's
    record window (the latest ticks it keeps in memory) in order."""
    text = path.read_text()
    lines = text.splitlines()
    bad = 0
    ts = []
    for line in lines:
        try:
            ts.append(json.loads(line)["t"])
        except (ValueError, KeyError):
            bad += 1
    want = [r.t for r in records]
    same = len(ts) == ticks and ts[len(ts) - len(want) :] == want
    in_order = all(a < b for a, b in itertools.pairwise(ts))
    return {
        "lines": len(lines),
        "loop_ticks": ticks,
        "records_in_memory": len(records),
        "unreadable_lines": bad,
        "ends_with_newline": text.endswith("\n"),
        "same_ticks_in_order": same and in_order,
        "complete": bad == 0 and same and in_order and text.endswith("\n"),
    }


def soak(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    import torch

    import assistron.assembly.system
    from assistron.app import cli, run
    from assistron.recording import EpisodeReader
    from assistron.teleop.devices import ScriptedTeleop

    torch.set_num_threads(1)
    frames = scripted_frames()
    run._device = lambda a: ScriptedTeleop(frames, on_end="loop")
    monitor, built, writers = Monitor(args.every), [], []
    real_build, real_writer = assistron.assembly.system.build_system, run._episode_writer

    def build(*a: Any, **kw: Any) -> Any:  # observe the system the command builds
        built.append(real_build(*a, **kw))
        monitor.loop = built[-1].loop
        return built[-1]

    assistron.assembly.system.build_system = build
    run._episode_writer = lambda root: writers.append(real_writer(root)) or writers[-1]
    capture = Capture()
    logging.getLogger("assistron.app.run").addHandler(capture)
    argv = [
        "run",
        "--method",
        "assistron",
        "--no-voice",
        "--viewer",
        "off",
        "--threads",
        "1",
        "--seconds",
        str(60 * args.minutes),
        "--out",
        str(out),
    ]
    if args.fast:
        argv.append("--fast")
    t0 = time.monotonic()
    monitor.start()
    code = cli.main(argv)
    wall = time.monotonic() - t0
    monitor.sample()  # after the episode was saved and the run closed
    monitor.stop.set()
    monitor.join()
    loop = built[0].loop
    reader = EpisodeReader(out / "dataset")
    episode = reader.load_episode(0, keys=["action"]) if reader.num_episodes else None
    return {
        "exit_code": code,
        "wall_s_total": wall,
        "samples": monitor.samples,
        "log": check_log(out / "episode_seed0.jsonl", loop.records, loop.ticks),
        "dataset": {
            "episodes": reader.num_episodes,
            "frames": None if episode is None else len(episode["action"]),
            "bytes": sum(f.stat().st_size for f in (out / "dataset").rglob("*") if f.is_file()),
        },
        "realtime_summary": capture.summary,
        "log_messages": capture.count,
        "last_messages": capture.last,
        "termination_reason": loop.info.get("termination_reason"),
    }


def summarize(r: dict[str, Any], minutes: float, fast: bool) -> dict[str, Any]:
    """Per-minute rates and the memory trend from the samples taken while the loop ran (the
    ones after its last period are the episode being saved), against the retention per period
    measured by :func:`retention`."""
    import numpy as np

    total = r["samples"][-1]["periods"]
    running = [x for x in r["samples"] if x["periods"] < total] or r["samples"][:1]
    start, end = running[0], running[-1]
    warm = running[1] if len(running) > 2 else start  # one sampling interval in
    per_min = []
    for a, b in itertools.pairwise(running):
        dt = (b["wall_s"] - a["wall_s"]) / 60
        periods, coasted = b["periods"] - a["periods"], b["coasted"] - a["coasted"]
        per_min.append(
            {
                "minute_end_s": round(b["wall_s"], 1),
                "periods_per_min": periods / dt,
                "loop_ticks_per_min": (periods - coasted) / dt,
                "coasted_per_min": coasted / dt,
                "rss_mb": b["rss_mb"],
                "load_1min": b["load_1min"],
            }
        )
    ticks = [m["loop_ticks_per_min"] for m in per_min] or [float("nan")]
    periods = [m["periods_per_min"] for m in per_min] or [float("nan")]
    after = running[1:] if len(running) > 2 else running
    x = np.array([a["periods"] for a in after], dtype=float)
    y = np.array([a["rss_mb"] for a in after])
    slope = float(np.polyfit(x, y, 1)[0]) * 2**20 if len(x) > 1 else float("nan")  # B/period
    kept = r.get("retention_per_period_bytes") or {}
    by_design = sum(
        kept.get(k, 0.0) for k in ("loop_records", "loop_events", "writer_buffer", "runner_tick_ms")
    )
    span = end["periods"] - warm["periods"]
    rt = r["realtime_summary"] or {}
    return {
        "rss_mb_start": start["rss_mb"],
        "rss_mb_after_first_interval": warm["rss_mb"],
        "rss_mb_end_running": end["rss_mb"],
        "rss_mb_after_save": r["samples"][-1]["rss_mb"],
        "rss_growth_pct": 100 * (end["rss_mb"] - start["rss_mb"]) / start["rss_mb"],
        "rss_growth_pct_after_first_interval": 100
        * (end["rss_mb"] - warm["rss_mb"])
        / warm["rss_mb"],
        "rss_slope_bytes_per_period": slope,
        "retained_by_design_bytes_per_period": by_design or None,
        "growth_after_first_interval_mb": end["rss_mb"] - warm["rss_mb"],
        "retained_by_design_mb_over_that_span": by_design * span / 2**20 if by_design else None,
        "periods_end_running": end["periods"],
        "periods": total,
        "loop_ticks_per_min": {
            "mean": statistics.fmean(ticks),
            "min": min(ticks),
            "max": max(ticks),
            "first": ticks[0],
            "last": ticks[-1],
        },
        "periods_per_min_mean": statistics.fmean(periods),
        "miss_rate": rt.get("miss_rate"),
        "rate_hz": rt.get("rate_hz"),
        "coasted_periods": rt.get("coasted_periods"),
        "load_1min_mean": statistics.fmean(a["load_1min"] for a in running),
        "load_1min_min": min(a["load_1min"] for a in running),
        "load_1min_max": max(a["load_1min"] for a in running),
        "per_minute": per_min,
        "mode": "fast (unpaced)" if fast else "paced 15 Hz (RealtimeRunner)",
        "minutes": minutes,
    }


def targets_of(r: dict[str, Any], s: dict[str, Any]) -> dict[str, Any]:
    return {
        "rss_growth_below_5pct": s["rss_growth_pct"] < 5.0,
        "log_complete": r["log"]["complete"],
        "dataset_has_every_tick": r["dataset"]["frames"] == r["log"]["loop_ticks"],
        "steady_15hz": bool(s["miss_rate"] is not None and s["miss_rate"] < 0.01)
        and s["loop_ticks_per_min"]["min"] > 0.98 * 900,
        "exit_code_0": r["exit_code"] == 0,
    }


def report(s: dict[str, Any], r: dict[str, Any], targets: dict[str, Any], cpu: str) -> None:
    print(
        f"{s['mode']}, {s['minutes']:g} min on {cpu} (load {s['load_1min_mean']:.1f}, "
        f"{s['load_1min_min']:.1f}-{s['load_1min_max']:.1f})"
    )
    print(
        f"RSS {s['rss_mb_start']:.0f} -> {s['rss_mb_after_first_interval']:.0f} (first "
        f"interval) -> {s['rss_mb_end_running']:.0f} MiB ({s['rss_growth_pct']:+.1f}%, "
        f"{s['rss_growth_pct_after_first_interval']:+.1f}% after the first interval); "
        f"slope {s['rss_slope_bytes_per_period']:.0f} B/period, kept by design "
        f"{s['retained_by_design_bytes_per_period']} B/period"
    )
    t = s["loop_ticks_per_min"]
    print(
        f"loop ticks/min mean {t['mean']:.0f} (min {t['min']:.0f}, max {t['max']:.0f}) of "
        f"900; miss rate {s['miss_rate']}; coasted {s['coasted_periods']}"
    )
    print(
        f"log complete: {r['log']['complete']} ({r['log']['lines']} lines); dataset frames "
        f"{r['dataset']['frames']}; targets {targets}"
    )


def main(argv: list[str] | None = None) -> int:
    from assistron.util.machine import cpu_name

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument(
        "--fast", action="store_true", help="unpaced: the same control periods, as fast as it goes"
    )
    p.add_argument("--every", type=float, default=60.0, help="sampling interval, seconds")
    p.add_argument(
        "--retention-ticks",
        type=int,
        default=1500,
        help="ticks of the tracemalloc retention measurement",
    )
    p.add_argument(
        "--post",
        action="store_true",
        help="re-derive --out's summary from its raw samples and add the retention "
        "measurement (no soak)",
    )
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    if args.post:
        return post(args)
    code = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    hardware = {
        "cpu": cpu_name(),
        "logical_cpus": os.cpu_count(),
        "code_commit": code,
        "load_average_at_start": os.getloadavg(),
        "nice": os.nice(0),
    }
    with tempfile.TemporaryDirectory(prefix="assistron-soak-") as tmp:
        r = soak(args, Path(tmp))
    hardware["load_average_at_end"] = os.getloadavg()
    r["retention_per_period_bytes"] = retention(args.retention_ticks)
    s = summarize(r, args.minutes, args.fast)
    targets = targets_of(r, s)
    rest = {k: v for k, v in r.items() if k != "samples"}
    result = {
        "hardware": hardware,
        "summary": s,
        "targets": targets,
        **rest,
        "samples": r["samples"],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    report(s, r, targets, hardware["cpu"])
    print(f"wrote {args.out}")
    return 0


def post(args: argparse.Namespace) -> int:
    """Recompute the summary of a finished soak from its raw samples (the measurements are
    untouched) and add the retention measurement."""
    doc = json.loads(args.out.read_text())
    doc["retention_per_period_bytes"] = retention(args.retention_ticks)
    s = summarize(doc, doc["summary"]["minutes"], doc["summary"]["mode"].startswith("fast"))
    doc["summary"], doc["targets"] = s, targets_of(doc, s)
    doc.setdefault("post_processed", []).append(
        {
            "at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "load_average": os.getloadavg(),
            "what": "summary re-derived from the raw samples with soak.summarize (samples after "
            "the loop's last period excluded: they were taken while the episode was saved) and "
            "retention_per_period_bytes measured with tracemalloc (soak.retention)",
        }
    )
    atomic_write_text(args.out, json.dumps(doc, indent=2))
    report(s, doc, doc["targets"], doc["hardware"]["cpu"])
    print(f"updated {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
