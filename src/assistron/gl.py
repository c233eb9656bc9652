"""One rule for offscreen OpenGL in a process that also runs PyTorch: load triton first.

Measured here (Python 3.12, torch 2.14.1 with triton 3.8.0, Mesa EGL): once a MuJoCo EGL
context exists, importing ``triton`` (which ``torchvision``, ``torch._dynamo`` and
``torch.compile`` do lazily) kills the process with a segmentation fault inside the dynamic
loader; in the opposite order both work. Mesa's llvmpipe and triton each carry an LLVM, and the
second one to load crashes on the first one's global state. This was the "segfault in libc" of
long sweeps: a worker that had rendered Direct or VLA episodes loaded the detector (torchvision)
for its first Assistron episode. ``tests/sim/test_gl.py`` reproduces the crash in a subprocess and
shows the order fixes it; ``benchmarks/soak_episodes.py`` runs 200 episodes in one process.
"""

from __future__ import annotations

import importlib.util
import logging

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
