"""``assistron episode view PATH``: a recorded ``assistron run`` episode in the Rerun viewer.

PATH is the run's JSON-lines step log (``episode_seed<N>.jsonl``) or the run's output folder
(its newest log). The LeRobotDataset written beside it (``<folder>/dataset``) supplies the
camera images and joint positions. Writes an ``.rrd`` and opens the viewer on it when a display
exists (``--no-viewer``: only write it; open it later with ``rerun FILE.rrd``).
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys
from pathlib import Path

from assistron.errors import MissingFileError

logger = logging.getLogger(__name__)


def register(subparsers) -> None:
    """Add the ``episode`` command group to the top-level ``assistron`` parser."""
    ep = subparsers.add_parser("episode", help="recorded episodes (view them in Rerun)")
    sub = ep.add_subparsers(dest="episode_command", metavar="EPISODE_COMMAND")
    v = sub.add_parser("view", help="turn an `assistron run` episode into a Rerun .rrd and view it")
    v.add_argument("path", type=Path, help="episode_seed<N>.jsonl, or the run's --out folder")
    v.add_argument(
        "--out", type=Path, default=None, help="the .rrd to write (default: beside PATH)"
    )
    v.add_argument(
        "--dataset",
        type=Path,
        default=None,
        help="LeRobotDataset with the episode's frames (default: <folder>/dataset)",
    )
    v.add_argument(
        "--episode",
        type=int,
        default=None,
        help="episode index in the dataset (default: the newest that fits the log)",
    )
    v.add_argument("--jpeg-quality", type=int, default=85, help="camera images as JPEG (1..100)")
    v.add_argument("--no-viewer", action="store_true", help="only write the .rrd")
    v.set_defaults(func=_view)
    ep.set_defaults(func=lambda args: (ep.print_help(), 2)[1])


def _log_path(path: Path) -> Path:
    if path.is_dir():
        logs = sorted(path.glob("episode_seed*.jsonl"), key=lambda p: p.stat().st_mtime)
        if not logs:
            raise MissingFileError(f"no episode_seed*.jsonl in {path}; pass the log file itself")
        return logs[-1]
    if not path.exists():
        raise MissingFileError(f"{path} not found (an `assistron run` step log, *.jsonl)")
    return path


def _view(args: argparse.Namespace) -> int:
    from assistron.viz.replay import replay_episode
    from assistron.viz.rerun_log import _can_spawn, _rerun_executable

    log = _log_path(args.path)
    out = args.out or log.with_suffix(".rrd")
    replay_episode(
        log, out, dataset=args.dataset, episode=args.episode, jpeg_quality=args.jpeg_quality
    )
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)")
    if args.no_viewer:
        return 0
    exe = _rerun_executable()
    if not _can_spawn() or exe is None:
        print(f"no display (or no rerun viewer): open it with `rerun {out}`", file=sys.stderr)
        return 0
    subprocess.Popen([exe, str(out)], start_new_session=True)  # the viewer outlives the command
    return 0
