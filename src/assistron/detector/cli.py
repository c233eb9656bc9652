"""``assistron detector train|eval``: train and evaluate the interaction detector.

Heavy imports (torch, torchvision) stay inside the handlers so that ``assistron --help`` is fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from assistron.errors import ConfigError, MissingFileError


def register(subparsers: Any) -> None:
    """Add the ``detector`` command group to the top-level parser's subparsers."""
    p = subparsers.add_parser(
        "detector", help="interaction detector (ResNet-18): train / eval", description=__doc__
    )
    sub = p.add_subparsers(dest="detector_command", metavar="COMMAND")
    p.set_defaults(func=lambda _a: (p.print_help(), 2)[1])

    def data_args(q: argparse.ArgumentParser) -> None:
        src = q.add_mutually_exclusive_group()
        src.add_argument("--episodes", type=Path, help="recording root (assistron.recording)")
        src.add_argument(
            "--synthetic", type=int, metavar="N", help="use N synthetic episodes (smoke test)"
        )
        q.add_argument("--gripper-key", default=None, help="gripper feature of the recording")
        q.add_argument("--test-fraction", type=float, default=0.2, help="held-out episodes")
        q.add_argument(
            "--group-by",
            default=None,
            metavar="KEY",
            help="split whole groups of episodes by this recording extra (e.g. seed = scene)",
        )
        q.add_argument("--seed", type=int, default=0, help="seed of the split and training")
        q.add_argument("--threads", type=int, default=2, help="torch CPU threads")
        q.add_argument("--no-progress", action="store_true", help="hide progress bars")

    t = sub.add_parser("train", help="train a dual (paper) or unified detector")
    data_args(t)
    t.add_argument("--variant", choices=("dual", "unified"), default="dual")
    t.add_argument("--no-augment", action="store_true", help="train without augmentation")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--lr", type=float, default=1e-4)
    t.add_argument("--weight-decay", type=float, default=1e-4)
    t.add_argument("--image-size", type=int, default=96, help="input resolution (paper: 224)")
    t.add_argument("--max-steps", type=int, default=None, help="stop each net after N steps")
    t.add_argument("--frame-stride", type=int, default=1, help="train on every n-th frame")
    t.add_argument("--weights", type=Path, default=None, help="local ImageNet resnet18 .pth")
    t.add_argument("--out", type=Path, default=Path("detector.pt"), help="detector file")
    t.add_argument("--log", type=Path, default=None, help="JSON-lines log, one line per epoch")
    t.add_argument("--report", type=Path, default=None, help="JSON training report")
    t.set_defaults(func=train_handler)

    e = sub.add_parser("eval", help="accuracy / AP of a detector on held-out episodes")
    data_args(e)
    e.add_argument("--detector", type=Path, required=True, help="file from `detector train`")
    e.add_argument(
        "--split",
        choices=("test", "all"),
        default="test",
        help="'test': the episodes held out at training (stored in the file); 'all': every one",
    )
    e.add_argument("--threshold", type=float, default=0.5, help="tau_it for accuracy")
    e.add_argument("--report", type=Path, default=None, help="JSON report")
    e.add_argument("--plot", type=Path, default=None, help="PNG of p_it along one test episode")
    e.set_defaults(func=eval_handler)


def _source(args: argparse.Namespace) -> str:
    if args.episodes is None and args.synthetic is None:
        raise ConfigError("give the data: --episodes ROOT (a recording) or --synthetic N")
    if args.synthetic is not None:
        return f"synthetic:{args.synthetic}"
    return str(Path(args.episodes).resolve())


def _load_episodes(
    args: argparse.Namespace, image_size: int | None, indices: list[int] | None = None
) -> tuple[list, str]:
    """Episodes of --synthetic N or --episodes ROOT (all, or those at ``indices``)."""
    source = _source(args)
    if args.synthetic is not None:
        from assistron.testing.detector import make_synthetic_episodes  # a smoke test's data

        if args.synthetic < 2:
            raise ConfigError("--synthetic needs at least 2 episodes (train and test)")
        eps = make_synthetic_episodes(args.synthetic, seed=10_000)
        if indices is not None:
            if max(indices) >= len(eps):
                raise ConfigError(f"{source} has no episode {max(indices)}; use --split all")
            eps = [eps[i] for i in indices]
        return eps, source
    from assistron.detector.data import load_recorded_episodes
    from assistron.recording import EpisodeReader

    if indices is not None and Path(args.episodes).exists():
        n = EpisodeReader(args.episodes).num_episodes
        if max(indices) >= n:
            raise ConfigError(
                f"{source} has {n} episodes but the stored test split needs {max(indices) + 1}; "
                "was the recording changed? use --split all"
            )
    eps = load_recorded_episodes(
        args.episodes,
        indices,
        gripper_key=args.gripper_key,
        image_size=image_size,
        progress=not args.no_progress,
    )
    return eps, source


