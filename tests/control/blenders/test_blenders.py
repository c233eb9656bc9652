"""assistron.control.blenders: the registry, each blender against the core's functions, and adding
one."""

import importlib.util
import sys
import textwrap

import numpy as np
import pytest
import torch

from assistron.control.blenders import (
    BLENDERS,
    blender_names,
    get_blender,
    loop_guide,
    make_blender,
)
from assistron.control.blenders.diffusion import diffusion_assist
from assistron.control.blenders.linear import linear_blend
from assistron.core.guidance import guided_sample, guided_velocity
from assistron.core.priors import gaussian_prior


@pytest.fixture
def field():
    prior = gaussian_prior(torch.zeros(4, 3, dtype=torch.float64), 0.5, shape=(4, 3))
    noise = torch.randn(4, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    u = torch.full((4, 3), 1.0, dtype=torch.float64)
    sigma = torch.full((4, 3), 0.1, dtype=torch.float64)
    sigma[:, 2] = float("inf")  # dim 2 unmeasured
    return prior.velocity, noise, u, sigma


def test_registry_lists_the_four_built_in_blenders():
    assert set(blender_names()) == {"posterior", "linear", "diffusion", "direct"}
    assert get_blender("Posterior").name == "posterior"  # any case
    with pytest.raises(ValueError, match="unknown blending 'mean'; use one of"):
        get_blender("mean")
    with pytest.raises(ValueError, match="bad parameters"):
        make_blender("linear", {"beta": 1.0})
    with pytest.raises(ValueError, match="alpha must lie in"):
        make_blender("linear", {"alpha": 2.0})


def test_each_blender_is_the_core_function(field):
    velocity, noise, u, sigma = field
    measured = torch.isfinite(sigma)
    post = make_blender("posterior", {"jacobian": "vjp"}).fuse(velocity, noise, u, sigma, 10)
    assert torch.equal(post, guided_sample(velocity, noise, u, sigma, 10, "vjp"))
    lin = make_blender("linear", {"alpha": 0.3}).fuse(velocity, noise, u, sigma, 10)
    from assistron.core.flow import sample

    assert torch.equal(lin, linear_blend(sample(velocity, noise, 10), u, 0.3, mask=measured))
    dif = make_blender("diffusion", {"gamma": 0.4}).fuse(velocity, noise, u, sigma, 10)
    assert torch.equal(dif, diffusion_assist(velocity, noise, u, 0.4, 10, mask=measured))
    direct = make_blender("direct").fuse(velocity, noise, u, sigma, 10)
    assert torch.equal(direct[:, :2], u[:, :2]) and torch.all(direct[:, 2] == 0)
    assert not get_blender("direct").uses_policy and get_blender("posterior").uses_policy


def test_only_posterior_guides_inside_a_backends_own_loop(field):
    velocity, noise, u, sigma = field
    for name in ("linear", "diffusion", "direct"):
        assert loop_guide(make_blender(name), u, sigma) is None
    blender = make_blender("posterior", {"jacobian": "vjp", "prior_std": 0.5})
    guided = loop_guide(blender, u, sigma)(velocity)
    want = guided_velocity(velocity, u, sigma, "vjp", None, 0.5)
    a_t = noise.clone()
    assert torch.equal(guided(a_t, 0.3), want(a_t, 0.3))
    with pytest.raises(ValueError, match="NaN or Inf"):
        loop_guide(blender, torch.full_like(u, float("nan")), sigma)


NEW_BLENDER = '''
"""A blender added the documented way: one file, one registration."""
from dataclasses import dataclass
from typing import ClassVar

import torch

from assistron.control.blenders import register_blender
from assistron.core.flow import sample


@register_blender
@dataclass(frozen=True)
class Halfway:
    name: ClassVar[str] = "halfway"
    label: ClassVar[str] = "Halfway"
    color: ClassVar[str] = "#123456"
    uses_policy: ClassVar[bool] = True

    def fuse(self, velocity, noise, u, sigma, num_steps):
        with torch.no_grad():
            vla = sample(velocity, noise, num_steps)
        return torch.where(torch.isfinite(sigma), 0.5 * (vla + u), vla)
'''


def test_adding_a_blender_is_one_file_plus_its_registration(tmp_path, field):
    path = tmp_path / "halfway_blender.py"
    path.write_text(textwrap.dedent(NEW_BLENDER))
    spec = importlib.util.spec_from_file_location("halfway_blender", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["halfway_blender"] = module
    try:
        spec.loader.exec_module(module)  # registration happens at import
        assert "halfway" in blender_names()
        velocity, noise, u, sigma = field
        out = make_blender("halfway").fuse(velocity, noise, u, sigma, 10)
        assert out.shape == u.shape
        # ...and the loop, the CLI's validation and the experiments take it by name
        from assistron.control.loop import LoopConfig

        cfg = LoopConfig(method="assist_only", blending="halfway")
        assert cfg.blending == "halfway"
        _run_assist_only_loop(cfg)
        _the_ablation_and_the_figures_take_it()
    finally:
        BLENDERS.remove("halfway")
        sys.modules.pop("halfway_blender", None)


def _the_ablation_and_the_figures_take_it():
    """The ablation's summary and statistics include it; the figures draw it in its colour."""
    from assistron.experiments.ablation import summarize
    from assistron.experiments.figures import color_of

    rows = [
        {"blending": b, "completion_time": t, "trajectory_length": 1.0 + t, "partial_success": 1}
        for b in ("posterior", "halfway")
        for t in (10.0, 12.0, 14.0, 16.0)
    ]
    summary = summarize(rows)
    assert list(summary["blendings"]) == ["posterior", "halfway"]
    assert "Halfway" in summary["tests"]["completion_time"]["markdown"]
    assert color_of("Halfway", 0) == "#123456" and color_of("Posterior", 1) == "#55A868"


def _run_assist_only_loop(cfg):
    """The new blender drives the real loop (assist-only: the robot moves while the user does)."""
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from loop_helpers import GaussianChunkPolicy, frame, make_loop

    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        policy = GaussianChunkPolicy(grip=0.0)
        frames = [frame(left=(0.0, 1.0))] * 6
        loop = make_loop(env, frames, policy, None, method=cfg.method, blending=cfg.blending)
        recs = [loop.step() for _ in frames]
        assert all(r.mode == "assist" for r in recs)
        assert [q.guidance.blender for q in policy.requests] == ["halfway"] * 3
        assert any(np.any(np.array(r.executed[:7]) != 0) for r in recs)
    finally:
        env.close()
