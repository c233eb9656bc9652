"""``assistron experiment ...``: the paper's experiments with simulated users, and surveys."""

from __future__ import annotations

import argparse
from pathlib import Path

from assistron.control.arbitration import HOLD_RULES
from assistron.control.blenders import BLENDERS
from assistron.control.methods import METHODS
from assistron.errors import ConfigError, MissingFileError
from assistron.experiments.sweep import executor_help
from assistron.policies.registry import policy_help
from assistron.sim.subtasks import SUBTASKS
from assistron.util.flags import Flag, add_flags, flag_values


def _common(p: argparse.ArgumentParser, out: str, users: int) -> None:
    p.add_argument("--users", type=int, default=users, help=f"simulated users (default {users})")
    p.add_argument(
        "--profile",
        default=None,
        help="use one profile (expert, novice, impaired) for every user instead of "
        "the seeded population",
    )
    p.add_argument(
        "--run-users",
        type=int,
        default=None,
        metavar="K",
        help="run only the first K users of the --users population now (the same "
        "users as in the full run; rerun without it to add the rest)",
    )
    p.add_argument("--seed", type=int, default=0, help="first scene seed (user i gets seed+i)")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="parallel worker processes (--backend ray without --address: the local Ray's CPUs)",
    )
    p.add_argument(
        "--backend",
        default="local",
        help=executor_help(),
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the cluster to join (auto, or HOST:6379 of `ray "
        "start --head`); default: a local Ray with --workers CPUs",
    )
    p.add_argument(
        "--lockstep",
        type=int,
        default=16,
        metavar="N",
        help="episodes a worker steps together, with one batched policy and detector call "
        "for all of them (default %(default)s; groups are cut from the episode list, so "
        "results do not depend on --workers or the backend; 1: each episode alone). For a "
        "small sweep pick about episodes / workers",
    )
    p.add_argument("--out", type=Path, default=Path(out), help="output folder (resumable)")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="also keep each finished episode, gzip-compressed (~25 kB), under DIR/episodes "
        "(e.g. benchmarks/results/NAME: commit it); a later run, on any clone, resumes "
        "from it and refuses one recorded with other flags",
    )
    _variant_args(p)


def _variant_args(p: argparse.ArgumentParser) -> None:
    """The system every episode runs: models, cut, fusion, arbitration timers, execution."""
    from assistron.experiments.harness import EpisodeSpec

    p.add_argument("--policy", default=None, help=policy_help())
    p.add_argument("--detector", type=Path, default=None, help="interaction-detector weights")
    add_flags(p, EpisodeSpec, (*_SPEC_FLAGS, *_RENDER_FLAGS))
    _fusion_args(p)


_SPEC_FLAGS = (
    Flag("--time-limit", "time_limit_s", "seconds (paper: 420)"),
    Flag(
        "--sigma-u",
        "sigma_u_var",
        "Sigma_u of posterior guidance, (rad/s)^2 (default: LoopConfig's 5e-5); "
        "write a variant to its own --out folder",
        metavar="VAR",
    ),
    Flag(
        "--assist-hold",
        "assist_hold_s",
        "stay in ASSIST S seconds after the user lets go (default %(default)s, the authors' "
        "code; 0 with --handover-cooldown 0: Algorithm 1 as written)",
        metavar="S",
    ),
    Flag(
        "--delay",
        "simulated_delay",
        "an inference delay simulated in simulated time (seeded): seconds (0.1) "
        "or lognormal:MEDIAN,SIGMA; default: planning takes no time",
        metavar="SPEC",
    ),
    Flag(
        "--execution",
        "execution",
        "sync: a planning tick stalls the loop (Algorithm 1 step by step, the "
        "default); async: real-time chunking",
    ),
    Flag(
        "--handover-cooldown",
        "handover_cooldown_s",
        "no automatic handover for S seconds after returning to AUTO "
        "(default %(default)s); a variant goes to its own --out",
        metavar="S",
    ),
    Flag(
        "--assist-hold-rule",
        "assist_hold_rule",
        "timer: the hold lasts --assist-hold (default); agree: it also ends "
        "as soon as the detector sees no interaction and the prior's chunk "
        "goes the person's last way; until_agree: it ends only then (at most "
        "--assist-hold-max); contact: a handover lasts until the gripper changed and "
        "the detector sees no interaction (at most --assist-hold-max); backoff: the "
        "timer, doubled each time in a row the person takes the arm back within 4 s "
        "of AUTO resuming (at most --assist-hold-max) (docs/experiments.md)",
        choices=HOLD_RULES,
    ),
    Flag(
        "--intent-handover",
        "intent_handover_s",
        "beyond the paper (default off): also hand over when the VLA's gripper intent "
        "has gone unresolved for S seconds in AUTO without the detector firing (the VLA "
        "never actuates the gripper); the ASSIST lasts until the gripper resolves it, at most "
        "--assist-hold-max",
        metavar="S",
    ),
    Flag(
        "--assist-hold-max",
        "assist_hold_max_s",
        "the longest the until_agree and contact rules hold ASSIST after the "
        "person's last input (default %(default)s)",
        metavar="S",
    ),
    Flag(
        "--tau-release",
        "tau_it_release",
        "hysteresis: in ASSIST the detector's interaction lasts while p_it > P "
        "(default: tau_it, 0.5)",
        metavar="P",
    ),
    Flag(
        "--perturb",
        "perturb_rad",
        "nudge each episode's start joints by RAD (e.g. 1e-9): how much do outcomes "
        "depend on last-bit differences such as another CPU's? (docs/experiments.md)",
        metavar="RAD",
    ),
)
"""The variant flags: each sets the :class:`EpisodeSpec` field of its name (``specs_for``)."""

