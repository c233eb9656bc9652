"""The GL rules of a process that renders offscreen with EGL and also runs PyTorch or opens an
SDL window.

* :func:`before_gl_context`: import ``triton`` before the first MuJoCo EGL context exists.
* :func:`before_sdl_window`: keep SDL from probing GL for a plain window
  (``SDL_FRAMEBUFFER_ACCELERATION=0``), so the thread can still make MuJoCo's EGL context current.

``tests/util/test_gl.py`` and ``tests/desktop`` check both; the crashes they prevent and their
causes are in ``docs/decisions.md``.
"""

from __future__ import annotations

import importlib.util
import logging
import os

_log = logging.getLogger(__name__)
_done = False


def before_gl_context() -> None:
    """Import triton (when installed) before the first GL context; idempotent, ~0.2 s once."""
    global _done
    if _done:
        return
    _done = True
    if importlib.util.find_spec("triton") is None:
        return
    try:
        import triton  # noqa: F401
    except Exception as exc:  # a broken triton must not stop rendering; torch works without it
        _log.debug("triton failed to import (%s); continuing without it", exc)


def before_sdl_window() -> None:
    """Keep SDL's framebuffer probe from making a GLX context current on this thread (see the
    module docstring); call before ``pygame.display.init``. A user's setting that asks for the
    probe is overridden, with a warning: it would crash the offscreen cameras."""
    key = "SDL_FRAMEBUFFER_ACCELERATION"
    value = os.environ.get(key)
    if value not in (None, "0", "false", "False"):
        _log.warning(
            "%s=%s would make SDL's window probe GL on this thread and break MuJoCo's "
            "offscreen EGL rendering (EGL_BAD_ACCESS); using 0",
            key,
            value,
        )
    os.environ[key] = "0"
