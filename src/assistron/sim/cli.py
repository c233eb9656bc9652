"""``assistron sim ...``: render the scene, record scripted-expert demonstrations, evaluate.

Heavy imports (mujoco, the env) stay inside the handlers so that ``assistron --help`` is fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from assistron.errors import ConfigError


def register(subparsers) -> None:
    """Add the ``sim`` command group to the top-level ``assistron`` parser."""
    sim = subparsers.add_parser("sim", help="MuJoCo scene-recovery world (render, expert, eval)")
    sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")

    r = sub.add_parser("render", help="write initial- and goal-scene PNGs from both cameras")
    _scene_options(r, "output directory", "the scene's seed")
    r.set_defaults(func=_render)

    e = sub.add_parser("expert", help="record scripted-expert demonstrations (LeRobot v3 layout)")
    e.add_argument("--episodes", type=int, default=10)
    _scene_options(e, "dataset root directory", "first seed; episode k uses seed+k")
    e.add_argument(
        "--subtasks",
        default="all",
        help="comma-separated sub-task ids, or 'all' (one episode per sub-task each)",
    )
    e.add_argument("--keep-failures", action="store_true", help="also save failed episodes")
    e.add_argument(
        "--perturb",
        action="store_true",
        help="inject action noise, hesitations and aborted approaches (near-miss "
        "negatives for the interaction detector)",
    )
    e.add_argument(
        "--sequence",
        action="store_true",
        help="chain the sub-tasks in one scene (one episode per sub-task, the next "
        "starting where the previous ended) instead of a fresh scene each",
    )
    e.set_defaults(func=_expert)

    v = sub.add_parser("eval-expert", help="expert success per sub-task over seeds (no cameras)")
    v.add_argument("--seeds", type=int, default=20)
    v.add_argument("--subtasks", default="all")
    v.set_defaults(func=_eval_expert)


def _scene_options(p: argparse.ArgumentParser, out_help: str, seed_help: str) -> None:
    """``--out``, ``--seed``, ``--size`` and ``--domain-randomization`` (render and expert)."""
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--size", type=int, default=224, help="camera image size (square)")
    p.add_argument(
        "--domain-randomization",
        action="store_true",
        help="sample the initial scene with the wide domain-randomization preset",
    )


def _parse_subtasks(text: str) -> tuple[str, ...]:
    from assistron.sim.subtasks import check_names, subtask_names

    if text == "all":
        return subtask_names()
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise ConfigError(f"no sub-task in {text!r}; use 'all' or any of {subtask_names()}")
    return check_names(names)


def _randomization(dr: bool):
    from assistron.sim.randomization import RandomizationConfig

    return RandomizationConfig.domain_randomized() if dr else RandomizationConfig()


def _render(args: argparse.Namespace) -> int:
    from PIL import Image

    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    if args.size < 16:
        raise ConfigError("--size must be >= 16 pixels")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    env = SceneRecoveryEnv(
        EnvConfig(image_size=args.size, randomization=_randomization(args.domain_randomization))
    )
    written = []
    for name, options in (("initial", None), ("goal", {"goal": True})):
        obs, _ = env.reset(seed=args.seed, options=options)
        for cam in ("exterior", "wrist"):
            path = out / f"{name}_{cam}.png"
            Image.fromarray(obs[f"{cam}_image"]).save(path)
            written.append(path)
        for cam, label in (("exterior", "overview"), ("overview", "front")):
            path = out / f"{name}_{label}.png"
            Image.fromarray(env.render_camera(cam, 480, 640)).save(path)
            written.append(path)
    env.close()
    for p in written:
        print(p)
    return 0


def _record_episode(env, writer, subtask: str, obs, info, seed: int, args) -> tuple:
    """Run the expert on ``subtask`` from the env's state, adding frames; save the episode (a
    failure only with ``--keep-failures``). Returns (success, saved, obs, info, env ended)."""
    import numpy as np

    from assistron import recording
    from assistron.sim.expert import PerturbConfig, perturbed, solve
    from assistron.sim.subtasks import get_subtask

    ended = False
    steps = solve(env, subtask)
    if args.perturb:
        steps = perturbed(steps, PerturbConfig(), np.random.default_rng(seed))
    for step in steps:
        state = np.concatenate([obs["joint_position"], obs["gripper_position"]])
        writer.add_frame(
            {
                recording.EXTERIOR_KEY: obs["exterior_image"],
                recording.WRIST_KEY: obs["wrist_image"],
                "observation.state": state.astype(np.float32),
                "action": step.action,
                "gripper_state": obs["gripper_position"],
                "control_mode": recording.CONTROL_MODES.index("EXPERT"),
                "phase": step.phase,
                "interaction": step.interaction,
                "subtask_success": bool(info["success"][subtask]),
            }
        )
        obs, _, term, trunc, info = env.step(step.action)
        if term or trunc:
            ended = True
            break
    ok = bool(info["success"][subtask])
    saved = bool(writer.num_buffered_frames) and (ok or args.keep_failures)
    if saved:
        extras = {"seed": seed, "subtask": subtask, "success": ok}
        writer.save_episode(task=get_subtask(subtask).prompt, extras=extras)
    else:
        writer.discard_episode()
    return ok, saved, obs, info, ended


def _expert(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from assistron import recording
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv

    if args.episodes < 1:
        raise ConfigError("--episodes must be >= 1")
    if args.size % 2:
        raise ConfigError("--size must be even (H.264 / yuv420p video)")
    subtasks = _parse_subtasks(args.subtasks)
    extras = {
        "phase": recording.Feature("string", (1,), default=""),
        "interaction": recording.Feature("bool", (1,), default=False),
        "subtask_success": recording.Feature("bool", (1,), default=False),
    }
    features = recording.default_features((args.size, args.size, 3), extras=extras)
    env = SceneRecoveryEnv(
        EnvConfig(image_size=args.size, randomization=_randomization(args.domain_randomization))
    )
    saved = failed = 0
    with recording.EpisodeWriter(args.out, fps=15, features=features) as writer:
        bar = tqdm(total=args.episodes, desc="expert episodes", unit="ep")
        k = 0
        while k < args.episodes:
            seed = args.seed + k
            obs, info = env.reset(seed=seed)
            # --sequence: one scene, the sub-tasks in order, one episode (prompt) each
            plan = subtasks if args.sequence else (subtasks[k % len(subtasks)],)
            for subtask in plan:
                if k >= args.episodes:
                    break
                ok, n, obs, info, ended = _record_episode(
                    env, writer, subtask, obs, info, seed, args
                )
                saved += n
                failed += not ok
                k += 1
                bar.update(1)
                if ended:
                    break
        bar.close()
    env.close()
    print(f"saved {saved} episode(s) to {args.out} ({failed} expert failure(s))")
    return 0


def _eval_expert(args: argparse.Namespace) -> int:
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.sim.expert import rollout

    if args.seeds < 1:
        raise ConfigError("--seeds must be >= 1")
    subtasks = _parse_subtasks(args.subtasks)
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    print(f"{'sub-task':<24} success")
    for name in subtasks:
        ok = sum(rollout(env, (name,), seed=s).success[name] for s in range(args.seeds))
        print(f"{name:<24} {ok}/{args.seeds}")
    return 0