_RENDER_FLAGS = (
    Flag(
        "--render",
        "render_at",
        "consumer: each camera rendered at --render-scale times the size its models "
        "read (the default; docs/experiments.md, Speed); full: 224 pixels, each model "
        "downsampling",
    ),
    Flag(
        "--render-scale",
        "render_scale",
        "with --render consumer: X times the consumer's input size (default 2: 128 px "
        "for the policy's 64, 192 for the detector's 96; 1: exactly their sizes)",
        metavar="X",
    ),
)
"""The cameras' size, set on every spec after ``specs_for``."""


def _fusion_args(p: argparse.ArgumentParser) -> None:
    """The posterior fusion's own parameters (``assistron.core.guidance``; docs/guidance.md)."""
    p.add_argument(
        "--jacobian",
        choices=("identity", "vjp"),
        default=None,
        help="posterior guidance: identity (the paper's, default) or the exact vjp",
    )
    p.add_argument(
        "--prior-std",
        type=float,
        default=None,
        metavar="S",
        help="the prior's std in the policy's normalized units, for r_t^2 (default 1, the paper)",
    )
    p.add_argument(
        "--max-weight",
        type=float,
        default=None,
        metavar="W",
        help="clamp of the guidance weight (1-t)/t (default: 5 identity, none vjp)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` command group."""
    p = sub.add_parser("experiment", help="paper experiments with simulated users")
    s = p.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)

    sr = s.add_parser("scene-recovery", help="Sec. 5.1: Direct joystick vs VLA vs Assistron")
    _common(sr, "outputs/scene_recovery", 17)
    sr.add_argument("--methods", default="direct,vla,assistron", help=METHODS.help_text())
    sr.add_argument(
        "--subtasks",
        default="",
        help=f"comma-separated subset, default all; {SUBTASKS.help_text()}",
    )
    sr.set_defaults(func=_scene_recovery)

    bl = s.add_parser("blending", help="Sec. 5.2: Direct / Linear / Posterior / Diffusion")
    _common(bl, "outputs/blending", 17)
    bl.add_argument("--repeats", type=int, default=2, help="runs per user and method (paper 2)")
    bl.add_argument(
        "--blendings", default="direct,linear,posterior,diffusion", help=BLENDERS.help_text()
    )
    bl.set_defaults(func=_blending)

    sm = s.add_parser("smoothness", help="Appendix: smoothness table from a blending run")
    sm.add_argument(
        "--from",
        dest="source",
        type=Path,
        default=Path("outputs/blending"),
        help="folder of a finished `assistron experiment blending` run",
    )
    sm.set_defaults(func=_smoothness)

    sv = s.add_parser("survey", help="NASA-TLX + satisfaction survey statistics from CSV")
    sv.add_argument("csv", type=Path, help="survey CSV (schema: docs/surveys.md)")
    sv.add_argument("--out", type=Path, default=Path("outputs/survey"))
    sv.set_defaults(func=_survey)


def _users(args: argparse.Namespace):
    from assistron.users.profiles import population, profile

    if args.users < 1:
        raise ConfigError("--users must be >= 1")
    k = args.users if args.run_users is None else args.run_users
    if not 1 <= k <= args.users:
        raise ConfigError(f"--run-users must lie in 1..{args.users} (the --users population)")
    if args.profile:
        base = profile(args.profile)
        from dataclasses import replace

        return [replace(base, name=f"{base.name}{i:02d}") for i in range(k)]
    return population(args.users, seed=args.seed)[:k]


