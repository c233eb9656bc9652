"""``assistron policy state record|train|eval``: the privileged-state prior's command group.

PRIVILEGED: an upper bound on the prior (object poses + proprioception), not a VLA. Hook it into
``assistron policy`` with ``register_state(policy_subparsers)``. Heavy imports stay inside the
handlers.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

_log = logging.getLogger(__name__)


def _seeds(text: str) -> list[int]:
    """``"2000-2069"`` or ``"3,5,9"`` -> list of ints."""
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            lo, sep, hi = part.partition("-")
            out.extend(range(int(lo), int(hi) + 1) if sep else [int(part)])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"bad seeds {text!r}; write e.g. 0-19 or 0,3,7") from exc
    if not out:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}; write e.g. 0-19 or 0,3,7")
    return out


def register_state(subparsers: argparse._SubParsersAction) -> None:
    """Add ``state`` (record / train / eval) under the ``policy`` command group."""
    p = subparsers.add_parser(
        "state", help="privileged-state prior (object poses; an upper bound, not a VLA)"
    )
    sub = p.add_subparsers(dest="state_command", metavar="ACTION", required=True)

    rec = sub.add_parser("record", help="image-free scripted-expert demonstrations")
    rec.add_argument("--out", type=Path, required=True, help="folder (one .npz per seed)")
    rec.add_argument("--seeds", type=_seeds, required=True, help="e.g. 2000-2069")
    rec.add_argument("--subtasks", nargs="+", default=None, help="default: all five")
    rec.add_argument(
        "--randomization", choices=("default", "broad", "dr", "mixed"), default="default"
    )
    rec.add_argument("--dart-noise", type=float, default=0.0, help="rad/s on executed joints")
    rec.set_defaults(func=_record)

    tr = sub.add_parser("train", help="flow-matching training (resumable)")
    tr.add_argument("--data", type=Path, nargs="+", required=True, help="recording folder(s)")
    tr.add_argument("--out", type=Path, default=Path("outputs/state_prior/run"))
    tr.add_argument("--steps", type=int, default=8000)
    tr.add_argument("--batch-size", type=int, default=256)
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--max-minutes", type=float, default=None)
    tr.add_argument("--threads", type=int, default=1)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--export", type=Path, default=None, help="also write the inference .pt")
    tr.set_defaults(func=_train)

    ev = sub.add_parser("eval", help="closed-loop rollouts alone (the shipped policy's protocol)")
    ev.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped one")
    ev.add_argument("--seeds", type=_seeds, default=_seeds("0-19"))
    ev.add_argument("--max-subtask-seconds", type=float, default=20.0)
    ev.add_argument("--threads", type=int, default=1)
    ev.add_argument("--out", type=Path, default=Path("outputs/state_prior/eval.json"))
    ev.set_defaults(func=_eval)


def _record(args: argparse.Namespace) -> int:
    from assistron.policies.training.state.demos import record_state_demos

    summary = record_state_demos(
        args.out, args.seeds, args.subtasks, args.randomization, args.dart_noise, progress=True
    )
    _log.info("%s", json.dumps(summary))
    return 0


def _train(args: argparse.Namespace) -> int:
    from assistron.policies.training.state.demos import read_state_demos
    from assistron.policies.training.state.train import (
        StateTrainConfig,
        export_checkpoint,
        train_state_prior,
    )

    tcfg = StateTrainConfig(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        max_minutes=args.max_minutes,
        num_threads=args.threads,
        seed=args.seed,
    )
    summary = train_state_prior(read_state_demos(args.data), args.out, train_config=tcfg)
    if args.export is not None:
        export_checkpoint(args.out / "last.pt", args.export)
    _log.info("%s", json.dumps(summary))
    return 0


def _eval(args: argparse.Namespace) -> int:
    import torch

    from assistron.policies.state.policy import StatePriorPolicy
    from assistron.policies.training.evaluate import EvalConfig, write_report
    from assistron.policies.training.state.evaluate import evaluate_state_prior

    torch.set_num_threads(args.threads)
    policy = StatePriorPolicy.load(args.checkpoint)
    cfg = EvalConfig(seeds=tuple(args.seeds), max_subtask_seconds=args.max_subtask_seconds)
    report = evaluate_state_prior(policy, cfg, progress=True)
    write_report(report, args.out)
    for name, row in report.per_subtask.items():
        _log.info(
            "%-24s success %.2f  approach %d  contact %d",
            name,
            row["success_rate"],
            row["approach_failures"],
            row["contact_failures"],
        )
    _log.info("sequence mean partial success %s", report.sequence.get("mean_partial_success"))
    return 0
