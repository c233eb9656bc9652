"""Viewers for the shared-autonomy loop: Rerun recordings (live or ``.rrd``) of every tick.

:class:`~assistron.viz.rerun_log.RerunLogger` logs cameras, ``p_it``, the mode, the prompt, the
user's and the executed commands, safety events and the planned / guided chunks as 3D hand
trajectories; :func:`~assistron.viz.replay.replay_episode` turns a recorded ``assistron
run`` episode into an ``.rrd`` (``assistron episode view``). Importing this package does not
import ``rerun``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from assistron.viz.replay import replay_episode
    from assistron.viz.rerun_log import RerunLogger, TcpKinematics

__all__ = ["RerunLogger", "TcpKinematics", "replay_episode"]


def __getattr__(name: str):
    if name == "replay_episode":
        from assistron.viz import replay

        return replay.replay_episode
    if name in __all__:
        from assistron.viz import rerun_log

        return getattr(rerun_log, name)
    raise AttributeError(f"module 'assistron.viz' has no attribute {name!r}")
