"""Replaying a recorded ``assistron run`` episode (its JSON-lines step log, plus the
LeRobotDataset episode beside it for images and joint positions) into a Rerun ``.rrd``
(``assistron episode view``)."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path
from typing import Any

import numpy as np

from assistron.errors import DataError, MissingFileError
from assistron.viz.rerun_log import RerunLogger, TcpKinematics

logger = logging.getLogger(__name__)


def read_step_log(path: str | Path) -> list[dict[str, Any]]:
    """The rows of an ``assistron run`` JSON-lines log (one ``StepRecord.to_dict()`` a line).

    Raises :class:`~assistron.errors.DataError` (a ValueError) naming the line when one is
    not a step record (a run killed mid-write
    leaves at most a partial last line, which is skipped with a warning)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"{path} not found (an `assistron run` step log, *.jsonl)")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    rows = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines):
                logger.warning("%s:%d: partial last line skipped (a killed run)", path, n)
                break
            raise DataError(
                f"{path}:{n}: not JSON ({exc}); is this an `assistron run` log?"
            ) from exc
        missing = {"t", "mode", "action", "executed"} - set(row) if isinstance(row, dict) else {"*"}
        if missing:
            raise DataError(f"{path}:{n}: not a step record (missing {sorted(missing)})")
        rows.append(row)
    if not rows:
        raise DataError(f"{path} holds no step records; is this an `assistron run` log?")
    return rows


def _pick_episode(reader: Any, rows: list[dict], seed: int | None) -> int | None:
    """The newest dataset episode with as many frames as the log has rows (and its seed)."""
    fits = [e for e in reader.episodes if e.length == len(rows)]
    if seed is not None:
        fits = [e for e in fits if e.extras.get("seed", seed) == seed] or fits
    return fits[-1].index if fits else None


def replay_episode(
    path: str | Path,
    out_rrd: str | Path,
    *,
    dataset: str | Path | None = None,
    episode: int | None = None,
    jpeg_quality: int | None = 85,
) -> Path:
    """Turn a recorded ``assistron run`` episode into an ``.rrd``; returns its path.

    ``path``: the JSON-lines step log. ``dataset``: the LeRobotDataset written beside it
    (default ``<log dir>/dataset`` when it exists) for the camera images and the joint
    positions (TCP path); ``episode``: which of its episodes (default: the newest one with as
    many frames as the log has rows, preferring the seed in the log's name). Without a dataset
    the recording has the scalars, modes, prompts and events only. Planned chunks are not in
    the log, so the replay has no ``world/plan/*``.
    """
    path = Path(path)
    rows = read_step_log(path)
    m = re.search(r"seed(\d+)", path.stem)
    seed = int(m.group(1)) if m else None
    root = Path(dataset) if dataset is not None else path.parent / "dataset"
    frames = None
    kinematics = None
    fps = None
    if (root / "meta" / "info.json").exists():
        from assistron import recording

        reader = recording.EpisodeReader(root)
        index = episode if episode is not None else _pick_episode(reader, rows, seed)
        if index is None:
            logger.warning(
                "%s has no episode of %d frames: replaying without images", root, len(rows)
            )
        else:
            ep = reader.episodes[index]
            if ep.length != len(rows):
                raise DataError(
                    f"episode {index} of {root} has {ep.length} frames, the log "
                    f"{len(rows)} rows; pass the matching --episode"
                )
            keys = [
                k
                for k in (recording.EXTERIOR_KEY, recording.WRIST_KEY, "observation.state")
                if k in reader.features
            ]
            frames = reader.iter_frames(keys=keys, episodes=[index])
            kinematics = TcpKinematics.for_scene() if "observation.state" in keys else None
            fps = reader.fps
    elif dataset is not None:
        raise MissingFileError(f"no recording at {root} (meta/info.json missing)")
    if fps is None:
        ts = [float(r["t"]) for r in rows[:2]]
        fps = 1.0 / (ts[1] - ts[0]) if len(ts) == 2 and ts[1] > ts[0] else 15.0
    log = RerunLogger.to_file(
        out_rrd, kinematics=kinematics, control_hz=fps, jpeg_quality=jpeg_quality
    )
    try:
        for row in rows:
            obs: dict[str, Any] = {}
            if frames is not None:
                f = next(frames)
                obs = {
                    "exterior_image": f.get(recording.EXTERIOR_KEY),
                    "wrist_image": f.get(recording.WRIST_KEY),
                }
                if "observation.state" in f:
                    obs["joint_position"] = np.asarray(f["observation.state"])[:7]
            log.log_tick(row, obs)
    finally:
        log.close()
    return Path(out_rrd)
