"""``assistron policy ...``: record expert demos, train and evaluate the embedded policy, and
import openpi's pi05_droid as a LeRobot checkpoint (``import-openpi``).

Heavy imports (torch, mujoco) stay inside the handlers so that ``assistron --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from assistron.errors import ConfigError

DEFAULT_RESULTS = Path("benchmarks/results/policy.json")


def _seed_list(text: str) -> list[int]:
    """``"0-19"`` or ``"0,3,7"`` -> list of ints."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                lo, hi = part.split("-", 1)
                out.extend(range(int(lo), int(hi) + 1))
            else:
                out.append(int(part))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(
                f"bad seeds {text!r}; write e.g. 0-19 or 0,3,7"
            ) from exc
    if not out:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}; write e.g. 0-19 or 0,3,7")
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``policy`` command group (record / train / eval)."""
    from assistron.policies.training.state.cli import register_state

    p = subparsers.add_parser("policy", help="embedded flow-matching policy (stand-in for pi0.5)")
    sub = p.add_subparsers(dest="policy_command", metavar="ACTION")
    register_state(sub)  # assistron policy state record|train|eval (privileged, an upper bound)

    _add_record(sub)
    _add_train(sub)
    _add_eval(sub)
    _add_import_openpi(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _add_record(sub: argparse._SubParsersAction) -> None:
    """``assistron policy record``."""
    rec = sub.add_parser("record", help="record scripted-expert demonstrations")
    rec.add_argument("--out", type=Path, required=True, help="recording root (appends)")
    rec.add_argument(
        "--seeds",
        type=_seed_list,
        default=_seed_list("1000-1039"),
        help="scene seeds (default 1000-1039; evaluation uses 0-19)",
    )
    rec.add_argument("--subtasks", nargs="+", default=None, help="sub-tasks (default: all five)")
    rec.add_argument(
        "--randomization",
        choices=("default", "broad", "dr", "mixed"),
        default="default",
        help="scene distribution: the paper's table, broad (layout/objects/distractors/light/"
        "camera), dr (wide preset), or mixed (every third seed dr, others broad)",
    )
    rec.add_argument(
        "--dart-noise",
        type=float,
        default=0.0,
        help="DART recovery data: std (rad/s) of noise on the executed joint velocities; "
        "the clean expert action is the label (default 0)",
    )
    rec.set_defaults(func=_record)


def _add_train(sub: argparse._SubParsersAction) -> None:
    """``assistron policy train``."""
    tr = sub.add_parser("train", help="train on recorded demonstrations (resumable)")
    tr.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="recording root(s) (LeRobot-v3 layout); several are concatenated",
    )
    tr.add_argument(
        "--out",
        type=Path,
        default=Path("outputs/policy/run"),
        help="run folder: last.pt, train_log.jsonl, summary.json",
    )
    tr.add_argument("--steps", type=int, default=8000)
    tr.add_argument("--batch-size", type=int, default=64)
    tr.add_argument("--lr", type=float, default=3e-4)
    tr.add_argument("--warmup-steps", type=int, default=300)
    tr.add_argument("--save-every", type=int, default=250)
    tr.add_argument("--image-size", type=int, default=64)
    tr.add_argument("--width", type=int, default=128)
    tr.add_argument("--depth", type=int, default=4)
    tr.add_argument("--pad-mode", choices=("zeros", "latent"), default="zeros")
    tr.add_argument("--tasks", nargs="+", default=None, help="keep only these prompts")
    tr.add_argument("--max-episodes", type=int, default=None)
    tr.add_argument("--threads", type=int, default=2)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="wall-clock budget: save and stop when spent (resume later)",
    )
    tr.add_argument(
        "--paraphrases",
        action="store_true",
        help="augment prompts with each sub-task's train_phrases (assistron.sim.subtasks)",
    )
    tr.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="fine-tune from this checkpoint (its weights and statistics)",
    )
    tr.add_argument("--no-resume", action="store_true", help="start over even if last.pt exists")
    tr.add_argument(
        "--export",
        type=Path,
        default=None,
        help="also copy the final checkpoint here (without optimizer state)",
    )
    tr.set_defaults(func=_train)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    """``assistron policy eval``."""
    ev = sub.add_parser("eval", help="closed-loop policy-alone rollouts in the simulator")
    ev.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="embedded-policy checkpoint (.pt or run folder); default: shipped one",
    )
    ev.add_argument(
        "--seeds",
        type=_seed_list,
        default=_seed_list("0-19"),
        help="held-out scene seeds (default 0-19)",
    )
    ev.add_argument(
        "--subtasks",
        nargs="+",
        default=None,
        help="sub-tasks (default: those the checkpoint was trained on)",
    )
    ev.add_argument("--max-subtask-seconds", type=float, default=20.0)
    ev.add_argument("--replan-steps", type=int, default=8)
    ev.add_argument("--num-steps", type=int, default=10)
    ev.add_argument(
        "--paraphrases",
        action="store_true",
        help="prompt with the simulated users' own wordings (held out from training)",
    )
    ev.add_argument("--no-sequence", action="store_true")
    ev.add_argument("--no-per-subtask", action="store_true")
    ev.add_argument("--threads", type=int, default=1)
    ev.add_argument("--out", type=Path, default=DEFAULT_RESULTS)
    ev.set_defaults(func=_eval)


def _add_import_openpi(sub: argparse._SubParsersAction) -> None:
    """``assistron policy import-openpi``."""
    imp = sub.add_parser(
        "import-openpi",
        help="openpi's pi05_droid (after openpi's JAX -> PyTorch converter) -> a LeRobot "
        "checkpoint for --policy lerobot:OUT",
        description="Write OUT, a LeRobot PI05 checkpoint with DROID's layout, statistics, "
        "camera mapping and action space, from SRC, the folder openpi's "
        "examples/convert_jax_model_to_pytorch.py wrote (docs/lerobot.md).",
    )
    imp.add_argument("src", type=Path, help="openpi's converted folder (model.safetensors, ...)")
    imp.add_argument("out", type=Path, help="the LeRobot checkpoint folder to write")
    imp.add_argument(
        "--norm-stats",
        type=Path,
        default=None,
        help="openpi's norm_stats.json (default: SRC/norm_stats.json or "
        "SRC/assets/droid/norm_stats.json)",
    )
    imp.add_argument(
        "--tokenizer",
        default="google/paligemma-3b-pt-224",
        help="PaliGemma's tokenizer: a hub id or a local folder (saved into OUT; default "
        "google/paligemma-3b-pt-224, gated on the hub)",
    )
    imp.add_argument(
        "--speed",
        type=float,
        default=None,
        help="fraction of DROID's trained speed to execute at, in (0, 1] (default 1/3, the "
        "paper authors' deployment; 1 = DROID's own scale); `lerobot:OUT?speed=F` overrides it",
    )
    imp.add_argument("--overwrite", action="store_true", help="replace a non-empty OUT")
    imp.set_defaults(func=_import_openpi)


def _import_openpi(args: argparse.Namespace) -> int:
    from assistron.policies.lerobot.openpi import import_openpi

    summary = import_openpi(
        args.src,
        args.out,
        norm_stats=args.norm_stats,
        tokenizer=args.tokenizer,
        **({} if args.speed is None else {"speed": args.speed}),
        overwrite=args.overwrite,
    )
    print(json.dumps(summary, indent=2))
    return 0


def _record(args: argparse.Namespace) -> int:
    from assistron.policies.training.demos import record_expert_demos

    result = record_expert_demos(
        args.out,
        args.seeds,
        args.subtasks,
        randomization=args.randomization,
        dart_noise=args.dart_noise,
        noise_seed=args.seeds[0],
    )
    print(json.dumps(result, indent=2))
    return 0


def _train(args: argparse.Namespace) -> int:
    import torch

    from assistron.policies.embedded.config import EmbeddedPolicyConfig
    from assistron.policies.training.data import read_episodes
    from assistron.policies.training.train import TrainConfig, train

    if args.steps < 1 or args.batch_size < 1:
        raise ConfigError("--steps and --batch-size must be >= 1")
    torch.set_num_threads(args.threads)
    pcfg = EmbeddedPolicyConfig(
        image_size=args.image_size, width=args.width, depth=args.depth, pad_mode=args.pad_mode
    )
    episodes = []
    for root in args.data:
        episodes += read_episodes(
            root,
            pcfg.cameras,
            image_size=pcfg.image_size,
            max_episodes=args.max_episodes,
            tasks=args.tasks,
        )
    tcfg = TrainConfig(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        warmup_steps=args.warmup_steps,
        save_every=args.save_every,
        seed=args.seed,
        num_threads=args.threads,
        max_minutes=args.max_minutes,
        paraphrases=args.paraphrases,
        init_from=str(args.init_from) if args.init_from else None,
    )
    summary = train(episodes, args.out, pcfg, tcfg, resume=not args.no_resume)
    if args.export is not None:
        from assistron.policies.embedded.policy import EmbeddedPolicy

        EmbeddedPolicy.load(args.out / "last.pt", expected_layout=None).save(args.export)
        summary["exported"] = str(args.export)
    print(json.dumps(summary, indent=2))
    return 0


def _eval(args: argparse.Namespace) -> int:
    import torch

    from assistron.policies.embedded.policy import EmbeddedPolicy
    from assistron.policies.training.evaluate import EvalConfig, evaluate_policy, write_report
    from assistron.sim import subtasks as sim_subtasks

    torch.set_num_threads(args.threads)
    policy = EmbeddedPolicy.load(args.checkpoint)
    subtasks = args.subtasks
    if subtasks is None:
        trained = {sim_subtasks.by_prompt(t) for t in policy.metadata.get("tasks", [])} - {None}
        subtasks = [s.name for s in trained] or list(sim_subtasks.subtask_names())
        subtasks = [s for s in sim_subtasks.subtask_names() if s in subtasks]
    sim_subtasks.check_names(subtasks)
    cfg = EvalConfig(
        seeds=args.seeds,
        subtasks=tuple(subtasks),
        max_subtask_seconds=args.max_subtask_seconds,
        replan_steps=args.replan_steps,
        num_steps=args.num_steps,
        sequence=not args.no_sequence,
        per_subtask=not args.no_per_subtask,
        paraphrases=args.paraphrases,
    )
    report = evaluate_policy(policy, cfg)
    report.meta["checkpoint"] = str(args.checkpoint or "default")
    path = write_report(report, args.out)
    print(
        json.dumps(
            {
                "per_subtask": report.per_subtask,
                "sequence": {k: v for k, v in report.sequence.items() if k != "partial_success"},
                "written": str(path),
            },
            indent=2,
        )
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m assistron.policies.training.cli policy train ...``)."""
    import sys

    parser = argparse.ArgumentParser(prog="assistron")
    register(parser.add_subparsers(dest="command", metavar="COMMAND"))
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (FileNotFoundError, ValueError) as exc:
        print(f"assistron: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
