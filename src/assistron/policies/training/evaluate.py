"""Closed-loop evaluation of a policy alone (no user, no guidance) in the scene-recovery sim.

Two protocols, both on held-out seeds (training demonstrations use seeds >= 1000):

* **per sub-task**: reset with the seed, let the scripted expert solve the preceding sub-tasks of
  the paper's order (so "put the grape in the drawer" starts with the drawer open), then hand
  control to the policy with the sub-task's scripted prompt for ``max_subtask_seconds``.
* **sequence**: reset with the seed and prompt the policy through all sub-tasks in order, moving
  to the next prompt ``settle_seconds`` after the current predicate holds (the demonstrations
  end with a retreat) or when its time budget is spent; the outcome is the paper's partial
  success (20% per sub-task) of the final scene.

Where a failed sub-task fails is classified from privileged state read by the evaluator only
(never given to the policy): an **approach** failure when the gripper never got near the object
-- TCP never within ``approach_radius`` (3 cm) of it (the drawer handle for the drawer) and no
finger ever touched it -- otherwise a **contact** failure (reached but did not grasp / pull /
insert); ``grasped`` tells whether a finger touched the object while the gripper was closing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

POLICY_OBS_KEYS = ("exterior_image", "wrist_image", "joint_position", "gripper_position")
"""The observation keys a policy sees; ``object_poses`` only if it is ``privileged`` (the
privileged-state prior, an upper bound, never a VLA)."""


@dataclass
class EvalConfig:
    """Evaluation protocol settings."""

    seeds: Sequence[int] = tuple(range(20))
    subtasks: Sequence[str] | None = None  # default: all five, in the paper's order
    max_subtask_seconds: float = 20.0
    replan_steps: int = 8  # execute 8 of the 15 steps, then re-plan (docs/architecture.md)
    num_steps: int = 10  # Euler steps per chunk
    approach_radius: float = 0.03
    settle_seconds: float = 2.0  # sequence: same prompt this long after the predicate holds
    paraphrases: bool = False  # prompt with the simulated users' own (held-out) wordings
    sequence: bool = True
    per_subtask: bool = True
    noise_seed: int = 0


@dataclass
class SubtaskOutcome:
    """Outcome of one sub-task attempt."""

    subtask: str
    seed: int
    success: bool
    steps: int
    min_distance: float
    reached: bool  # TCP within the approach radius, or a finger touched the object
    grasped: bool  # a finger touched the object while the gripper was commanded closed
    failure: str | None  # None (success), "approach", "contact", "setup" or a physics reason
    termination_reason: str | None = None
    prompt: str = ""


@dataclass
class EvalReport:
    """Aggregated evaluation (written as JSON)."""

    per_subtask: dict[str, dict[str, Any]] = field(default_factory=dict)
    sequence: dict[str, Any] = field(default_factory=dict)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


def classify_failure(
    success: bool, min_distance: float, radius: float, touched: bool = False
) -> str | None:
    """``None`` on success, ``"approach"`` if the gripper never got within ``radius`` of the
    object (TCP distance) nor touched it, else ``"contact"`` (reached but did not grasp /
    insert)."""
    if success:
        return None
    return "contact" if touched or min_distance <= radius else "approach"


def summarize(outcomes: Sequence[SubtaskOutcome]) -> dict[str, Any]:
    """Success rate, failure-phase counts and reach/grasp rates over attempts of one sub-task."""
    valid = [o for o in outcomes if o.failure != "setup"]
    n = len(valid)
    count = {k: sum(o.failure == k for o in valid) for k in ("approach", "contact")}
    other = sum(o.failure not in (None, "approach", "contact") for o in valid)
    return {
        "attempts": n,
        "setup_failures": len(outcomes) - n,
        "success_rate": sum(o.success for o in valid) / n if n else None,
        "successes": sum(o.success for o in valid),
        "approach_failures": count["approach"],
        "contact_failures": count["contact"],
        "other_failures": other,
        "reach_rate": sum(o.reached for o in valid) / n if n else None,
        "grasp_rate": sum(o.grasped for o in valid) / n if n else None,
        "median_min_distance_m": float(np.median([o.min_distance for o in valid])) if n else None,
    }


class PolicyController:
    """Closed-loop chunked execution: re-plan every ``replan_steps`` steps (open loop between)."""

    def __init__(
        self, policy: Any, replan_steps: int = 8, num_steps: int = 10, seed: int = 0
    ) -> None:
        import torch

        self.policy = policy
        self.privileged = bool(getattr(policy, "privileged", False))
        self.replan_steps = replan_steps
        self.num_steps = num_steps
        self.generator = torch.Generator().manual_seed(seed)
        self.queue: list[np.ndarray] = []

    def reset(self) -> None:
        """Drop any queued actions (new prompt or new episode)."""
        self.queue = []

    @property
    def needs_observation(self) -> bool:
        """Whether the next :meth:`act` plans a new chunk (and so needs camera images)."""
        return not self.queue

    def act(self, obs: dict[str, Any], prompt: str) -> np.ndarray:
        """The next (8,) action for ``obs`` under ``prompt``."""
        if not self.queue:
            keys = POLICY_OBS_KEYS + (("object_poses",) if self.privileged else ())
            visible = {k: obs[k] for k in keys}
            noise = self.policy.sample_noise(generator=self.generator)
            chunk = self.policy.sample_actions(
                visible, noise=noise, num_steps=self.num_steps, prompt=prompt
            )
            actions = self.policy.unnormalize(chunk).numpy()
            self.queue = list(actions[: self.replan_steps])
        return self.queue.pop(0)


def with_images(env: Any, obs: dict[str, Any]) -> dict[str, Any]:
    """``obs`` with freshly rendered camera images when the env skips rendering every step
    (evaluation renders only when the policy re-plans, every ``replan_steps`` steps)."""
    cfg = env.config
    if cfg.render_exterior and cfg.render_wrist:
        return obs
    from assistron.sim import scene

    return dict(
        obs,
        exterior_image=env.render_camera(scene.EXTERIOR_CAMERA),
        wrist_image=env.render_camera(scene.WRIST_CAMERA),
    )


def _tcp(env: Any) -> np.ndarray:
    from assistron.sim import scene

    return env.data.site_xpos[env.model.site(scene.TCP_SITE).id].copy()


def run_subtask(
    env: Any,
    controller: PolicyController,
    subtask: str,
    obs: dict[str, Any],
    max_steps: int,
    radius: float,
    seed: int,
    settle_steps: int = 0,
    prompt: str | None = None,
) -> tuple[SubtaskOutcome, dict[str, Any], bool]:
    """Let the policy attempt ``subtask`` from the current state; returns (outcome, obs, done).

    After the predicate first holds the same prompt stays on for ``settle_steps`` more steps
    (the demonstrations end with a retreat; the sequence protocol lets the policy finish it
    before the next prompt). Success is the predicate at the end.
    """
    from assistron.sim.subtasks import get_subtask

    spec = get_subtask(subtask)
    prompt = prompt or spec.prompt
    target = spec.object
    controller.reset()
    min_dist, grasped, touched, steps, reason, done = np.inf, False, False, 0, None, False
    info: dict[str, Any] = {"success": {subtask: False}}
    settle = -1  # steps left with the same prompt after the predicate first held
    for _ in range(max_steps + settle_steps):
        if controller.needs_observation:
            obs = with_images(env, obs)
        action = controller.act(obs, prompt)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        min_dist = min(
            min_dist, float(np.linalg.norm(_tcp(env) - spec.reach_point(env.model, env.data)))
        )
        if any(target in c for c in info["finger_contacts"]):
            touched = True
            grasped = grasped or bool(action[7] > 0.5)
        if term or trunc:
            reason, done = info["termination_reason"], True
            break
        if info["success"][subtask] and settle < 0:
            settle = settle_steps
        if settle == 0 or (settle < 0 and steps >= max_steps):
            break
        if settle > 0:
            settle -= 1
    success = bool(info["success"][subtask])
    failure = classify_failure(success, min_dist, radius, touched)
    if not success and reason not in (None, "success", "time_limit"):
        failure = reason
    outcome = SubtaskOutcome(
        subtask,
        seed,
        success,
        steps,
        float(min_dist),
        bool(touched or min_dist <= radius),
        grasped,
        failure,
        reason,
        prompt,
    )
    return outcome, obs, done


def _expert_prefix(
    env: Any, obs: dict[str, Any], subtasks: Sequence[str]
) -> tuple[dict[str, Any], bool]:
    """Run the scripted expert on ``subtasks`` (evaluation set-up); returns (obs, all solved)."""
    from assistron.sim.expert import Expert
    from assistron.sim.subtasks import get_subtask

    expert = Expert(env)
    info: dict[str, Any] = {"success": {}}
    for name in subtasks:
        for step in get_subtask(name).routine(expert, name):
            obs, _, term, trunc, info = env.step(step.action)
            if term or trunc:
                return obs, False
        if not info["success"].get(name, False):
            return obs, False
    return obs, True


def evaluate_policy(
    policy: Any,
    config: EvalConfig | None = None,
    progress: bool = True,
    env_factory: Callable[[], Any] | None = None,
) -> EvalReport:
    """Per-sub-task and whole-sequence rollouts of ``policy`` alone (see module docstring)."""
    from assistron.sim import subtasks as sim_subtasks

    cfg = config or EvalConfig()
    order = sim_subtasks.subtask_names()
    names = sim_subtasks.check_names(cfg.subtasks) if cfg.subtasks is not None else order
    env = _make_env() if env_factory is None else env_factory()
    controller = PolicyController(policy, cfg.replan_steps, cfg.num_steps, cfg.noise_seed)
    report = EvalReport()
    t0 = time.time()
    if cfg.per_subtask:
        _per_subtask(env, controller, cfg, names, report, progress)
    if cfg.sequence:
        _sequence(env, controller, cfg, names, report, progress)
    env.close()
    report.meta = {
        "seeds": [int(s) for s in cfg.seeds],
        "subtasks": list(names),
        "prompts": "simulated users' own words (SubTask.user_phrases, seed % 4)"
        if cfg.paraphrases
        else {n: sim_subtasks.get_subtask(n).prompt for n in names},
        "config": {
            k: (list(v) if isinstance(v, (range, tuple)) else v) for k, v in asdict(cfg).items()
        },
        "wall_s": time.time() - t0,
    }
    return report


def _make_env() -> Any:
    """The simulated cell with its cameras rendered on demand."""
    import gymnasium as gym

    import assistron.sim
    from assistron.sim.env import EnvConfig

    env_cfg = EnvConfig(render_exterior=False, render_wrist=False)  # rendered on demand
    return gym.make(assistron.sim.ENV_ID, config=env_cfg).unwrapped


def _prompt(cfg: EvalConfig, subtask: str, seed: int) -> str:
    """The sub-task's canonical prompt, or with ``cfg.paraphrases`` a user's own wording."""
    from assistron.sim.subtasks import get_subtask

    spec = get_subtask(subtask)
    if not cfg.paraphrases:
        return spec.prompt
    return spec.user_phrases[seed % len(spec.user_phrases)]


def _attempt(
    env: Any,
    controller: PolicyController,
    cfg: EvalConfig,
    name: str,
    obs: dict[str, Any],
    seed: int,
    settle_steps: int = 0,
) -> tuple[SubtaskOutcome, dict[str, Any], bool]:
    """:func:`run_subtask` with the evaluation's time limit, radius and prompt."""
    max_steps = round(cfg.max_subtask_seconds * 15.0)
    return run_subtask(
        env,
        controller,
        name,
        obs,
        max_steps,
        cfg.approach_radius,
        seed,
        settle_steps=settle_steps,
        prompt=_prompt(cfg, name, seed),
    )


