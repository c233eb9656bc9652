"""The GL rules of a process that renders offscreen with EGL and also runs PyTorch or opens an
SDL window. Both are causes found here and fixed where they arise.

**Triton before the first GL context** (:func:`before_gl_context`). Python 3.12, torch 2.14.1
with triton 3.8.0, Mesa EGL: once a MuJoCo EGL context exists, importing ``triton`` (which
``torchvision``, ``torch._dynamo`` and ``torch.compile`` do lazily) kills the process with a
segmentation fault inside the dynamic loader; in the opposite order both work. Mesa's llvmpipe
and triton each carry an LLVM, and the second one to load crashes on the first one's global
state. This was the "segfault in libc" of long sweeps. ``tests/util/test_gl.py`` reproduces the
crash in a subprocess and shows the order fixes it.

**No GL probe from an SDL window** (:func:`before_sdl_window`). On Linux, SDL 2's
``SDL_GetWindowSurface`` (what ``pygame.display.set_mode`` uses for a plain window, e.g. the
keyboard teleop window) decides between a software framebuffer and an accelerated one by
creating a hidden OpenGL *test window* and making a **GLX** context current on the calling
thread (``ShouldUseTextureFramebuffer`` in SDL's ``SDL_video.c``; it picks acceleration only for
ATI / NVIDIA vendors). Through libglvnd (Debian's libGL / libEGL) a thread that has had a GLX
context current can no longer make MuJoCo's **EGL** context current: ``eglMakeCurrent`` fails
with ``EGL_BAD_ACCESS``, and a GLX ``MakeCurrent`` after an EGL one is a fatal X ``BadAccess``.
That was ``assistron run --device keyboard`` crashing on its first camera frame on a desktop.
``SDL_FRAMEBUFFER_ACCELERATION=0`` makes SDL use its X11 (MIT-SHM) framebuffer directly, with
no GL at all in the window, so the offscreen cameras, the policy's images and the MuJoCo viewer
(GLFW, in its own thread) all keep working. ``tests/desktop`` runs every device under Xvfb.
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