def episode_groups(episodes: list, key: str | None) -> list | None:
    """Group key of each episode (a recording extra such as ``seed``), or None."""
    if key is None:
        return None
    missing = [i for i, e in enumerate(episodes) if key not in e.get("extras", {})]
    if missing:
        raise ConfigError(
            f"--group-by {key}: episode {missing[0]} has no extra {key!r}; leave --group-by out"
        )
    return [e["extras"][key] for e in episodes]


def _write_json(path: Path | None, obj: Any) -> None:
    text = json.dumps(obj, indent=2)
    if path is None:
        print(text)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")
    print(f"wrote {path}")


def train_handler(args: argparse.Namespace) -> int:
    """Train on the training split and save the detector (with the split in its metadata)."""
    import torch

    from assistron.detector.labels import split_episodes
    from assistron.detector.train import TrainConfig, train_detector

    if args.weights is not None and not Path(args.weights).is_file():
        raise MissingFileError(
            f"--weights {args.weights} does not exist; pass a local torchvision resnet18 "
            "ImageNet state_dict or leave --weights out (random init)"
        )
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(
        lr=args.lr,
        weight_decay=args.weight_decay,
        batch_size=args.batch_size,
        epochs=args.epochs,
        image_size=args.image_size,
        augment=not args.no_augment,
        seed=args.seed,
        num_threads=args.threads,
        max_steps=args.max_steps,
        frame_stride=args.frame_stride,
        imagenet_weights=None if args.weights is None else str(args.weights),
    )
    episodes, source = _load_episodes(args, args.image_size)
    train_ids, test_ids = split_episodes(
        len(episodes), args.test_fraction, args.seed, episode_groups(episodes, args.group_by)
    )
    split = {
        "source": source,
        "group_by": args.group_by,
        "gripper_key": args.gripper_key,
        "seed": args.seed,
        "test_fraction": args.test_fraction,
        "train_ids": train_ids,
        "test_ids": test_ids,
    }
    det, report = train_detector(
        [episodes[i] for i in train_ids],
        cfg,
        args.variant,
        log_path=args.log,
        progress=not args.no_progress,
        meta={"split": split},
    )
    det.save(args.out)
    report["split"] = split
    report["out"] = str(args.out)
    print(f"saved {args.variant} detector to {args.out}")
    _write_json(args.report, report)
    return 0


def eval_handler(args: argparse.Namespace) -> int:
    """Evaluate a saved detector; the report mirrors the paper's table (overall / close / open)."""
    import torch

    from assistron.detector.evaluate import evaluate_detector, plot_episode
    from assistron.detector.model import InteractionDetector

    torch.set_num_threads(args.threads)
    det = InteractionDetector.load(args.detector)
    if args.gripper_key is None:  # label with the gripper signal the detector was trained on
        args.gripper_key = det.config.meta.get("gripper_key") or (
            det.config.meta.get("split") or {}
        ).get("gripper_key")
    ids: list[int] | None = None
    if args.split == "test":
        split = det.config.meta.get("split")
        if not split:
            raise ConfigError(
                f"{args.detector} stores no train/test split; evaluate with --split all on "
                "episodes it was not trained on"
            )
        source = _source(args)
        if split.get("source") != source:
            raise ConfigError(
                f"{args.detector} was trained on {split.get('source')!r}, not {source!r}; pass "
                "the same --episodes / --synthetic, or --split all for other episodes"
            )
        ids = [int(i) for i in split["test_ids"]]
    test, source = _load_episodes(args, det.config.image_size, ids)
    ids = list(range(len(test))) if ids is None else ids
    result = evaluate_detector(det, test, args.threshold)
    result.update({"detector": str(args.detector), "variant": det.config.variant, "episodes": ids})
    if args.plot is not None:
        plot_episode(det, test[0], args.plot, args.threshold, f"p_it along episode {ids[0]}")
        result["plot"] = str(args.plot)
    o = result["overall"]
    print(f"accuracy {o['accuracy']:.3f}  AP {o['ap']:.3f}  ({o['n']} frames)")
    _write_json(args.report, result)
    return 0