def _per_subtask(
    env: Any,
    controller: PolicyController,
    cfg: EvalConfig,
    names: Sequence[str],
    report: EvalReport,
    progress: bool,
) -> None:
    """Each sub-task from the scene the expert leaves after the ones before it."""
    from tqdm import tqdm

    from assistron.sim.subtasks import subtask_names

    order = subtask_names()
    outcomes: dict[str, list[SubtaskOutcome]] = {n: [] for n in names}
    jobs = [(s, n) for s in cfg.seeds for n in names]
    for seed, name in tqdm(jobs, desc="policy eval (sub-tasks)", disable=not progress):
        obs, _ = env.reset(seed=int(seed))
        prefix = order[: order.index(name)]
        obs, ok = _expert_prefix(env, obs, prefix)
        if not ok:
            o = SubtaskOutcome(name, int(seed), False, 0, float("nan"), False, False, "setup")
        else:
            o, _, _ = _attempt(env, controller, cfg, name, obs, int(seed))
        outcomes[name].append(o)
        report.episodes.append({"protocol": "subtask", **asdict(o)})
    report.per_subtask = {n: summarize(v) for n, v in outcomes.items()}


def _sequence(
    env: Any,
    controller: PolicyController,
    cfg: EvalConfig,
    names: Sequence[str],
    report: EvalReport,
    progress: bool,
) -> None:
    """All sub-tasks in order from one reset, each prompted in turn."""
    from tqdm import tqdm

    from assistron.sim import subtasks as sim_subtasks

    partial, completed = [], {n: 0 for n in names}
    for seed in tqdm(list(cfg.seeds), desc="policy eval (sequence)", disable=not progress):
        obs, _ = env.reset(seed=int(seed))
        for name in names:
            settle = round(cfg.settle_seconds * 15.0)
            o, obs, done = _attempt(env, controller, cfg, name, obs, int(seed), settle)
            report.episodes.append({"protocol": "sequence", **asdict(o)})
            completed[name] += int(o.success)
            if done:
                break
        final = sim_subtasks.evaluate(env.model, env.data, env.config.tasks)
        partial.append(sim_subtasks.partial_success(final))
    n = len(cfg.seeds)
    report.sequence = {
        "seeds": n,
        "mean_partial_success": float(np.mean(partial)) if partial else None,
        "partial_success": partial,
        "subtask_completion_rate": {k: v / n for k, v in completed.items()} if n else {},
    }


def write_report(report: EvalReport, path: str | Path) -> Path:
    """Write ``report`` as JSON (creating folders)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(asdict(report), indent=2, default=float) + "\n")
    return path
