"""SDL's window GL probe against MuJoCo's EGL context, on a real X server, in subprocesses
(:func:`assistron.util.gl.before_sdl_window`): the cause of the keyboard device's first-frame crash,
shown, and the fix, shown."""

from __future__ import annotations

import ctypes.util
import subprocess
import sys

from desktop_helpers import desktop_env

WINDOW_THEN_RENDER = """
import os, sys
if sys.argv[1] == "fixed":
    from assistron.util.gl import before_sdl_window
    before_sdl_window()
import pygame
pygame.display.init()
pygame.display.set_mode((64, 32))
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><light pos='0 0 3'/>"
                                   "<geom type='box' size='.5 .5 .5'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32)
r.update_scene(d)
print("RENDERED", int(r.render().max()), flush=True)
"""


def _run(display: str, mode: str) -> subprocess.CompletedProcess[str]:
    env = {**desktop_env(display), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    return subprocess.run(
        [sys.executable, "-c", WINDOW_THEN_RENDER, mode],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_pygame_window_breaks_egl_unless_sdl_skips_its_gl_probe(xserver):
    fixed = _run(xserver, "fixed")
    assert fixed.returncode == 0 and "RENDERED" in fixed.stdout, fixed.stderr[-2000:]
    assert int(fixed.stdout.split()[-1]) > 50  # a lit box, not a blank frame
    probe = _run(xserver, "probe")  # SDL's default on Linux: a hidden GLX test context
    if ctypes.util.find_library("GLdispatch"):  # libglvnd, as on Debian here and in CI
        assert probe.returncode != 0 and "EGL_BAD_ACCESS" in probe.stderr, probe.stderr[-2000:]
