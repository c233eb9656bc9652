"""Assistron: Bayesian shared autonomy with off-the-shelf flow-matching VLA models.

The paper's time convention is used throughout (``t=0`` noise, ``t=1`` data); see
:mod:`assistron.core.flow` and ``docs/`` for the conventions shared by all modules.
"""

import os as _os

# Offscreen MuJoCo rendering on machines without a display: must be set before any module
# imports mujoco (EGL; set MUJOCO_GL=osmesa to use the software rasterizer instead).
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

__version__ = "0.1.0"