def _backend(args: argparse.Namespace) -> dict:
    """The :func:`~assistron.experiments.sweep.run_sweep` keywords of who runs the episodes."""
    if args.lockstep < 1:
        raise ConfigError("--lockstep must be >= 1 (1: every episode alone)")
    return {
        "backend": args.backend,
        "address": args.address,
        "lockstep": args.lockstep,
        "record": args.record,
    }


def _rendered(specs: list, args: argparse.Namespace) -> list:
    """``specs`` with the cameras' size of ``--render``."""
    from dataclasses import replace

    return [replace(s, **flag_values(args, _RENDER_FLAGS)) for s in specs]


def _variant(args: argparse.Namespace) -> dict:
    """The :func:`~assistron.experiments.harness.specs_for` keywords of the variant flags."""
    return {**flag_values(args, _SPEC_FLAGS), "blend_params": _blend_params(args)}


def _blend_params(args: argparse.Namespace) -> dict:
    """The posterior fusion's parameters from ``--jacobian``, ``--prior-std``, ``--max-weight``
    (checked here, so a bad value fails before any worker starts)."""
    from assistron.control.blenders import make_blender

    params: dict = {}
    if args.jacobian is not None:
        params["jacobian"] = args.jacobian
    if args.prior_std is not None:
        params["prior_std"] = args.prior_std
    if args.max_weight is not None:
        params["max_weight"] = args.max_weight
    if params:
        try:
            make_blender("posterior", params)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"--jacobian / --prior-std / --max-weight: {exc}") from exc
    return params


def _items(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _scene_recovery(args: argparse.Namespace) -> int:
    from assistron.assembly.system import Models
    from assistron.control.methods import SCENE_METHODS, get_method
    from assistron.experiments import scene_recovery
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep
    from assistron.sim.subtasks import check_names

    methods = tuple(get_method(m).name for m in _items(args.methods))
    bad = [m for m in methods if m not in SCENE_METHODS]
    if bad:
        raise ConfigError(f"scene recovery compares {', '.join(SCENE_METHODS)}; got {bad}")
    subtasks = check_names(_items(args.subtasks)) if args.subtasks else ()
    models = Models.resolve(args.policy, args.detector)
    specs = specs_for(
        methods,
        _users(args),
        args.seed,
        subtasks,
        **_variant(args),
    )
    specs = _rendered(specs, args)
    results = run_sweep(specs, models, args.out, workers=args.workers, **_backend(args))
    rep = scene_recovery.report(results, args.out)
    print(rep["markdown"])
    print(f"wrote {args.out}/scene_recovery.md, .json and figures")
    return 0


def _blending(args: argparse.Namespace) -> int:
    from assistron.assembly.system import Models
    from assistron.control.blenders import get_blender
    from assistron.experiments import ablation
    from assistron.experiments.harness import specs_for
    from assistron.experiments.sweep import run_sweep

    blendings = tuple(get_blender(b).name for b in _items(args.blendings))
    models = Models.resolve(args.policy, args.detector)
    specs = specs_for(
        ["assist_only"],
        _users(args),
        args.seed,
        ablation.SUBTASKS,
        blendings,
        repeats=args.repeats,
        initial_prompt=ablation.PROMPT,
        **_variant(args),
    )
    results = run_sweep(
        _rendered(specs, args),
        models,
        args.out,
        workers=args.workers,
        keep_chunks=True,
        **_backend(args),
    )
    rep = ablation.report(results, args.out)
    print(rep["markdown"])
    return 0


def _smoothness(args: argparse.Namespace) -> int:
    from assistron.experiments import ablation
    from assistron.experiments.harness import load_results

    results = load_results(args.source)
    if not results:
        raise MissingFileError(
            f"no episodes under {args.source}/episodes; run `assistron experiment blending` first"
        )
    smooth = ablation.smoothness(results)
    if "error" in smooth:
        raise ConfigError(smooth["error"])
    print(smooth["markdown"])
    return 0


def _survey(args: argparse.Namespace) -> int:
    from assistron.experiments import surveys

    data = surveys.load_survey(args.csv)
    analysis = surveys.analyze_survey(data)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "survey.md").write_text(analysis.markdown)
    for instrument in ("satisfaction", "nasa_tlx"):
        surveys.plot_survey(data, instrument, args.out / f"{instrument}.png", analysis=analysis)
    print(analysis.markdown)
    print(f"wrote {args.out}/survey.md and figures")
    return 0
