"""DAgger rounds for the privileged-state prior (rung c', issue 22).

    # once: users' states on training scenes (scene seeds 5000-5016), the base demonstrations
    .venv/bin/python benchmarks/start_states.py capture --methods direct --seed 5000 \
        --out outputs/dagger/users_5000
    .venv/bin/python benchmarks/state_prior.py record --work outputs/state_prior
    # a round: prior-alone states from the users' ones, expert labels, fine-tuning, score
    .venv/bin/python benchmarks/dagger.py round 1 \
        --init src/assistron/policies/checkpoints/state_prior.pt \
        --users outputs/dagger/users_5000 --out outputs/dagger/r1
    .venv/bin/python benchmarks/dagger.py round 2 --init outputs/dagger/r1/prior.pt \
        --previous outputs/dagger/r1/labels ... --out outputs/dagger/r2

    # the vision stand-in (rung b'): the same rounds with camera frames, fine-tuning the
    # embedded policy on a replay of its base demonstrations plus the labels
    .venv/bin/python -m assistron.app.cli policy record --out outputs/dagger_vision/base \
        --seeds 2000-2019 --randomization mixed --dart-noise 0.05
    .venv/bin/python -m assistron.app.cli policy record --out outputs/dagger_vision/base_table \
        --seeds 1000-1009
    .venv/bin/python benchmarks/dagger.py vision-round 1 \
        --init src/assistron/policies/checkpoints/embedded_v3.pt \
        --users outputs/dagger/users_5000 --out outputs/dagger_vision/r1

Each round labels (a) every ``--user-every``-th user state (round 1 only; later rounds reuse
them) and (b) the states the ``--init`` prior reaches alone from ``--prior-starts`` of them;
fine-tunes ``--init`` on the base demonstrations plus the labels of every round so far; exports
``OUT/prior.pt``; scores it from the frozen start states (``benchmarks/start_states.py``'s
protocol) into ``benchmarks/results/start_states.json`` as ``c_dagger_rN``; and writes
``OUT/round.json`` (counts, wall times, training summary).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from assistron.util.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
BASE = [ROOT / "outputs/state_prior" / g for g in ("demos_a", "demos_b", "demos_c")]
VISION_BASE = [ROOT / "outputs/dagger_vision" / g for g in ("base", "base_table")]


def _labelled_once(args: argparse.Namespace, out: Path, load_prior, label) -> tuple[dict, Path]:
    """The round's log so far and its labels folder ``out/labels``: the states of
    :func:`_todo` labelled by ``label(states, folder) -> counts`` the first time, read back
    from ``done.json`` on a rerun."""
    from assistron.experiments import dagger as D
    from assistron.experiments import start_states as SS

    log: dict = {"round": args.n, "init": str(args.init), "started": time.strftime("%H:%M:%S")}
    users = SS.load_candidates(args.users)
    D.check_training_states(users)
    labels = out / "labels"
    if (labels / "done.json").is_file():
        log.update(json.loads((labels / "done.json").read_text()))
        return log, labels
    todo, counts = _todo(args, load_prior(args.init), users)
    log.update(counts)
    t1 = time.time()
    log.update(label_counts=label(todo, labels), label_s=round(time.time() - t1, 1))
    atomic_write_text((labels / "done.json"), json.dumps(log, indent=1))
    return log, labels


def _todo(args: argparse.Namespace, prior, users) -> tuple[list, dict]:
    """The states a round labels: where ``prior`` drives itself from ``--prior-starts`` of the
    users' states (every ``--prior-every``-th), and in round 1 every ``--user-every``-th user
    state."""
    import numpy as np

    from assistron.experiments import dagger as D

    rng = np.random.default_rng(args.n)
    picked = rng.choice(len(users), size=min(args.prior_starts, len(users)), replace=False)
    starts = [users[i] for i in sorted(picked)]
    visited = D.prior_states(prior, starts, time_s=args.prior_time, seed=args.n)
    todo = visited[:: args.prior_every]
    if args.n == 1:
        todo = users[:: args.user_every] + todo
    return todo, {"prior_states": len(visited), "labelled_states": len(todo)}


def _finish(args: argparse.Namespace, out: Path, log: dict, t0: float, spec: str, label: str):
    """Write ``out/round.json``, print it, and score ``spec`` from the frozen start states as
    ``label`` (unless ``--no-score``)."""
    log["wall_s"] = round(time.time() - t0, 1)
    atomic_write_text((out / "round.json"), json.dumps(log, indent=1, default=str) + "\n")
    print(json.dumps({k: v for k, v in log.items() if k != "train"}, indent=1, default=str))
    if not args.score:
        return 0
    from start_states import main as score_main

    return score_main(["score", "--policy", spec, "--label", label])


def run_round(args: argparse.Namespace) -> int:
    from assistron.experiments import dagger as D
    from assistron.policies.state.policy import StatePriorPolicy
    from assistron.policies.training.state.demos import read_state_demos
    from assistron.policies.training.state.train import export_checkpoint

    def label(todo: list, folder: Path) -> dict:
        episodes, counts = D.label_states(
            todo, max_steps=args.max_steps, seed=args.n, workers=args.workers
        )
        D.write_labels(folder, episodes)
        return counts

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    log, labels_dir = _labelled_once(args, out, StatePriorPolicy.load, label)
    all_labels = [Path(p) for p in args.previous] + [labels_dir]
    episodes = read_state_demos([*BASE, *all_labels])
    log["train_episodes"] = len(episodes)
    log["label_frames"] = int(sum(len(e) for e in episodes if e.scenes == "dagger"))
    t2 = time.time()
    summary = D.finetune(
        args.init, episodes, out / "run", steps=args.steps, lr=args.lr, max_minutes=args.max_minutes
    )
    log.update(train=summary, train_wall_s=round(time.time() - t2, 1))
    export_checkpoint(out / "run" / "last.pt", out / "prior.pt")
    return _finish(args, out, log, t0, f"state:{out / 'prior.pt'}", f"c_dagger_r{args.n}")


def run_vision_round(args: argparse.Namespace) -> int:
    from assistron.experiments import dagger as D
    from assistron.policies.embedded.policy import EmbeddedPolicy
    from assistron.policies.training.data import read_episodes
    from assistron.policies.training.train import TrainConfig, train

    def label(todo: list, folder: Path) -> dict:
        return D.label_states_vision(
            todo, folder, args.max_steps, seed=args.n, workers=args.workers
        )[1]

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    log, labels = _labelled_once(args, out, EmbeddedPolicy.load, label)
    missing = [str(r) for r in args.base if not (r / "meta").is_dir()]
    if missing:
        raise SystemExit(f"no base recording at {missing}: record them first (module docstring)")
    roots = [*args.base, *(Path(p) for p in args.previous), labels]
    parts = [
        r
        for root in roots
        for r in ([root] if (root / "meta").is_dir() else sorted(root.glob("part-*")))
    ]
    episodes = [e for r in parts for e in read_episodes(r, image_size=64)]
    log["train_episodes"] = len(episodes)
    tcfg = TrainConfig(
        steps=args.steps,
        batch_size=32,
        lr=args.lr,
        warmup_steps=200,
        save_every=500,
        num_threads=2,
        max_minutes=args.max_minutes,
        paraphrases=True,
        init_from=str(args.init),
    )
    t2 = time.time()
    summary = train(episodes, out / "run", train_config=tcfg)
    log.update(train=summary, train_wall_s=round(time.time() - t2, 1))
    EmbeddedPolicy.load(out / "run" / "last.pt", expected_layout=None).save(out / "prior.pt")
    spec = f"embedded:{out / 'prior.pt'}"
    return _finish(args, out, log, t0, spec, f"b_dagger_r{args.n}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("round")
    r.add_argument("n", type=int)
    r.add_argument("--init", type=Path, required=True, help="the previous round's prior")
    r.add_argument(
        "--users",
        type=Path,
        nargs="+",
        required=True,
        help="capture folders of users on training scenes",
    )
    r.add_argument("--previous", nargs="*", default=[], help="earlier rounds' labels folders")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--user-every", type=int, default=3)
    r.add_argument("--prior-starts", type=int, default=300)
    r.add_argument("--prior-time", type=float, default=10.0)
    r.add_argument("--prior-every", type=int, default=1)
    r.add_argument("--max-steps", type=int, default=225)
    r.add_argument("--workers", type=int, default=2, help="processes for the expert labels")
    r.add_argument("--steps", type=int, default=4000)
    r.add_argument("--lr", type=float, default=3e-4)
    r.add_argument("--max-minutes", type=float, default=None)
    r.add_argument("--no-score", dest="score", action="store_false")
    r.set_defaults(func=run_round)
    v = sub.add_parser("vision-round", help="a round for the vision stand-in (rung b')")
    v.add_argument("n", type=int)
    v.add_argument("--init", type=Path, required=True, help="the previous round's checkpoint")
    v.add_argument("--users", type=Path, nargs="+", required=True)
    v.add_argument("--previous", nargs="*", default=[], help="earlier rounds' labels folders")
    v.add_argument("--out", type=Path, required=True)
    v.add_argument(
        "--base", type=Path, nargs="+", default=VISION_BASE, help="base recordings to replay"
    )
    v.add_argument("--user-every", type=int, default=6)
    v.add_argument("--prior-starts", type=int, default=100)
    v.add_argument("--prior-time", type=float, default=10.0)
    v.add_argument("--prior-every", type=int, default=2)
    v.add_argument("--max-steps", type=int, default=225)
    v.add_argument("--workers", type=int, default=2, help="processes for the expert labels")
    v.add_argument("--steps", type=int, default=3000)
    v.add_argument("--lr", type=float, default=1e-4)
    v.add_argument("--max-minutes", type=float, default=None)
    v.add_argument("--no-score", dest="score", action="store_false")
    v.set_defaults(func=run_vision_round)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.path.insert(0, str(Path(__file__).parent))
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
