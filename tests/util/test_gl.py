"""The triton-after-EGL segfault and its fix (:mod:`assistron.util.gl`), in subprocesses.

Once a MuJoCo EGL context exists, importing ``triton`` (which ``torchvision``,
``torch._dynamo`` and ``torch.compile`` import lazily) kills the process with SIGSEGV when the
context is Mesa's llvmpipe (Mesa and triton each carry an LLVM); in the opposite order both
work. Each case runs in a fresh interpreter, so a crash is an exit status, not a dead test run.

The crash is asserted where its cause is present (triton installed and an llvmpipe context, as
here and in CI); elsewhere (e.g. NVIDIA's EGL) the bad order must either crash the same way or
work. The fixed order and the env's own path must work everywhere.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys

SCENE = (
    '<mujoco><worldbody><light pos="0 0 3"/>'
    '<geom type="box" size=".5 .5 .5" rgba="1 0 0 1"/></worldbody></mujoco>'
)
RENDER = f"""
import json, sys, mujoco
m = mujoco.MjModel.from_xml_string({SCENE!r})
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 64, 64)
r.update_scene(d)
img = r.render()
from OpenGL import GL
info = dict(shape=list(img.shape), max=int(img.max()), std=float(img.std()),
            renderer=GL.glGetString(GL.GL_RENDERER).decode())
print("RENDERED " + json.dumps(info), flush=True)
"""
HAS_TRITON = importlib.util.find_spec("triton") is not None
SEGV = (-signal.SIGSEGV, 128 + signal.SIGSEGV)  # killed by the signal / a shell's exit status


def run(code: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )


def rendered(out: subprocess.CompletedProcess[str]) -> dict:
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RENDERED "))
    return json.loads(line.removeprefix("RENDERED "))


def test_triton_first_then_egl_renders() -> None:
    """The fixed order: triton (when installed) before the first GL context; a real image."""
    out = run(("import triton\n" if HAS_TRITON else "") + RENDER + "print('DONE')\n")
    assert out.returncode == 0, out.stderr[-3000:]
    info = rendered(out)
    assert info["shape"] == [64, 64, 3] and info["max"] > 100 and info["std"] > 10
    assert out.stdout.rstrip().endswith("DONE")


def test_triton_after_egl_context_crashes_on_llvmpipe() -> None:
    """The bad order: render first, import triton second (what a sweep worker did when its
    first Assistron episode loaded the detector after VLA episodes had rendered)."""
    out = run(RENDER + "import triton\nprint('SURVIVED', flush=True)\n")
    info = rendered(out)  # the render itself worked in both orders
    assert info["shape"] == [64, 64, 3] and info["max"] > 100
    if HAS_TRITON and "llvmpipe" in info["renderer"]:
        assert out.returncode in SEGV, (out.returncode, out.stderr[-3000:])
        assert "SURVIVED" not in out.stdout
    else:  # no triton, or another EGL: it crashes the same way or it works
        assert out.returncode in (0, *SEGV), out.stderr[-3000:]


def test_env_render_then_torchvision_dynamo_and_detector() -> None:
    """The env's own path: SceneRecoveryEnv renders (calling before_gl_context first), then the
    lazy triton importers run: torchvision, torch._dynamo, and the shipped detector on the
    rendered wrist frame (the first Assistron episode of a sweep worker)."""
    code = """
import json, sys
import numpy as np
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
env = SceneRecoveryEnv(EnvConfig(image_size=64))
obs, _ = env.reset(seed=0)
img = env.render_camera("wrist")
triton_before = "triton" in sys.modules
import torchvision
import torch._dynamo
from assistron.detector.model import load_shipped_detector
p = load_shipped_detector().predict(obs["wrist_image"], gripper_open=True)
env.close()
print("RESULT " + json.dumps(dict(shape=list(img.shape), std=float(img.std()), p=float(p),
                                  triton_before=triton_before)), flush=True)
"""
    out = run(code)
    assert out.returncode == 0, (out.returncode, out.stderr[-3000:])
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT "))
    res = json.loads(line.removeprefix("RESULT "))
    assert res["shape"] == [64, 64, 3] and res["std"] > 5  # a real picture
    assert 0.0 <= res["p"] <= 1.0
    assert res["triton_before"] is HAS_TRITON  # the env loaded triton before its renderer


def test_before_gl_context_imports_triton_once() -> None:
    code = """
import sys, time
from assistron.util.gl import before_gl_context
assert "triton" not in sys.modules
before_gl_context()
loaded = "triton" in sys.modules
t = time.perf_counter()
before_gl_context()
print("OK", loaded, time.perf_counter() - t < 0.01)
"""
    out = run(code)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["OK", str(HAS_TRITON), "True"]
