"""Exceptions shared across Assistron, at the bottom of the import graph.

Only :class:`UserError` (and its subclasses) is a *user* mistake: the CLI prints its message and
exits with status 2, without a traceback. Every other exception is a bug or a fault and keeps its
traceback (``assistron.app.cli.main``).
"""

from __future__ import annotations


class UserError(Exception):
    """A mistake the user can fix (a bad flag, a missing file, a wrong checkpoint); the message
    names the fix. The CLI prints it without a traceback and exits with status 2."""


class ConfigError(UserError, ValueError):
    """An invalid configuration value (also a ``ValueError`` for callers that catch those)."""


class DataError(UserError, ValueError):
    """A file or recording the user gave has the wrong content (shape, dtype, fps, keys)."""


class MissingFileError(UserError, FileNotFoundError):
    """A file or folder the user named (or a shipped default) does not exist."""


class PolicyOutputError(RuntimeError):
    """A policy returned NaN/Inf or a chunk of the wrong shape: the loop holds the arm still."""


class PolicyUnavailableError(RuntimeError):
    """A (remote) policy could not answer in time: the loop holds the arm still and retries."""


class RobotError(RuntimeError):
    """The arm reported a reflex or control error (a collision, a limit): the loop latches its
    e-stop; only the person's reset clears it (and asks the arm to recover)."""


class RobotConnectionError(RobotError, UserError):
    """The arm is gone (the network, the controller, the simulator): the run ends with this
    message, after saving what it has; the arm's own watchdog has stopped it."""
