"""LeRobot backend: ``--policy lerobot:PATH_OR_HUB_ID[?action_space=NAME&speed=F]`` (pi0.5
first; pi0 and SmolVLA too).

The paper's posterior guidance runs inside LeRobot's own denoising loop through its RTC hook
(:mod:`.seam`), so every LeRobot policy built on ``euler_integrate`` gets Bayesian shared
autonomy without a fork. :class:`LeRobotFlowPolicy` is the
:class:`~assistron.core.interfaces.ChunkPolicy`; :func:`load_backend` builds it from a checkpoint
(``docs/lerobot.md``). Random, tiny models of these policies for tests and benchmarks
(``tiny_pi05``, ``tiny_smolvla``, ``random_pi05``) are in :mod:`assistron.testing.lerobot`.

lerobot is imported only when a policy is loaded or built, never at import of this package.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch

from assistron.errors import ConfigError, MissingFileError
from assistron.policies.lerobot.openpi import WEIGHTS, load_openpi_layout
from assistron.policies.lerobot.policy import LeRobotFlowPolicy, ObservationMap
from assistron.policies.lerobot.seam import PosteriorDenoiser, capture_velocity, lerobot_seam
from assistron.policies.lerobot.sidecar import Sidecar, read_sidecar, split_spec
from assistron.policies.registry import register_backend

__all__ = [
    "SEAM_POLICIES",
    "LeRobotFlowPolicy",
    "ObservationMap",
    "PosteriorDenoiser",
    "capture_velocity",
    "lerobot_seam",
    "load_backend",
    "load_lerobot_policy",
]

logger = logging.getLogger(__name__)

SEAM_POLICIES: tuple[str, ...] = ("pi05", "pi0", "smolvla")
"""LeRobot policy types whose denoising loop goes through the RTC hook Assistron guides
(tested here with tiny random models: pi05 and smolvla)."""

_HUB_HINT = (
    "download it where there is network (`hf download {id} --local-dir DIR`) and pass "
    "--policy lerobot:DIR; set HF_HUB_OFFLINE=1 to fail fast instead of retrying"
)


@register_backend("lerobot")
def load_backend(target: str | None, **options: Any) -> LeRobotFlowPolicy:
    """``lerobot:PATH_OR_HUB_ID[?action_space=NAME&speed=F]`` -> :class:`LeRobotFlowPolicy`
    (options: see :func:`load_lerobot_policy`; the spec's override the checkpoint's
    ``assistron.json``)."""
    if not target:
        raise ConfigError(
            "the lerobot backend needs a checkpoint: --policy lerobot:PATH_OR_HUB_ID "
            "(a folder with config.json and model.safetensors, or a hub id)"
        )
    path, spec_options = split_spec(target)
    both = sorted(set(spec_options) & set(options))
    if both:
        raise ConfigError(f"{both[0]} is given in lerobot:{target} and as an option; give it once")
    return load_lerobot_policy(path, **options, **spec_options)


def load_lerobot_policy(
    target: str | Path,
    device: str | None = None,
    features: ObservationMap | None = None,
    fps: float | None = None,
    action_space: str | None = None,
    speed: float | None = None,
) -> LeRobotFlowPolicy:
    """A LeRobot checkpoint (local folder or hub id) with its own pre/post processors.

    ``device``: "cuda", "cpu", ... (default: cuda when available). ``features``, ``fps``,
    ``action_space``, ``speed``: how the observation and the executed dims map onto the
    checkpoint, its control rate, the unit of its actions (:mod:`assistron.core.action_space`) and
    the fraction of its trained speed; each defaults to the folder's ``assistron.json``
    (:mod:`.sidecar`, written by ``assistron policy import-openpi``), else DROID-dataset
    names, 15 Hz, ``joint_velocity`` (rad/s) at speed 1.
    """
    source = _resolve(str(target))
    side = (read_sidecar(source) if Path(source).is_dir() else None) or Sidecar()
    cfg = _read_config(source)
    if cfg.type not in SEAM_POLICIES:
        raise ConfigError(
            f"{source} is a LeRobot {cfg.type!r} policy; the lerobot backend guides the "
            f"flow-matching policies {', '.join(SEAM_POLICIES)} (their denoising loop has the "
            "RTC hook): pass one of those"
        )
    cfg.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    policy, pre, post = _load(source, cfg)
    space = action_space or side.action_space
    logger.info("loaded LeRobot %s from %s on %s (%s)", cfg.type, source, cfg.device, space)
    return LeRobotFlowPolicy(
        policy,
        pre,
        post,
        features=features or side.features,
        fps=side.fps if fps is None else fps,
        action_space=space,
        speed=side.speed if speed is None else speed,
    )


def _resolve(target: str) -> str:
    """A local folder (checked) or a hub id (left to the hub)."""
    path = Path(target).expanduser()
    if path.exists():
        if not (path / "config.json").is_file():
            raise MissingFileError(
                f"{path} has no config.json: point --policy lerobot:PATH at a LeRobot "
                "checkpoint folder (e.g. outputs/train/.../checkpoints/last/pretrained_model)"
            )
        return str(path)
    if target.startswith(("/", ".", "~")) or target.count("/") != 1:
        raise MissingFileError(
            f"no LeRobot checkpoint at {target}: pass an existing folder or a hub id like "
            "lerobot/pi05_base"
        )
    return target


def _read_config(source: str) -> Any:
    import lerobot.policies  # noqa: F401  (registers every policy's config class)
    from lerobot.configs.policies import PreTrainedConfig

    try:
        return PreTrainedConfig.from_pretrained(source)
    except OSError as exc:  # huggingface_hub's not-found / offline errors are OSErrors
        raise ConfigError(
            f"could not read the LeRobot config of {source!r} ({exc}); "
            + _HUB_HINT.format(id=source)
        ) from exc
    except ValueError as exc:  # an unknown policy type, a malformed field
        raise ConfigError(
            f"{source}/config.json is not a config this lerobot "
            f"{_lerobot_version()} reads ({exc}); pass a checkpoint saved by lerobot 0.7"
        ) from exc


def _lerobot_version() -> str:
    from importlib.metadata import version

    return version("lerobot")


def _load(source: str, cfg: Any) -> tuple[Any, Any, Any]:
    """Weights, then the checkpoint's processors (normalization stats, tokenizer)."""
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    try:
        policy = _load_weights(get_policy_class(cfg.type), source, cfg)
        pre, post = make_pre_post_processors(
            cfg,
            pretrained_path=source,
            preprocessor_overrides={"device_processor": {"device": str(cfg.device)}},
        )
    except ImportError as exc:
        raise ConfigError(
            f"loading a LeRobot {cfg.type} policy needs an optional dependency ({exc}); "
            f"install it with `pip install 'lerobot[{_extra(cfg.type)}]'`"
        ) from exc
    except OSError as exc:
        raise ConfigError(
            f"a file of {source!r} or of its tokenizer/backbone could not be fetched ({exc}); "
            + _HUB_HINT.format(id=source)
        ) from exc
    return policy, pre, post


def _load_weights(cls: Any, source: str, cfg: Any) -> Any:
    """The policy with its weights. LeRobot's pi0/pi0.5 ``from_pretrained`` maps openpi's key
    names but, when a tensor is missing or misshapen, prints a warning and returns the model
    with random weights; a local folder of theirs is loaded here by the same steps, strictly
    (:func:`.openpi.load_openpi_layout`). Everything else: the policy's own loader."""
    weights = Path(source) / WEIGHTS
    openpi_layout = hasattr(cls, "_convert_openpi_state_dict") and not getattr(
        cls, "use_native_pretrained_loader", True
    )
    if not (openpi_layout and weights.is_file()):
        return cls.from_pretrained(source, config=cfg)
    policy = cls(cfg)
    load_openpi_layout(policy, weights)
    return policy


def _extra(policy_type: str) -> str:
    return "smolvla" if policy_type == "smolvla" else "pi"
