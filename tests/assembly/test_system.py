"""assistron.assembly.system: one builder for every entry point; choosing a part is one field."""

import pytest

from assistron.assembly.system import Models, SystemConfig, build_system, load_policy
from assistron.control.loop import LoopConfig
from assistron.errors import ConfigError
from assistron.policies.registry import PolicySpec, parse_policy


def _user(env):
    from assistron.teleop.devices import ScriptedTeleop
    from assistron.teleop.person import PersonInput

    return PersonInput(ScriptedTeleop([]))


@pytest.mark.parametrize(
    ("method", "policy", "detector", "cams"),
    [("direct", False, False, False), ("vla", True, False, True), ("assistron", True, True, True)],
)
def test_the_builder_loads_only_what_the_method_needs(method, policy, detector, cams):
    system = build_system(SystemConfig(loop=LoopConfig(method=method)), _user)
    try:
        assert (system.policy is not None) == policy
        assert (system.detector is not None) == detector
        assert system.env.config.render_wrist == cams and system.ik.method == "dls"
        assert system.loop.policy is system.policy and system.loop.user is system.user
    finally:
        system.close()


def test_ik_and_rendering_are_one_field_each():
    cfg = SystemConfig(loop=LoopConfig(method="direct"), ik="mink", render=True)
    system = build_system(cfg, _user)
    try:
        assert system.ik.method == "mink" and system.env.config.render_exterior
    finally:
        system.close()
    with pytest.raises(ValueError, match="unknown IK solver 'qp'"):
        SystemConfig(ik="qp")


def test_policy_specs_and_the_process_cache(tmp_path):
    assert parse_policy(None) == PolicySpec("embedded")
    assert parse_policy("lerobot:some/id") == PolicySpec("lerobot", "some/id")
    assert parse_policy("ws://gpu:8000") == PolicySpec("remote", "ws://gpu:8000")
    assert parse_policy(str(tmp_path / "x.pt")) == PolicySpec("embedded", str(tmp_path / "x.pt"))
    with pytest.raises(ValueError, match="unknown policy backend 'tf'"):
        parse_policy("tf:model")
    assert load_policy(None) is load_policy("embedded")  # loaded once per process
    with pytest.raises(FileNotFoundError, match="assistron policy train"):
        load_policy(str(tmp_path / "missing.pt"))
    with pytest.raises(FileNotFoundError, match="not found"):
        Models.resolve(detector=tmp_path / "missing.pt")


def test_registering_a_backend_makes_it_a_spec():
    from assistron.policies import registry

    calls = []

    @registry.register_backend("echo")
    def load(target, **options):
        calls.append(target)
        return load_policy("embedded")

    try:
        assert registry.make_policy("echo:abc").layout.horizon == 15 and calls == ["abc"]
    finally:
        registry._BACKENDS.remove("echo")


def test_the_cell_safety_uses_the_robot_models_joint_ranges_and_the_cell_box():
    from assistron.control.safety import SafetyConfig
    from assistron.sim import scene as S

    system = build_system(SystemConfig(loop=LoopConfig(method="direct")), _user)
    try:
        safety, env = system.loop.config.safety, system.env.unwrapped
        assert safety.position_lower == tuple(env.q_low) and safety.position_upper == tuple(
            env.q_high
        )
        assert safety.position_lower[5] < -1.0  # the model's joint 6, not the datasheet's -0.02
        assert (safety.workspace_lower, safety.workspace_upper) == (
            S.WORKSPACE_LOWER,
            S.WORKSPACE_UPPER,
        )
    finally:
        system.close()
    own = SafetyConfig(position_lower=(-1.0,) * 7, position_upper=(1.0,) * 7)
    system = build_system(SystemConfig(loop=LoopConfig(method="direct", safety=own)), _user)
    try:  # limits the caller set are kept
        assert system.loop.config.safety.position_lower == (-1.0,) * 7
    finally:
        system.close()


def test_a_runs_flags_set_the_system_configs_fields():
    from assistron.app import run

    argv = ["--method", "vla", "--execution", "sync", "--no-record", "--policy-delay", "0.05"]
    config = run.system_config_of([*argv, "--seed", "3", "--open-loop-steps", "6"])
    assert config.loop.method == "vla" and config.loop.execution == "sync"
    assert config.loop.seed == 3 and config.render is None
    assert config.loop.open_loop_steps == 6 and config.loop.schedule.min_execution_steps == 6
    assert config.loop.keep_records == run.RECORDS_KEPT and not config.loop.detector_every_step
    assert config.policy_delay == "0.05" and config.time_limit_s == 420.0
    assert config.prompt == "open the drawer" and config.models == Models()
    default = run.system_config_of([])
    assert default.render is True and default.loop.execution == "async"  # a recording renders
    assert default.loop.open_loop_steps == LoopConfig().open_loop_steps  # not given: the field's
    with pytest.raises(SystemExit):  # argparse's one-line error, from the field's Literal type
        run.system_config_of(["--execution", "later"])
    with pytest.raises(ConfigError, match="unknown method 'teleport'"):
        run.system_config_of(["--method", "teleport"])


def test_consumer_render_sizes_cover_every_reader_at_the_render_scale():
    from assistron.assembly.system import render_sizes

    class Reader:
        def __init__(self, inputs):
            self.image_inputs = inputs

    policy = Reader({"exterior_image": 64, "wrist_image": 64})
    detector = Reader({"wrist_image": 96})
    assert render_sizes([policy, detector], 224, 2.0) == {"exterior_image": 128, "wrist_image": 192}
    assert render_sizes([policy], 224, 1.0) == {"exterior_image": 64, "wrist_image": 64}
    assert render_sizes([detector], 160, 2.0) == {"wrist_image": 160}  # capped at the full size
    assert render_sizes([object()], 224, 2.0) == {}  # a policy that reads no camera


def test_an_assistron_system_renders_its_cameras_at_the_consumer_sizes():
    from assistron.assembly.system import Models
    from assistron.experiments.harness import EpisodeSpec, build_episode
    from assistron.users.profiles import profile

    spec = EpisodeSpec("assistron", profile("expert"), 0, time_limit_s=5.0)
    system = build_episode(spec, Models())
    try:
        obs = system.loop.reset(seed=0)
        assert obs["exterior_image"].shape == (128, 128, 3)
        assert obs["wrist_image"].shape == (192, 192, 3)
        env = system.env
        assert env.observation_space["wrist_image"].shape == (192, 192, 3)
    finally:
        system.close()
    from dataclasses import replace

    system = build_episode(replace(spec, render_at="full"), Models())
    try:
        assert system.loop.reset(seed=0)["wrist_image"].shape == (224, 224, 3)
    finally:
        system.close()
